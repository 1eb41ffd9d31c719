"""Tangent lines between danger circles (§4.4.2) and angle helpers, vectorised over numpy arrays.

A danger circle is traversed counter-clockwise (orientation ``+1``) or clockwise (``-1``). Its *signed
radius* is ``s = orientation * radius``; a point is a circle of radius 0. A directed line that leaves
circle 1 with orientation ``o1`` and reaches circle 2 with orientation ``o2`` touches both tangentially,
so a path made of such lines and arcs on the circles is G1 (§4.4.2: the turning points).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["TWO_PI", "ccw_delta", "ccw_delta_float", "directed_tangents", "wrap_to_2pi"]

TWO_PI = 2.0 * math.pi


def wrap_to_2pi(angle: ArrayLike) -> NDArray[np.float64]:
    """Angles wrapped into ``[0, 2π)``.

    >>> float(wrap_to_2pi(-math.pi / 2))
    4.71238898038469
    """
    wrapped: NDArray[np.float64] = np.mod(np.asarray(angle, dtype=float), TWO_PI)
    return wrapped


def ccw_delta(from_angle: ArrayLike, to_angle: ArrayLike, eps: float = 1e-9) -> NDArray[np.float64]:
    """Counter-clockwise angle from ``from_angle`` to ``to_angle`` in ``[0, 2π)``.

    Differences within ``eps`` of a full turn count as 0 (a tangent point met again after rounding).

    >>> round(float(ccw_delta(3 * math.pi / 2, 0.0)), 6)
    1.570796
    >>> float(ccw_delta(1.0, 1.0 - 1e-13))
    0.0
    """
    d = np.mod(np.asarray(to_angle, dtype=float) - np.asarray(from_angle, dtype=float), TWO_PI)
    return np.where(d > TWO_PI - eps, 0.0, d)


def ccw_delta_float(from_angle: float, to_angle: float, eps: float = 1e-9) -> float:
    """:func:`ccw_delta` of two Python floats, bit for bit (Python's float ``%`` and ``np.mod``
    are the same operation), without numpy's per-call cost: for the planner's search loop.

    >>> ccw_delta_float(3 * math.pi / 2, 0.0) == float(ccw_delta(3 * math.pi / 2, 0.0))
    True
    """
    d = (to_angle - from_angle) % TWO_PI
    return 0.0 if d > TWO_PI - eps else d


def directed_tangents(
    c1: ArrayLike, s1: ArrayLike, c2: ArrayLike, s2: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Directed common tangents from circle 1 to circle 2 given signed radii.

    ``c1``, ``c2`` are ``(..., 2)`` centres, ``s1``, ``s2`` signed radii (``+r`` counter-clockwise,
    ``-r`` clockwise, ``0`` a point). The line leaves circle 1 at ``t1`` and arrives at ``t2``; the
    circle centre lies left of the direction of travel for ``s > 0``, right for ``s < 0``.
    Returns ``(t1, t2, valid)``; ``valid`` is false where no such tangent exists.

    >>> t1, t2, ok = directed_tangents([2.0, 0.0], 0.0, [0.0, 0.0], 1.0)
    >>> np.round(t2, 4).tolist(), bool(ok)
    ([0.5, 0.866], True)
    """
    c1 = np.asarray(c1, dtype=float)
    c2 = np.asarray(c2, dtype=float)
    s1 = np.asarray(s1, dtype=float)
    s2 = np.asarray(s2, dtype=float)
    d_vec = c2 - c1
    dist = np.hypot(d_vec[..., 0], d_vec[..., 1])
    ds = s2 - s1
    valid = dist > np.abs(ds) * (1.0 + 1e-12)
    # Tangent exactly degenerate (point on a circle): keep it, the tangent point is the point itself.
    valid |= (
        (dist > 0) & (np.abs(dist - np.abs(ds)) <= 1e-12 * np.maximum(dist, 1.0)) & ((s1 == 0) | (s2 == 0))
    )
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.clip(np.where(dist > 0, ds / np.where(dist > 0, dist, 1.0), 0.0), -1.0, 1.0)
    beta = np.arctan2(d_vec[..., 1], d_vec[..., 0])
    gamma = beta + np.arccos(ratio)
    n = np.stack([np.cos(gamma), np.sin(gamma)], axis=-1)
    t1 = c1 - s1[..., None] * n
    t2 = c2 - s2[..., None] * n
    return t1, t2, valid
