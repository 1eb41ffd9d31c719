"""Seeded random scenes: fields of N polygon obstacles, and writing them as scenario YAML.

Every draw goes through the ``numpy.random.Generator`` passed in, so one seed gives one scene.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import yaml

from turnpath_hil.world import Bounds, CircleObstacle, Obstacle, PolygonObstacle, World

__all__ = ["random_polygon", "random_triangles", "random_world", "scenario_dict", "slalom", "write_scenario"]


def random_polygon(
    rng: np.random.Generator, center: tuple[float, float], radius: float, convex: bool = False
) -> PolygonObstacle:
    """A simple polygon of 3-7 vertices around ``center`` (convex or not, never self-intersecting).

    >>> p = random_polygon(np.random.default_rng(1), (0.0, 0.0), 1.0)
    >>> 3 <= len(p.points) <= 7
    True
    """
    n = int(rng.integers(3, 8))
    # Strictly increasing vertex angles around the centre: the polygon is simple, and for n >= 4
    # every angular gap is below π so it is star-shaped around its centre.
    angles = np.linspace(0, 2 * math.pi, n, endpoint=False) + rng.uniform(0, 2 * math.pi / n * 0.6, n)
    radii = np.full(n, radius) if convex else radius * rng.uniform(0.45, 1.0, n)
    pts = tuple(
        (round(float(center[0] + r * math.cos(a)), 6), round(float(center[1] + r * math.sin(a)), 6))
        for a, r in zip(angles, radii, strict=True)
    )
    return PolygonObstacle(pts)


def random_world(
    rng: np.random.Generator,
    n_obstacles: int,
    size_m: float = 6.0,
    obstacle_radius_m: tuple[float, float] = (0.08, 0.3),
    circle_fraction: float = 0.0,
    keep_free: tuple[tuple[float, float], ...] = (),
    keep_free_radius_m: float = 0.5,
) -> World:
    """A square world of side ``size_m`` with ``n_obstacles`` random polygons (some circles).

    Obstacles never cover the points in ``keep_free`` (within ``keep_free_radius_m``), so a start
    and a goal placed there are valid. Obstacles may touch or overlap each other.

    >>> a = random_world(np.random.default_rng(7), 10)
    >>> a == random_world(np.random.default_rng(7), 10), len(a.obstacles)
    (True, 10)
    """
    obstacles: list[Obstacle] = []
    lo, hi = obstacle_radius_m
    margin = hi + 0.05
    while len(obstacles) < n_obstacles:
        c = rng.uniform(margin, size_m - margin, 2)
        r = float(rng.uniform(lo, hi))
        if any(math.hypot(c[0] - k[0], c[1] - k[1]) < r + keep_free_radius_m for k in keep_free):
            continue
        center = (float(c[0]), float(c[1]))
        if rng.uniform() < circle_fraction:
            obstacles.append(CircleObstacle((round(center[0], 6), round(center[1], 6)), round(r * 0.7, 6)))
        else:
            obstacles.append(random_polygon(rng, center, r))
    return World(Bounds(0.0, 0.0, size_m, size_m), tuple(obstacles))


def random_triangles(
    rng: np.random.Generator,
    n_obstacles: int,
    size_m: float,
    radius_m: float,
    keep_free_segment: tuple[tuple[float, float], tuple[float, float]] | None = None,
    keep_free_radius_m: float = 0.5,
) -> World:
    """A square world of ``n_obstacles`` tiny random triangles, drawn vectorised (10^6 in seconds).

    Triangles whose centre lies within ``keep_free_radius_m + radius_m`` of ``keep_free_segment``
    are left out (so the world may hold fewer than asked): its two ends then see each other.

    >>> w = random_triangles(np.random.default_rng(3), 100, 10.0, 0.05, ((1.0, 5.0), (9.0, 5.0)))
    >>> w == random_triangles(np.random.default_rng(3), 100, 10.0, 0.05, ((1.0, 5.0), (9.0, 5.0)))
    True
    """
    centre = rng.uniform(radius_m, size_m - radius_m, (n_obstacles, 2))
    angle = rng.uniform(0, 2 * math.pi, (n_obstacles, 1)) + np.array([0.0, 2.1, 4.2])[None, :]
    pts = np.round(centre[:, None, :] + radius_m * np.stack([np.cos(angle), np.sin(angle)], axis=2), 6)
    if keep_free_segment is not None:
        a, b = (np.asarray(p, dtype=float) for p in keep_free_segment)
        ab = b - a
        t = np.clip(((centre - a) @ ab) / float(ab @ ab), 0.0, 1.0)
        d = np.hypot(*(centre - a - t[:, None] * ab).T)
        pts = pts[d > keep_free_radius_m + radius_m]
    obstacles = tuple(PolygonObstacle(tuple(map(tuple, tri))) for tri in pts.tolist())
    return World(Bounds(0.0, 0.0, size_m, size_m), obstacles)


def scenario_dict(
    name: str,
    world: World,
    start: tuple[float, float, float],
    goal: tuple[float, float] | None,
    safety_radius: float,
    description: str = "",
) -> dict[str, object]:
    """The scenario-file mapping (units m) for a world."""
    b = world.bounds
    obs: list[dict[str, object]] = []
    for o in world.obstacles:
        if isinstance(o, CircleObstacle):
            obs.append({"circle": [o.center[0], o.center[1], o.radius]})
        else:
            obs.append({"polygon": [[x, y] for x, y in o.points]})
    out: dict[str, object] = {"name": name}
    if description:
        out["description"] = description
    out.update(
        {
            "units": "m",
            "bounds": [b.xmin, b.ymin, b.xmax, b.ymax],
            "obstacles": obs,
            "robot": {"start": list(start)},
            "safety_radius": safety_radius,
        }
    )
    if goal is not None:
        out["goal"] = list(goal)
    return out


def write_scenario(path: str | Path, data: dict[str, object]) -> Path:
    """Write a scenario mapping as YAML (flow style for coordinate lists)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    text = yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=110)
    p.write_text(text, encoding="utf-8")
    return p


