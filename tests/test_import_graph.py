"""The package's shape: its imports form no cycle, and the pure cores reach neither the network,
the physics engine nor the launcher.

The graph is read from the source (every ``import``, at module level or inside a function,
except those under ``if TYPE_CHECKING:``), so a lazy import cannot hide an edge; a fresh
interpreter that imports every pure core then shows what really loads, names resolved through a
package's lazy ``__getattr__`` included.
"""

from __future__ import annotations

import ast
import functools
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "turnpath_hil"

# Cores that compute: no transport, no physics engine, no process code.
PURE = (
    "turnpath_hil.argtypes",
    "turnpath_hil.bundled",
    "turnpath_hil.bus.codec",
    "turnpath_hil.bus.convert",
    "turnpath_hil.bus.keys",
    "turnpath_hil.bus.messages",
    "turnpath_hil.bus.paging",
    "turnpath_hil.control",
    "turnpath_hil.disturbances",
    "turnpath_hil.errors",
    "turnpath_hil.geometry",
    "turnpath_hil.kinematics",
    "turnpath_hil.limits",
    "turnpath_hil.path_check",
    "turnpath_hil.planner",
    "turnpath_hil.record",
    "turnpath_hil.robot_model",
    "turnpath_hil.ros2",
    "turnpath_hil.run_config",
    "turnpath_hil.scenario",
    "turnpath_hil.scenegen",
    "turnpath_hil.text",
    "turnpath_hil.verdict",
    "turnpath_hil.viz",
    "turnpath_hil.world",
)
# The simulation without a network: PyBullet, but no transport and no process code.
OFFLINE = ("turnpath_hil.sim", "turnpath_hil.inprocess", "turnpath_hil.sweep_tasks")
PROCESS_CODE = ("turnpath_hil.launcher", "turnpath_hil.nodes", "turnpath_hil.commands", "turnpath_hil.cli")
FORBIDDEN = {
    **dict.fromkeys(PURE, ("zenoh", "pybullet", *PROCESS_CODE)),
    **dict.fromkeys(OFFLINE, ("zenoh", *PROCESS_CODE)),
    # the loader reads files; whatever sends its world on the bus checks the message size
    "turnpath_hil.scenario": ("zenoh", "pybullet", "turnpath_hil.bus", *PROCESS_CODE),
}


def _modules() -> dict[str, Path]:
    found = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        found[name] = path
    return found


def _skipped_lines(tree: ast.Module) -> set[int]:
    """Lines under ``if TYPE_CHECKING:`` (never run) or ``if __name__ == "__main__":`` (run as a
    script only, never on import)."""
    lines: set[int] = set()
    for node in ast.walk(tree):
        test = ast.unparse(node.test) if isinstance(node, ast.If) else ""
        if "TYPE_CHECKING" in test or test.replace("'", '"') == '__name__ == "__main__"':
            for inner in node.body:
                lines.update(range(inner.lineno, (inner.end_lineno or inner.lineno) + 1))
    return lines


