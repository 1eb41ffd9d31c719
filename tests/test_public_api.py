"""The public API: a sorted ``__all__``, a docstring on every name, nothing heavy on import, and
the examples of docs/api.md run as written."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

import turnpath_hil as th
from tests.conftest import REPO


def test_all_is_sorted_and_matches_the_exports() -> None:
    public = [n for n in th.__all__ if n != "__version__"]
    assert public == sorted(public)
    assert set(public) == set(th._EXPORTS)


@pytest.mark.parametrize("name", [n for n in th.__all__ if n != "__version__"])
def test_every_public_name_resolves_and_has_a_docstring(name: str) -> None:
    value = getattr(th, name)
    assert (value.__doc__ or "").strip(), name


def test_import_loads_neither_pybullet_nor_zenoh() -> None:
    code = (
        "import sys, turnpath_hil as th; sc = th.load_scenario('scenarios/paper/fig9a.yaml'); th.plan(sc);"
        " print('pybullet' in sys.modules, 'zenoh' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert out.stdout.split() == ["False", "False"], out.stderr


def test_private_modules_are_not_exported() -> None:
    assert not [n for n in th.__all__ if n.startswith("_") and n != "__version__"]


DOC = (REPO / "docs" / "api.md").read_text()
BLOCKS = re.findall(r"```python\n(.*?)```", DOC, flags=re.S)


def test_the_api_doc_has_examples() -> None:
    assert len(BLOCKS) >= 4


@pytest.mark.slow
def test_the_api_doc_examples_run_as_written(tmp_path) -> None:
    script = tmp_path / "examples.py"
    script.write_text("\n\n".join(BLOCKS))
    done = subprocess.run(
        [sys.executable, str(script)], cwd=REPO, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert "EXAMPLES OK" in done.stdout


def test_plan_and_simulate_take_a_path_as_they_take_the_loaded_scenario() -> None:
    fig9a = REPO / "scenarios" / "paper" / "fig9a.yaml"
    sc = th.load_scenario(fig9a)
    by_path, loaded = th.plan(str(fig9a)), th.plan(sc)
    assert isinstance(by_path, th.PlannedPath) and isinstance(loaded, th.PlannedPath)
    assert by_path.length == loaded.length
    assert th.simulate(fig9a).truth_sha256 == th.simulate(sc).truth_sha256
    with pytest.raises(th.ScenarioError, match="no such file"):
        th.simulate(REPO / "no-such-scenario.yaml")


def test_plan_takes_the_robot_by_name_and_needs_it_with_several() -> None:
    two = th.load_scenario(REPO / "scenarios" / "families" / "two_robots.yaml")
    by_name, by_index = th.plan(two, robot="r2"), th.plan(two, robot=1)
    assert isinstance(by_name, th.PlannedPath) and isinstance(by_index, th.PlannedPath)
    assert by_name.segments == by_index.segments
    assert by_name.segments[0].start == pytest.approx((0.5, 3.4))  # r2's start, not r1's
    several = "two_robots.yaml: robots: 2 robots (r1, r2); name one"
    with pytest.raises(th.ScenarioError, match=re.escape(several)):
        th.plan(two)
    with pytest.raises(th.ScenarioError, match=re.escape("no robot named 'r9' (robots: r1, r2)")):
        th.plan(two, robot="r9")


def test_no_submodule_shadows_an_exported_name() -> None:
    """``import turnpath_hil.X`` sets the package's attribute X to the module: a module named like
    an export (a ``simulate.py`` beside ``th.simulate``) would replace ``th.X`` for everyone after the
    import."""
    import pkgutil

    submodules = {m.name for m in pkgutil.iter_modules(th.__path__)}
    assert sorted(submodules & set(th.__all__)) == []
