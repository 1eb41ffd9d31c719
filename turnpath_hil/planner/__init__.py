"""The turning-point planner (seed paper §4, made exact), its exact reference, and the result types.

Pure: numpy and shapely only; importing this package loads neither pybullet nor zenoh.
"""

from turnpath_hil.planner.path import ArcSegment, LineSegment, NoPath, PlannedPath, Segment, path_to_json
from turnpath_hil.planner.reference import plan_reference
from turnpath_hil.planner.turning_points import PreparedWorld, SidePlans, plan, plan_sides, prepare

__all__ = [
    "ArcSegment",
    "LineSegment",
    "NoPath",
    "PlannedPath",
    "PreparedWorld",
    "Segment",
    "SidePlans",
    "path_to_json",
    "plan",
    "plan_reference",
    "plan_sides",
    "prepare",
]
