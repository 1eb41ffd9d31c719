"""Build a :class:`turnpath_hil.world.World` as static PyBullet bodies in one explicit client.

Ground plane, four walls standing just outside the bounds (their inner faces on the bounds),
every obstacle extruded from z = 0 to its height: convex polygons as one convex hull, concave
polygons as several convex pieces (:func:`turnpath_hil.sim.decompose.convex_pieces`, so a notch
stays free), circles as cylinders.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Literal

import pybullet as p

from turnpath_hil.sim.decompose import convex_pieces
from turnpath_hil.world import CircleObstacle, PolygonObstacle, World

__all__ = ["WALL", "WALL_HEIGHT_M", "WALL_THICKNESS_M", "WorldBodies", "build_world", "remove_world"]

log = logging.getLogger(__name__)

WALL: Literal["wall"] = "wall"
WALL_HEIGHT_M = 0.5
WALL_THICKNESS_M = 0.1
FLOOR_FRICTION = 1.0
OBSTACLE_FRICTION = 0.5

#: Walls and obstacles are static rigid bodies (``useMaximalCoordinates``) that sleep and never
#: wake: Bullet skips them in its per-step work on bodies, and a robot (awake: PyBullet bodies do
#: not sleep unless asked) still collides with them and the lidar's rays still hit them. 200
#: obstacles made a tick 2.8x slower than 5 as fixed-base multibodies, 1.5x as awake rigid
#: bodies, 1.1x asleep (docs/simulator.md, "Static bodies"; docs/benchmarks.md).
STATIC_ASLEEP = p.ACTIVATION_STATE_SLEEP | p.ACTIVATION_STATE_DISABLE_WAKEUP

Label = int | Literal["wall"]


@dataclass(frozen=True)
class WorldBodies:
    """PyBullet body ids of one built world.

    ``labels`` maps every static body to the obstacle index in ``World.obstacles`` it belongs to
    (a concave obstacle owns several bodies) or to ``"wall"``.
    """

    ground: int
    labels: dict[int, Label]

    def label_of(self, body: int) -> Label | None:
        """The obstacle index or ``"wall"`` for ``body``; ``None`` for the ground or unknown bodies."""
        return self.labels.get(body)


def _prism(cid: int, ring: tuple[tuple[float, float], ...], height: float, gui: bool) -> int:
    vertices = [(x, y, z) for x, y in ring for z in (0.0, height)]
    shape = p.createCollisionShape(p.GEOM_MESH, vertices=vertices, physicsClientId=cid)
    visual = -1
    if gui:
        # Visual meshes need triangles: fan the top and bottom, quads on the sides.
        n = len(ring)
        indices: list[int] = []
        for k in range(1, n - 1):
            indices += [0, 2 * (k + 1), 2 * k, 1, 2 * k + 1, 2 * (k + 1) + 1]
        for k in range(n):
            a, b = 2 * k, 2 * ((k + 1) % n)
            indices += [a, b, a + 1, b, b + 1, a + 1]
        visual = p.createVisualShape(
            p.GEOM_MESH, vertices=vertices, indices=indices, rgbaColor=(0.6, 0.4, 0.3, 1), physicsClientId=cid
        )
    return p.createMultiBody(
        baseMass=0.0,
        baseCollisionShapeIndex=shape,
        baseVisualShapeIndex=visual,
        basePosition=(0.0, 0.0, 0.0),
        useMaximalCoordinates=True,
        physicsClientId=cid,
    )


def build_world(cid: int, world: World, *, gui: bool = False) -> WorldBodies:
    """Create ground, walls and obstacles of ``world`` in client ``cid`` and label every body."""
    plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid)
    # Headless, the ground gets a speck of an invisible visual shape: without one PyBullet's
    # renderer builds a textured plane for it (2-20 ms per world, a tenth of a paper simulate()).
    speck = -1
    if not gui:
        speck = p.createVisualShape(
            p.GEOM_BOX, halfExtents=(1e-3, 1e-3, 1e-3), rgbaColor=(0, 0, 0, 0), physicsClientId=cid
        )
    ground = p.createMultiBody(
        baseMass=0.0, baseCollisionShapeIndex=plane, baseVisualShapeIndex=speck, physicsClientId=cid
    )
    # PyBullet multiplies friction coefficients: the floor's 1.0 leaves the robot's URDF values as they are.
    p.changeDynamics(ground, -1, lateralFriction=FLOOR_FRICTION, physicsClientId=cid)
    labels: dict[int, Label] = {}

    b = world.bounds
    t, h = WALL_THICKNESS_M, WALL_HEIGHT_M
    cx, cy = (b.xmin + b.xmax) / 2.0, (b.ymin + b.ymax) / 2.0
    walls = (
        ((b.width / 2 + t, t / 2), (cx, b.ymin - t / 2)),
        ((b.width / 2 + t, t / 2), (cx, b.ymax + t / 2)),
        ((t / 2, b.height / 2 + t), (b.xmin - t / 2, cy)),
        ((t / 2, b.height / 2 + t), (b.xmax + t / 2, cy)),
    )
    for (hx, hy), (x, y) in walls:
        half = (hx, hy, h / 2)
        shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
        visual = (
            p.createVisualShape(
                p.GEOM_BOX, halfExtents=half, rgbaColor=(0.5, 0.5, 0.5, 1), physicsClientId=cid
            )
            if gui
            else -1
        )
        body = p.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=shape,
            baseVisualShapeIndex=visual,
            basePosition=(x, y, h / 2),
            useMaximalCoordinates=True,
            physicsClientId=cid,
        )
        labels[body] = WALL

    for index, obstacle in enumerate(world.obstacles):
        if isinstance(obstacle, CircleObstacle):
            shape = p.createCollisionShape(
                p.GEOM_CYLINDER, radius=obstacle.radius, height=obstacle.height, physicsClientId=cid
            )
            visual = (
                p.createVisualShape(
                    p.GEOM_CYLINDER,
                    radius=obstacle.radius,
                    length=obstacle.height,
                    rgbaColor=(0.6, 0.4, 0.3, 1),
                    physicsClientId=cid,
                )
                if gui
                else -1
            )
            body = p.createMultiBody(
                baseMass=0.0,
                baseCollisionShapeIndex=shape,
                baseVisualShapeIndex=visual,
                basePosition=(obstacle.center[0], obstacle.center[1], obstacle.height / 2),
                useMaximalCoordinates=True,
                physicsClientId=cid,
            )
            labels[body] = index
        elif isinstance(obstacle, PolygonObstacle):
            pieces = convex_pieces(obstacle.points)
            for ring in pieces:
                labels[_prism(cid, ring, obstacle.height, gui)] = index
            log.debug("obstacle %d: %d convex piece(s)", index, len(pieces))
        else:  # pragma: no cover - World only holds the two kinds
            raise TypeError(f"unknown obstacle type {type(obstacle).__name__}")
    for body in labels:
        p.changeDynamics(
            body,
            -1,
            lateralFriction=OBSTACLE_FRICTION,
            restitution=0.0,
            activationState=STATIC_ASLEEP,
            physicsClientId=cid,
        )
    return WorldBodies(ground=ground, labels=labels)


def remove_world(cid: int, bodies: WorldBodies) -> None:
    """Remove every body of ``bodies`` (ground included) from client ``cid``."""
    for body in (*bodies.labels, bodies.ground):
        p.removeBody(body, physicsClientId=cid)
