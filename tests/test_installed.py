"""turnpath-hil as users install it: the wheel and sdist built from this tree, the wheel installed
(not editable) into a fresh venv, and the product run from an empty directory.

Marked ``installed`` (README's install-test command; .ci/run runs it, the default test command
leaves it out: a build and a fresh install take a minute or more). The other supported Pythons
(the classifiers in pyproject.toml) are also marked ``pythons``: each one found on this machine gets
its own venv; where pybullet has no wheel for it (3.12 and later) pip builds pybullet from source
the first time (about ten minutes here) and reuses the wheel it cached after that.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import shutil
import subprocess
import sys
import tarfile
import zipfile
from collections.abc import Callable
from pathlib import Path

import pytest

from turnpath_hil import bundled

from .conftest import REPO
from .test_bundled import SUPPORTED

pytestmark = pytest.mark.installed

THIS_PYTHON = f"{sys.version_info.major}.{sys.version_info.minor}"

#: a fresh venv's pip downloads or builds the dependencies: generous, but bounded
INSTALL_TIMEOUT_S = 45 * 60
RUN_TIMEOUT_S = 300

#: the closed loop through the library, printed as one JSON line
SIMULATE = """
import json, turnpath_hil as th
sc = th.load_scenario("paper/fig9a")
s = th.simulate(sc)
print(json.dumps({"outcome": s.outcome, "passed": s.passed, "truth": s.truth_sha256,
                  "package": th.__file__, "source": str(sc.source), "urdf": str(sc.robots[0].urdf)}))
"""


def _clean_env() -> dict[str, str]:
    """This environment without what would point the installed package back at this tree."""
    drop = ("PYTHONPATH", "PYTHONHOME", "TURNPATH_HIL_URDF", "VIRTUAL_ENV", "PIP_REQUIRE_VIRTUALENV")
    return {k: v for k, v in os.environ.items() if k not in drop}


def _call(argv: list[str | os.PathLike[str]], cwd: Path, timeout: float) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [os.fspath(a) for a in argv],
        cwd=cwd,
        env=_clean_env(),
        capture_output=True,
        text=True,
        timeout=timeout,
        stdin=subprocess.DEVNULL,
    )


def _ok(done: subprocess.CompletedProcess[str]) -> str:
    assert done.returncode == 0, (
        f"{done.args} exited {done.returncode}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    )
    return done.stdout


@pytest.fixture(scope="module")
def dist(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The sdist and the wheel as an index serves them: ``python -m build`` (the wheel is built
    from the sdist, so the sdist must hold everything)."""
    out = tmp_path_factory.mktemp("dist")
    _ok(_call([sys.executable, "-m", "build", "--outdir", out, REPO], cwd=out, timeout=600))
    (sdist,) = out.glob("turnpath_hil-*.tar.gz")
    (wheel,) = out.glob("turnpath_hil-*-py3-none-any.whl")
    return {"sdist": sdist, "wheel": wheel}


def _shipped(folder: str) -> list[str]:
    """The repository's files under ``folder`` that a distribution must carry."""
    root = REPO / folder
    return sorted(
        f.relative_to(REPO).as_posix()
        for f in root.rglob("*")
        if f.is_file() and "__pycache__" not in f.parts and f.suffix != ".pyc"
    )


def test_the_sdist_carries_the_robot_and_the_scenarios(dist: dict[str, Path]) -> None:
    with tarfile.open(dist["sdist"]) as tar:
        top = tar.getnames()[0].split("/")[0]
        names = {n.removeprefix(f"{top}/") for n in tar.getnames()}
    wanted = [*_shipped("urdf"), *_shipped("scenarios"), "README.md", "CHANGELOG.md", "pyproject.toml"]
    assert [n for n in wanted if n not in names] == []
    assert "turnpath_hil/_bundled/urdf/diffbot.urdf" in names  # plain files where the links were


def test_the_wheel_carries_every_module_and_the_bundled_files(dist: dict[str, Path]) -> None:
    with zipfile.ZipFile(dist["wheel"]) as whl:
        names = set(whl.namelist())
    modules = sorted(
        f.relative_to(REPO).as_posix()
        for f in (REPO / "turnpath_hil").rglob("*.py")
        if "_bundled" not in f.parts
    )
    assert [m for m in modules if m not in names] == []
    data = [f"turnpath_hil/_bundled/{n.removeprefix('turnpath_hil/_bundled/')}" for n in names
            if n.startswith("turnpath_hil/_bundled/")]  # fmt: skip
    assert "turnpath_hil/_bundled/urdf/diffbot.urdf" in data
    scenarios = sorted(n.removeprefix("turnpath_hil/_bundled/scenarios/").rsplit(".", 1)[0]
                       for n in data if n.endswith(".yaml"))  # fmt: skip
    assert scenarios == bundled.scenario_names()
    assert [n for n in data if n.endswith((".py", ".pyc"))] == []  # scenarios/generate.py stays home