def _imports(name: str, path: Path, modules: dict[str, Path]) -> Iterator[str]:
    """Every module ``name`` imports: package modules by their full name, others by their top name."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    skip = _skipped_lines(tree)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(tree):
        if getattr(node, "lineno", None) in skip:
            continue
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            submodules = [f"{module}.{alias.name}" for alias in node.names]
            inside = [m for m in submodules if m in modules]
            # ``from pkg import mod`` imports the module; ``from pkg import name`` runs pkg.
            targets = inside if len(inside) == len(submodules) else [module, *inside]
        else:
            continue
        for target in targets:
            if target in modules:
                yield target
            elif not target.startswith("turnpath_hil"):
                yield target.partition(".")[0]


@functools.cache
def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: set(_imports(name, path, modules)) - {name} for name, path in modules.items()}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in graph:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def _reach(graph: dict[str, set[str]], start: str) -> dict[str, str]:
    """Every module ``start`` loads, transitively, each with the module that imports it."""
    via: dict[str, str] = {}
    todo = [start]
    while todo:
        v = todo.pop()
        for w in sorted(graph.get(v, ())):
            if w not in via and w != start:
                via[w] = v
                todo.append(w)
    return via


def _chain(via: dict[str, str], start: str, end: str) -> str:
    chain = [end]
    while chain[-1] != start:
        chain.append(via[chain[-1]])
    return " -> ".join(reversed(chain))


def test_the_package_imports_form_no_cycle() -> None:
    assert _cycles(_graph()) == []


@pytest.mark.parametrize("core", sorted(FORBIDDEN))
def test_a_core_reaches_neither_transport_nor_process_code(core: str) -> None:
    graph = _graph()
    members = [m for m in graph if m == core or m.startswith(core + ".")]
    assert members, f"{core} is not a module of the package"
    bad = []
    for member in members:
        via = _reach(graph, member)
        for target in via:
            if any(target == f or target.startswith(f + ".") for f in FORBIDDEN[core]):
                bad.append(_chain(via, member, target))
    assert bad == []


def test_the_graph_sees_imports_inside_functions_and_skips_type_checking(tmp_path: Path) -> None:
    source = (
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n    import pybullet\n"
        "def f():\n    import zenoh\n"
    )
    path = tmp_path / "m.py"
    path.write_text(source)
    assert set(_imports("turnpath_hil.m", path, {})) == {"typing", "zenoh"}


def test_a_planted_cycle_is_found() -> None:
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def _members(cores: tuple[str, ...]) -> list[str]:
    return sorted(m for m in _graph() if any(m == c or m.startswith(c + ".") for c in cores))


def _loaded_after(code: str, forbidden: tuple[str, ...]) -> str:
    """Run ``code`` in a fresh interpreter; the stderr of a failure naming what it loaded."""
    check = (
        f"{code}\n"
        "import sys\n"
        f"forbidden = {forbidden!r}\n"
        "bad = sorted(m for m in sys.modules if any(m == f or m.startswith(f + '.') for f in forbidden))\n"
        "assert not bad, bad\n"
    )
    proc = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True, timeout=120)
    return proc.stderr if proc.returncode else ""


def test_the_pure_cores_load_no_transport_physics_or_drawing_even_when_they_plan_and_steer() -> None:
    code = (
        "import importlib\n"
        f"for name in {_members(PURE)!r}:\n"
        "    importlib.import_module(name)\n"
        "from turnpath_hil.control import ControllerState, ControlParams, PathTrack, control_step\n"
        "from turnpath_hil.kinematics import PlanarPose\n"
        "from turnpath_hil.planner import plan_path\n"
        "from turnpath_hil.robot_model import load_robot_model\n"
        "from turnpath_hil.world import Bounds, World\n"
        "path = plan_path(World(Bounds(0, 0, 2, 2)), (0.5, 0.5), (1.5, 1.5), 0.2)\n"
        "params = ControlParams.for_robot(load_robot_model())\n"
        "pose, track = PlanarPose(0.5, 0.5, 0.0), PathTrack.of(path.segments)\n"
        "out, _ = control_step(ControllerState(), pose, track, params)\n"
        "assert out.left_rad_s != 0 or out.right_rad_s != 0\n"
    )
    assert _loaded_after(code, ("zenoh", "pybullet", "matplotlib", *PROCESS_CODE)) == ""


def test_the_offline_simulation_loads_no_transport_or_process_code() -> None:
    code = f"import importlib\nfor name in {_members(OFFLINE)!r}:\n    importlib.import_module(name)\n"
    assert _loaded_after(code, ("zenoh", *PROCESS_CODE)) == ""


def test_the_runtime_check_sees_a_forbidden_module() -> None:
    assert "zenoh" in _loaded_after("import zenoh", ("zenoh",))
