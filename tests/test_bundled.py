"""The bundled robot and scenarios (turnpath_hil.bundled): found by name from any working directory,
listed and copied out by ``turnpath-hil scenarios``, and the version of ``--version``."""

from __future__ import annotations

import importlib.metadata
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

import turnpath_hil as th
from turnpath_hil import bundled
from turnpath_hil.cli import main
from turnpath_hil.robot_model import DEFAULT_URDF
from turnpath_hil.sweep_tasks import collect, tasks

from .conftest import REPO, SCENARIOS

PAPER = sorted(f.stem for f in (SCENARIOS / "paper").glob("*.yaml"))

#: "3.10", "3.11", ... from the classifiers in pyproject.toml: the one list of supported Pythons
CLASSIFIERS = importlib.metadata.metadata("turnpath-hil").get_all("Classifier") or []
SUPPORTED = sorted(
    (
        c.rsplit("::", 1)[1].strip()
        for c in CLASSIFIERS
        if c.startswith("Programming Language :: Python :: 3.")
    ),
    key=lambda v: tuple(map(int, v.split("."))),
)


@pytest.fixture
def elsewhere(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """An empty working directory outside the repository."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("TURNPATH_HIL_URDF", raising=False)
    return tmp_path


def test_the_bundled_files_are_the_repository_ones() -> None:
    assert DEFAULT_URDF == bundled.robot_urdf() == (REPO / "urdf" / "diffbot.urdf").resolve()
    assert bundled.scenarios_root() == SCENARIOS.resolve()
    on_disk = sorted(f.relative_to(SCENARIOS).with_suffix("").as_posix() for f in SCENARIOS.rglob("*.yaml"))
    assert bundled.scenario_names() == on_disk
    assert {f"paper/{n}" for n in PAPER} <= set(on_disk)


@pytest.mark.parametrize("text", ["paper/fig9a", "paper/fig9a.yaml"])
def test_a_name_loads_from_any_directory(elsewhere: Path, text: str) -> None:
    sc = th.load_scenario(text)
    assert sc.source == (SCENARIOS / "paper" / "fig9a.yaml").resolve()
    assert sc.robots[0].urdf.resolve() == DEFAULT_URDF
    from_file = th.load_scenario(SCENARIOS / "paper" / "fig9a.yaml")
    assert sc.world == from_file.world and sc.robots == from_file.robots


def test_an_existing_file_wins_over_a_name(elsewhere: Path) -> None:
    local = elsewhere / "paper" / "fig9a.yaml"
    local.parent.mkdir()
    text = (SCENARIOS / "paper" / "fig9a.yaml").read_text().replace("name: paper-fig9a", "name: mine")
    local.write_text(text)
    assert th.load_scenario("paper/fig9a.yaml").name == "mine"  # the file in the working directory
    assert th.load_scenario("paper/fig9a").name == "paper-fig9a"  # no such file: the bundled name


NOT_FOUND = "no such file, nor a bundled scenario name;"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("fig9a", f"fig9a: {NOT_FOUND} did you mean 'paper/fig9a'?"),
        ("pape/fig10b.yaml", f"pape/fig10b.yaml: {NOT_FOUND} did you mean 'paper/fig10b'?"),
        (
            "scenarios/paper/fig12c.yaml",
            f"scenarios/paper/fig12c.yaml: {NOT_FOUND} did you mean 'paper/fig12c'?",
        ),
        ("zzz", f"zzz: {NOT_FOUND} `turnpath-hil scenarios` lists the bundled ones"),
    ],
    ids=["stem", "typo", "repo-path-elsewhere", "nothing-close"],
)
def test_an_unknown_name_says_what_was_meant(elsewhere: Path, text: str, message: str) -> None:
    with pytest.raises(th.ScenarioError, match=f"^{re.escape(message)}$"):
        th.load_scenario(text)


def test_an_absolute_missing_path_is_no_name(tmp_path: Path) -> None:
    missing = tmp_path / "paper" / "fig9a.yaml"
    with pytest.raises(th.ScenarioError, match=f"^{re.escape(f'{missing}: no such file')}$"):
        th.load_scenario(missing)


def test_a_relative_urdf_is_read_beside_the_scenario(elsewhere: Path, tmp_path_factory) -> None:
    root = tmp_path_factory.mktemp("tree")
    (root / "robots").mkdir()
    (root / "robots" / "mine.urdf").write_text(DEFAULT_URDF.read_text())
    (root / "worlds").mkdir()
    data = yaml.safe_load((SCENARIOS / "paper" / "fig9a.yaml").read_text())
    data["robot"]["urdf"] = "../robots/mine.urdf"
    (root / "worlds" / "w.yaml").write_text(yaml.safe_dump(data))
    sc = th.load_scenario(root / "worlds" / "w.yaml")
    assert sc.robots[0].urdf.resolve() == (root / "robots" / "mine.urdf").resolve()


def _references(data: object) -> list[str]:
    """The ``urdf:`` paths a scenario names (robot and robots[])."""
    if not isinstance(data, dict):
        return []
    robots = [data.get("robot"), *(data.get("robots") or [])]
    return [r["urdf"] for r in robots if isinstance(r, dict) and isinstance(r.get("urdf"), str)]


@pytest.mark.parametrize("name", bundled.scenario_names())
def test_a_bundled_scenario_references_only_files_it_ships(name: str) -> None:
    """What ``--copy`` copies is enough: every file a bundled scenario names lies in the scenarios
    tree (a path into ../urdf would break in the copies)."""
    path = bundled.scenario_files()[name]
    root = bundled.scenarios_root()
    for ref in _references(yaml.safe_load(path.read_text())):
        target = (path.parent / ref).resolve()
        assert root in target.parents and target.is_file(), f"{name}: urdf {ref} is not in {root}"


def test_copies_load_from_their_folder(elsewhere: Path) -> None:
    out = elsewhere / "mine"
    assert main(["scenarios", "--copy", str(out)]) == 0
    copied = sorted(f.relative_to(out).with_suffix("").as_posix() for f in out.rglob("*.yaml"))
    assert copied == bundled.scenario_names()
    assert not list(out.rglob("*.py"))  # generate.py is the repository's tool, not a scenario
    for name in ("paper/fig9a", "families/two_robots"):
        sc = th.load_scenario(out / f"{name}.yaml")
        assert sc.source == (out / f"{name}.yaml").resolve()
        assert sc.world == th.load_scenario(name).world


def test_a_second_copy_is_refused_unless_forced(elsewhere: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = elsewhere / "mine"
    assert main(["scenarios", "--copy", str(out)]) == 0
    edited = out / "paper" / "fig9a.yaml"
    edited.write_text("edited")
    capsys.readouterr()
    assert main(["scenarios", "--copy", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("turnpath-hil scenarios: --copy: ") and "exists already" in err
    assert "--force" in err and edited.read_text() == "edited"  # nothing written
    assert main(["scenarios", "--copy", str(out), "--force"]) == 0
    assert edited.read_text() == (SCENARIOS / "paper" / "fig9a.yaml").read_text()


def test_the_list_names_and_describes_each(elsewhere: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scenarios"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == bundled.scenario_names()
    fig9a = next(line for line in lines if line.startswith("paper/fig9a "))
    description = "Seed paper Table 2 world, Fig. 9a: start [50, 50], target [150, 250] cm"
    assert fig9a.split(None, 1)[1] == description


def test_plan_takes_a_name_and_refuses_an_unknown_one(
    elsewhere: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["plan", "paper/fig9a", "--json"]) == 0
    assert capsys.readouterr().out.startswith('{"status": "ok"')
    assert main(["plan", "paper/fig9"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: paper/fig9: {NOT_FOUND} did you mean ")
    assert "'paper/fig9a'" in err


def test_run_refuses_an_unknown_name_before_starting_anything(
    elsewhere: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["run", "paper/fig99"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"turnpath-hil run: paper/fig99: {NOT_FOUND}"), err


def test_sweep_collects_bundled_names_and_folders(elsewhere: Path) -> None:
    names = [f"paper/{n}" for n in PAPER]
    assert collect(["paper"]) == names
    assert collect(["paper/fig9a", "paper"]) == ["paper/fig9a", *(n for n in names if n != "paper/fig9a")]
    assert collect(["paper/fig9a.yaml", "paper/fig9a"]) == ["paper/fig9a.yaml"]  # one file, run once
    assert collect(["nope.yaml"]) == ["nope.yaml"]  # left as named: the sweep reports it as an error
    runs = tasks(["paper/fig9a", "nope.yaml"])
    assert [t.path for t in runs] == [
        str(SCENARIOS.resolve() / "paper" / "fig9a.yaml"),
        str(elsewhere / "nope.yaml"),
    ]
    assert runs[0].label == "fig9a [seed 0]"


def test_version_is_single_sourced() -> None:
    assert th.__version__ == importlib.metadata.version("turnpath-hil")
    for argv in (["-m", "turnpath_hil", "--version"], ["-m", "turnpath_hil.cli", "--version"]):
        done = subprocess.run([sys.executable, *argv], capture_output=True, text=True, timeout=60)
        assert (done.returncode, done.stdout, done.stderr) == (0, f"turnpath-hil {th.__version__}\n", "")


def test_the_supported_pythons_are_stated() -> None:
    """README names the classifiers' range; tests/test_installed.py runs the wheel on each one found."""
    this = f"{sys.version_info.major}.{sys.version_info.minor}"
    assert this in SUPPORTED and SUPPORTED[0] == "3.10", SUPPORTED
    assert f"Python {SUPPORTED[0]} to {SUPPORTED[-1]}" in (REPO / "README.md").read_text()