@pytest.fixture(scope="module")
def make_venv(tmp_path_factory: pytest.TempPathFactory, dist: dict[str, Path]) -> Callable[[str], Path]:
    """A fresh venv of the Python ``executable`` with the wheel installed as ``pip install`` does."""

    def make(executable: str) -> Path:
        where = tmp_path_factory.mktemp("venv")
        _ok(_call([executable, "-m", "venv", where], cwd=where, timeout=300))
        pip = [where / "bin" / "python", "-m", "pip", "install", "--quiet", "--disable-pip-version-check"]
        _ok(_call([*pip, dist["wheel"]], cwd=where, timeout=INSTALL_TIMEOUT_S))
        return where

    return make


def _smoke(venv: Path, workdir: Path) -> dict[str, object]:
    """Run the installed product from ``workdir`` (empty, outside this tree); the closed loop's
    ground-truth hash, ``run``'s and ``simulate``'s (they agree)."""
    assert list(workdir.iterdir()) == []
    python, cli = venv / "bin" / "python", venv / "bin" / "turnpath-hil"
    version = _ok(_call([python, "-c", "import turnpath_hil; print(turnpath_hil.__version__)"], workdir, 60))
    version = version.strip()
    assert _ok(_call([cli, "--version"], workdir, 60)) == f"turnpath-hil {version}\n"
    assert _ok(_call([python, "-m", "turnpath_hil", "--version"], workdir, 60)) == f"turnpath-hil {version}\n"

    listed = _ok(_call([cli, "scenarios"], workdir, 60)).splitlines()
    assert [line.split()[0] for line in listed] == bundled.scenario_names()

    run = json.loads(_ok(_call([cli, "run", "paper/fig9a", "--json"], workdir, RUN_TIMEOUT_S)))
    assert (run["passed"], run["outcome"]) == (True, "reached"), run

    printed = _ok(_call([python, "-c", SIMULATE], workdir, RUN_TIMEOUT_S)).splitlines()
    loop = json.loads(next(line for line in printed if line.startswith("{")))  # not pybullet's banner
    assert (loop["passed"], loop["outcome"]) == (True, "reached"), loop
    site = venv.resolve()
    for key in ("package", "source", "urdf"):  # the venv's own files, not this tree's
        assert site in Path(str(loop[key])).resolve().parents, (key, loop[key])
    assert loop["truth"] == run["truth_sha256"]  # one closed loop, in-process or as processes

    swept = _ok(_call([cli, "sweep", "paper", "--in-process"], workdir, RUN_TIMEOUT_S))
    assert f"{len([n for n in bundled.scenario_names() if n.startswith('paper/')])} passed" in swept, swept

    copies = workdir / "copies"
    _ok(_call([cli, "scenarios", "--copy", copies], workdir, 60))
    plan = json.loads(_ok(_call([cli, "plan", copies / "paper" / "fig9a.yaml", "--json"], workdir, 120)))
    assert plan["status"] == "ok"
    return {"truth": run["truth_sha256"], "version": version}


def test_the_installed_wheel_runs_from_an_empty_directory(
    make_venv: Callable[[str], Path], tmp_path: Path
) -> None:
    venv = make_venv(sys.executable)
    work = tmp_path / "empty"
    work.mkdir()
    facts = _smoke(venv, work)
    assert facts["version"] == importlib.metadata.version("turnpath-hil")


def _find_python(version: str) -> str | None:
    """An interpreter of ``version`` (``"3.10"``): on PATH, else under pyenv's versions."""
    root = Path(os.environ.get("PYENV_ROOT") or Path.home() / ".pyenv")
    pyenv = sorted(root.glob(f"versions/{version}.*/bin/python{version}"), reverse=True)
    candidates = [shutil.which(f"python{version}"), *map(str, pyenv)]
    probe = "import ensurepip, sys, venv; print('%d.%d' % sys.version_info[:2])"
    for candidate in filter(None, candidates):
        try:
            done = subprocess.run([candidate, "-c", probe], capture_output=True, text=True, timeout=60)
        except OSError:
            continue
        if done.returncode == 0 and done.stdout.strip() == version:
            return candidate
    return None


@pytest.mark.pythons
@pytest.mark.parametrize("version", [v for v in SUPPORTED if v != THIS_PYTHON])
def test_the_wheel_runs_on_another_python(
    version: str, make_venv: Callable[[str], Path], tmp_path: Path
) -> None:
    """The same wheel on another supported Python: installed, run, and the same ground truth bit
    for bit as this Python's in-process closed loop."""
    executable = _find_python(version)
    if executable is None:
        pytest.skip(f"no Python {version} on this machine (PATH, pyenv)")
    venv = make_venv(executable)
    work = tmp_path / "empty"
    work.mkdir()
    facts = _smoke(venv, work)
    import turnpath_hil as th

    here = th.simulate(th.load_scenario("paper/fig9a"))
    assert facts["truth"] == here.truth_sha256
