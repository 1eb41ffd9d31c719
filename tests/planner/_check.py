"""Independent checks of a planned path: dense sampling against the raw obstacles and the walls."""

from __future__ import annotations

import itertools
import math

import numpy as np
import shapely
from shapely.geometry import Polygon

from turnpath_hil.planner import ArcSegment, PlannedPath
from turnpath_hil.world import CircleObstacle, World


def sampled_clearance(world: World, path: PlannedPath, step: float = 0.002) -> float:
    """Minimum distance of densely sampled path points to raw obstacles (shapely) and walls."""
    pts = path.sample(step)
    b = world.bounds
    best = float(
        np.min(
            np.minimum.reduce(
                [pts[:, 0] - b.xmin, b.xmax - pts[:, 0], pts[:, 1] - b.ymin, b.ymax - pts[:, 1]]
            )
        )
    )
    geoms = shapely.points(pts)
    for o in world.obstacles:
        if isinstance(o, CircleObstacle):
            d = np.hypot(pts[:, 0] - o.center[0], pts[:, 1] - o.center[1]) - o.radius
        else:
            d = shapely.distance(Polygon(o.points), geoms)
        best = min(best, float(np.min(d)))
    return best


def g1_defect(path: PlannedPath) -> tuple[float, float]:
    """Largest position gap and heading jump [rad] at the joints between consecutive segments."""
    pos, head = 0.0, 0.0
    segs = path.segments
    for a, b in itertools.pairwise(segs):
        pa, pb = a.end_point, b.start_point
        pos = max(pos, math.hypot(pa[0] - pb[0], pa[1] - pb[1]))
        ha, hb = a.heading_at(a.length), b.heading_at(0.0)
        head = max(head, abs((ha - hb + math.pi) % (2 * math.pi) - math.pi))
    return pos, head


def arcs_ok(path: PlannedPath) -> bool:
    return all(s.radius >= path.safety_radius - 1e-12 for s in path.segments if isinstance(s, ArcSegment))
