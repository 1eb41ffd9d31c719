"""Drawing a scene: obstacles, inflated danger zones, danger circles, candidate sides, path, trajectory.

matplotlib (Agg backend) is imported inside the functions, so importing this module is cheap and
needs no display.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from turnpath_hil.geometry import cspace_obstacles, raw_obstacle_geometry
from turnpath_hil.planner.path import ArcSegment, NoPath, PlannedPath
from turnpath_hil.text import printable
from turnpath_hil.world import World

__all__ = ["draw_scene"]

_SIDE_STYLE = (("#1f77b4", "left list (§4.5)"), ("#2ca02c", "right list (§4.5)"))


def _fill(ax: Any, geom: Any, **kw: Any) -> None:
    from matplotlib.patches import PathPatch
    from matplotlib.path import Path as MplPath

    parts = getattr(geom, "geoms", [geom])
    for poly in parts:
        if poly.is_empty or poly.geom_type != "Polygon":
            continue
        verts, codes = [], []
        for ring in [poly.exterior, *poly.interiors]:
            c = np.asarray(ring.coords)
            verts.append(c)
            codes += [MplPath.MOVETO] + [MplPath.LINETO] * (len(c) - 2) + [MplPath.CLOSEPOLY]
        ax.add_patch(PathPatch(MplPath(np.concatenate(verts), codes), **kw))
        kw.pop("label", None)


def _used_circles(path: PlannedPath) -> list[tuple[tuple[float, float], float]]:
    return [(s.center, s.radius) for s in path.segments if isinstance(s, ArcSegment)]


def draw_scene(
    world: World,
    safety_radius: float,
    out_png: str | Path,
    path: PlannedPath | None = None,
    candidates: Sequence[PlannedPath | NoPath] = (),
    trajectory: ArrayLike | None = None,
    start: tuple[float, float] | None = None,
    goal: tuple[float, float] | None = None,
    title: str | None = None,
) -> Path:
    """Write a PNG of the scene. ``candidates`` are the left/right alternatives of §4.5 (drawn
    dashed with their lengths); ``trajectory`` an (N, 2) array of driven positions [m]."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Rectangle

    R = float(safety_radius)
    b = world.bounds
    fig, ax = plt.subplots(figsize=(9.5, 6.5 * max(0.5, min(2.0, b.height / b.width))), dpi=110)
    ax.set_facecolor("white")
    _fill(
        ax,
        cspace_obstacles(world, R),
        facecolor="#f4c7c3",
        edgecolor="#e08080",
        lw=0.6,
        label=f"danger zone (R = {R:.2f} m)",
    )
    for k, g in enumerate(raw_obstacle_geometry(world)):
        _fill(ax, g, facecolor="#555555", edgecolor="black", lw=0.8, label="obstacle" if k == 0 else None)
    ax.add_patch(Rectangle((b.xmin, b.ymin), b.width, b.height, fill=False, lw=2.5, edgecolor="black"))

    for k, cand in enumerate(candidates[:2]):
        color, side = _SIDE_STYLE[k]
        if isinstance(cand, NoPath):
            ax.plot([], [], color=color, ls="--", label=f"{side}: no path")
            continue
        pts = cand.sample(max(R / 8, 1e-3))
        ax.plot(pts[:, 0], pts[:, 1], color=color, ls="--", lw=1.4, label=f"{side}: {cand.length:.3f} m")
        for c, r in _used_circles(cand):
            ax.add_patch(Circle(c, r, fill=False, ls=":", lw=0.8, edgecolor=color))

    if path is not None:
        for k, (c, r) in enumerate(_used_circles(path)):
            ax.add_patch(
                Circle(
                    c,
                    r,
                    fill=False,
                    ls="--",
                    lw=1.0,
                    edgecolor="#b00000",
                    label="danger circle used" if k == 0 else None,
                )
            )
        pts = path.sample(max(R / 8, 1e-3))
        ax.plot(pts[:, 0], pts[:, 1], color="#d62728", lw=2.4, label=f"chosen path: {path.length:.3f} m")
        if path.turning_points:
            tp = np.asarray(path.turning_points)
            ax.plot(tp[:, 0], tp[:, 1], "o", ms=4, mfc="white", mec="#d62728", label="turning points")
    if trajectory is not None:
        tr = np.asarray(trajectory, dtype=float).reshape(-1, 2)
        ax.plot(tr[:, 0], tr[:, 1], color="black", lw=1.0, label="driven trajectory")
    if start is not None:
        ax.plot(*start, "o", ms=9, color="#2ca02c", mec="black", label="start", zorder=5)
    if goal is not None:
        ax.plot(*goal, "*", ms=15, color="gold", mec="black", label="goal", zorder=5)

    pad = 0.03 * max(b.width, b.height)
    ax.set_xlim(b.xmin - pad, b.xmax + pad)
    ax.set_ylim(b.ymin - pad, b.ymax + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, lw=0.3, alpha=0.5)
    if title:
        ax.set_title(printable(title))  # a name from a file: no escapes, no lone surrogates
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, framealpha=0.9)
    fig.tight_layout()
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
