"""The static world every part shares: walled bounds and obstacles, in SI units.

Pure data (no shapely, no pybullet) so that it can cross process boundaries as a message and be
built from a scenario file. Geometry on it lives in :mod:`turnpath_hil.geometry`.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Bounds", "CircleObstacle", "Obstacle", "PolygonObstacle", "World"]

DEFAULT_OBSTACLE_HEIGHT_M = 0.3


@dataclass(frozen=True)
class Bounds:
    """Axis-aligned rectangle of the world; walls stand on its four sides."""

    xmin: float  # [m]
    ymin: float  # [m]
    xmax: float  # [m]
    ymax: float  # [m]

    @property
    def width(self) -> float:
        return self.xmax - self.xmin

    @property
    def height(self) -> float:
        return self.ymax - self.ymin

    def contains(self, x: float, y: float, margin: float = 0.0) -> bool:
        """True when (x, y) lies inside the bounds shrunk by ``margin`` on every side.

        >>> Bounds(0, 0, 5, 5).contains(1.0, 1.0, margin=0.5)
        True
        """
        return self.xmin + margin <= x <= self.xmax - margin and self.ymin + margin <= y <= self.ymax - margin


@dataclass(frozen=True)
class PolygonObstacle:
    """A simple polygon (convex or not), counter-clockwise or clockwise, extruded to ``height``."""

    points: tuple[tuple[float, float], ...]  # [m], at least 3, not closed (last != first)
    height: float = DEFAULT_OBSTACLE_HEIGHT_M  # [m]


@dataclass(frozen=True)
class CircleObstacle:
    """A disc of ``radius`` around ``center``, extruded to a cylinder of ``height``."""

    center: tuple[float, float]  # [m]
    radius: float  # [m], > 0
    height: float = DEFAULT_OBSTACLE_HEIGHT_M  # [m]


Obstacle = PolygonObstacle | CircleObstacle


@dataclass(frozen=True)
class World:
    """Bounds plus obstacles. Obstacles may touch or overlap; walls count as obstacles."""

    bounds: Bounds
    obstacles: tuple[Obstacle, ...] = ()
