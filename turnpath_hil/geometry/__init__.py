"""Pure planar geometry for the planner: tangents, obstacles (merging, danger circles), clearance.

numpy and shapely only; nothing here imports pybullet or zenoh.
"""

from turnpath_hil.geometry.clearance import ClearanceField, point_segment_distance
from turnpath_hil.geometry.obstacles import (
    DangerCircles,
    ObstacleClusters,
    cspace_obstacles,
    danger_circles,
    dangerous_gaps,
    merge_polygons,
    raw_obstacle_geometry,
)
from turnpath_hil.geometry.tangents import ccw_delta, directed_tangents, wrap_to_2pi

__all__ = [
    "ClearanceField",
    "DangerCircles",
    "ObstacleClusters",
    "ccw_delta",
    "cspace_obstacles",
    "danger_circles",
    "dangerous_gaps",
    "directed_tangents",
    "merge_polygons",
    "point_segment_distance",
    "raw_obstacle_geometry",
    "wrap_to_2pi",
]
