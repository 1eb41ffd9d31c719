"""The world as a ``nav_msgs/OccupancyGrid``: what a ROS map server would hand Nav2.

A cell is occupied (100) when its square touches an obstacle (a conservative raster: no obstacle
is ever thinner on the map than in the world) or lies on the outer ring of the bounds, where our
walls stand; every other cell is free (0). There is no unknown (-1): the world is known. Rows run
along +y from the bounds' lower-left corner, which is the grid's origin, cells along +x in a row
(ROS's row-major layout, ``data[row * width + col]``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely

from turnpath_hil.geometry.obstacles import raw_obstacle_geometry
from turnpath_hil.world import World

__all__ = ["FREE", "OCCUPIED", "GridMap", "rasterise"]

FREE = 0
OCCUPIED = 100
MAX_CELLS = 4_000_000  # 4 MB of int8 on the wire; a finer grid is refused with a reason


@dataclass(frozen=True)
class GridMap:
    """An occupancy grid in the map frame."""

    resolution_m: float  # [m] edge of one square cell
    width: int  # cells along x
    height: int  # cells along y
    origin_x: float  # [m] lower-left corner of cell (0, 0)
    origin_y: float  # [m]
    data: bytes  # width * height int8 values, row-major from the origin

    def cell(self, x: float, y: float) -> int:
        """The value of the cell holding (x, y) [m]."""
        col = int((x - self.origin_x) // self.resolution_m)
        row = int((y - self.origin_y) // self.resolution_m)
        if not (0 <= col < self.width and 0 <= row < self.height):
            raise ValueError(f"({x}, {y}) is outside the map")
        return int(np.int8(self.data[row * self.width + col]))


def rasterise(world: World, resolution_m: float = 0.05) -> GridMap:
    """Rasterise ``world`` at ``resolution_m``.

    >>> from turnpath_hil.world import Bounds, CircleObstacle
    >>> g = rasterise(World(Bounds(0, 0, 1, 1), (CircleObstacle((0.5, 0.5), 0.1),)), 0.1)
    >>> g.width, g.height, g.cell(0.5, 0.5), g.cell(0.25, 0.25), g.cell(0.05, 0.5)
    (10, 10, 100, 0, 100)
    """
    if not (resolution_m > 0 and math.isfinite(resolution_m)):
        raise ValueError(f"map resolution must be a positive number of metres, got {resolution_m}")
    b = world.bounds
    width = max(1, math.ceil(b.width / resolution_m - 1e-9))
    height = max(1, math.ceil(b.height / resolution_m - 1e-9))
    if width * height > MAX_CELLS:
        raise ValueError(
            f"a {resolution_m} m map of this world has {width} x {height} cells, over {MAX_CELLS}; "
            "choose a coarser resolution"
        )
    grid = np.full((height, width), FREE, dtype=np.int8)
    grid[0, :] = grid[-1, :] = grid[:, 0] = grid[:, -1] = OCCUPIED  # the walls on the bounds
    shapes = raw_obstacle_geometry(world)
    if shapes:
        union = shapely.unary_union(shapes)
        shapely.prepare(union)
        x0 = b.xmin + resolution_m * np.arange(width)
        y0 = b.ymin + resolution_m * np.arange(height)
        gx, gy = np.meshgrid(x0, y0)  # rows along y, as the grid
        cells = shapely.box(gx, gy, gx + resolution_m, gy + resolution_m)
        grid[shapely.intersects(union, cells)] = OCCUPIED
    return GridMap(resolution_m, width, height, b.xmin, b.ymin, grid.tobytes())
