"""The turning-point planner (seed paper §4, made exact), its exact reference, and the result types.

Pure: numpy and shapely only; importing this package loads neither pybullet nor zenoh. The result
types (:mod:`turnpath_hil.planner.path`, numpy only) load with the package; the planners and
shapely on first use of one of their names, so the processes that only read paths (controller,
launcher) do not import shapely at start-up (docs/benchmarks.md, "`run` start-up").
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from turnpath_hil.planner.path import ArcSegment, LineSegment, NoPath, PlannedPath, Segment, path_to_json

if TYPE_CHECKING:
    from turnpath_hil.planner.reference import plan_reference
    from turnpath_hil.planner.turning_points import PreparedWorld, SidePlans, plan_path, plan_sides, prepare

__all__ = [
    "ArcSegment",
    "LineSegment",
    "NoPath",
    "PlannedPath",
    "PreparedWorld",
    "Segment",
    "SidePlans",
    "path_to_json",
    "plan_path",
    "plan_reference",
    "plan_sides",
    "prepare",
]

#: Names loaded on first use, and the module that has them.
_LAZY = {
    "plan_reference": "turnpath_hil.planner.reference",
    "PreparedWorld": "turnpath_hil.planner.turning_points",
    "SidePlans": "turnpath_hil.planner.turning_points",
    "plan_path": "turnpath_hil.planner.turning_points",
    "plan_sides": "turnpath_hil.planner.turning_points",
    "prepare": "turnpath_hil.planner.turning_points",
}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # once: later lookups do not come here
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