def slalom(
    bars: int,
    *,
    spacing_m: float = 0.45,
    width_m: float = 0.1,
    tip_vertices: int = 6,
    safety_radius: float = 0.15,
    name: str = "slalom",
) -> dict[str, object]:
    """A slalom: ``bars`` bars from the floor and the ceiling in turn, each with a rounded tip of
    ``tip_vertices`` corners, so the path winds around every tip (about two segments per tip
    corner: 20 bars give a path of some 250 segments). A scenario mapping, units m.

    >>> sc = slalom(3)
    >>> len(sc["obstacles"]), sc["bounds"]
    (3, [0.0, 0.0, 2.7, 1.6])
    """
    height, reach = 1.6, 1.0  # each bar reaches 1.0 m into the 1.6 m corridor: the bars overlap by 0.4 m
    r = width_m / 2.0
    obstacles: list[dict[str, object]] = []
    for i in range(bars):
        cx = 0.9 + spacing_m * i
        up = i % 2 == 0  # from the floor up; else from the ceiling down
        base, tip = (0.0, reach - r) if up else (height, height - reach + r)
        side = 1.0 if up else -1.0
        arc = [
            (cx + r * math.cos(a), tip + side * r * math.sin(a))
            for a in np.linspace(0.0, math.pi, tip_vertices)
        ]
        points = [(cx + r, base), *arc, (cx - r, base)]
        if not up:
            points.reverse()  # counter-clockwise either way
        obstacles.append({"polygon": [[round(x, 6), round(y, 6)] for x, y in points]})
    length = round(0.9 + spacing_m * (bars - 1) + 0.9, 6)
    return {
        "name": name,
        "description": f"a slalom of {bars} bars, generated by turnpath_hil.scenegen.slalom",
        "units": "m",
        "bounds": [0.0, 0.0, length, height],
        "obstacles": obstacles,
        "robot": {"start": [0.4, 1.3, 0.0]},
        "safety_radius": safety_radius,
        "goal": [round(length - 0.4, 6), 1.3 if bars % 2 == 0 else 0.3],
    }
