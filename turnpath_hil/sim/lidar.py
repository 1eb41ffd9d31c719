"""A 2-D scanning lidar from ``rayTestBatch`` (CPU only), LDS-01 class by default.

Rays are cast in the horizontal plane at ``height_m`` above the ground, which sits above the
robot's own body (base top at 0.10 m), so the robot never sees itself. Beam ``i`` points at
``angle_min_rad + i * angle_increment`` in the robot frame, counter-clockwise from the heading.
A beam that hits nothing within ``range_max_m`` reads ``range_max_m`` (finite on purpose: JSON
payloads carry no infinities); ``hit`` tells real returns apart.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pybullet as p

from turnpath_hil.kinematics import PlanarPose

__all__ = ["MAX_RAYS", "Lidar", "LidarConfig", "Scan"]

#: Rays per ``rayTestBatch`` call. PyBullet refuses more than ``MAX_RAY_INTERSECTION_BATCH_SIZE``
#: (16,384) and, asked for exactly that many, answers one fewer (measured with pybullet 3.2.7).
MAX_RAYS: int = p.MAX_RAY_INTERSECTION_BATCH_SIZE - 1


@dataclass(frozen=True)
class LidarConfig:
    """Beam count, range and rate of the scanner."""

    beams: int = 360
    range_min_m: float = 0.12
    range_max_m: float = 3.5
    rate_hz: float = 5.0
    height_m: float = 0.15  # above the ground, over the robot body
    angle_min_rad: float = -math.pi

    def __post_init__(self) -> None:
        if not (self.beams >= 1 and 0.0 <= self.range_min_m < self.range_max_m and self.rate_hz > 0.0):
            raise ValueError(f"invalid lidar config {self}")

    @property
    def angle_increment_rad(self) -> float:
        return 2.0 * math.pi / self.beams


@dataclass(frozen=True)
class Scan:
    """One sweep; ``ranges`` [m] per beam, clipped to [range_min, range_max]."""

    angle_min_rad: float
    angle_increment_rad: float
    range_min_m: float
    range_max_m: float
    ranges: tuple[float, ...]
    hit: tuple[bool, ...]


class Lidar:
    """Casts the beams of ``config`` from a planar pose in client ``cid`` (directions precomputed)."""

    def __init__(self, cid: int, config: LidarConfig) -> None:
        self._cid = cid
        self.config = config
        angles = config.angle_min_rad + config.angle_increment_rad * np.arange(config.beams)
        self._cos, self._sin = np.cos(angles), np.sin(angles)

    def scan(self, pose: PlanarPose) -> Scan:
        """One sweep from ``pose``."""
        return self.scans([pose])[0]

    def scans(self, poses: Sequence[PlanarPose]) -> list[Scan]:
        """One sweep from each pose, every beam of every sweep in one ``rayTestBatch`` (in batches
        of at most :data:`MAX_RAYS`): each ray is cast on its own, so a sweep reads the same
        whether it was cast alone or with others; only the calls into PyBullet are fewer."""
        c = self.config
        n = c.beams
        origins: list[list[float]] = []
        ends: list[list[float]] = []
        for pose in poses:
            heading_cos, heading_sin = math.cos(pose.yaw), math.sin(pose.yaw)
            # Beam direction in the world frame: rotate the robot-frame unit vectors by yaw.
            dx = heading_cos * self._cos - heading_sin * self._sin
            dy = heading_sin * self._cos + heading_cos * self._sin
            end = np.empty((n, 3))
            end[:, 0] = pose.x + c.range_max_m * dx
            end[:, 1] = pose.y + c.range_max_m * dy
            end[:, 2] = c.height_m
            origins += [[pose.x, pose.y, c.height_m]] * n  # (one list per sweep: PyBullet only reads it)
            ends += end.tolist()
        results: list[Any] = []
        for at in range(0, len(ends), MAX_RAYS):
            starts, stops = origins[at : at + MAX_RAYS], ends[at : at + MAX_RAYS]
            batch = p.rayTestBatch(starts, stops, physicsClientId=self._cid)
            if len(batch) != len(stops):
                raise RuntimeError(f"rayTestBatch answered {len(batch)} of {len(stops)} rays")
            results += batch
        # Each result is (body, link, fraction, position, normal); body -1 is no hit.
        rmin, rmax = c.range_min_m, c.range_max_m
        sweeps = []
        for k in range(len(poses)):
            sweep = results[k * n : (k + 1) * n]
            ranges = tuple(max(rmin, r[2] * rmax) if r[0] >= 0 else rmax for r in sweep)
            hits = tuple(r[0] >= 0 for r in sweep)
            sweeps.append(Scan(c.angle_min_rad, c.angle_increment_rad, rmin, rmax, ranges, hits))
        return sweeps
