"""The static world (sim/bodies.py): fixed, labelled bodies whose count does not change the physics."""

from __future__ import annotations

import pybullet as p
import pytest

from turnpath_hil.kinematics import PlanarPose
from turnpath_hil.sim.engine import SimEngine
from turnpath_hil.world import Bounds, CircleObstacle, World

#: A row of 20 posts along y = 0, 0.5 m apart; the robot starts 0.5 m below the one it should hit.
POSTS = World(
    Bounds(-1.0, -1.0, 11.0, 1.0), tuple(CircleObstacle((0.5 * i + 0.25, 0.0), 0.1) for i in range(20))
)


@pytest.mark.parametrize("index", [0, 7, 19], ids=lambda i: f"post{i}")
def test_a_robot_driving_into_one_of_many_obstacles_reports_that_one_and_it_stays_put(index: int) -> None:
    x = 0.5 * index + 0.25
    with SimEngine(POSTS, [PlanarPose(x, -0.5, 1.5707963267948966)]) as sim:
        body = next(b for b, label in sim.world_bodies.labels.items() if label == index)
        before = p.getBasePositionAndOrientation(body, physicsClientId=sim.client_id)
        sim.robots[0].apply_wheel_command(10.0, 10.0)
        begun = []
        for _ in range(150):  # 3 s: the last second pushes against the post
            begun += sim.step_tick()
        assert [c.label for c in begun] == [index]
        assert begun[0].x == pytest.approx(x, abs=0.02) and begun[0].y == pytest.approx(-0.1, abs=0.01)
        assert {c.label for c in sim.robots[0].contacts()} == {index}
        assert p.getBasePositionAndOrientation(body, physicsClientId=sim.client_id) == before
        assert sim.robots[0].ground_truth().pose.y < -0.1


def test_obstacles_far_from_the_robot_do_not_change_its_ground_truth() -> None:
    # The robot's circle passes 2 cm from the near post (close enough for Bullet to track the pair).
    near = CircleObstacle((0.0, -0.713), 0.1)
    far = tuple(CircleObstacle((4.0 + 0.3 * (i % 20), -4.5 + 0.3 * (i // 20)), 0.1) for i in range(200))
    bounds = Bounds(-2.0, -5.0, 10.0, 2.0)
    truths = []
    for world in (World(bounds, (near,)), World(bounds, (near, *far))):
        with SimEngine(world, [PlanarPose(0.0, 0.0, 0.0)]) as sim:
            sim.robots[0].apply_wheel_command(8.0, 4.0)  # a right-hand circle of R = 0.24 m
            trace = []
            for _ in range(400):
                assert sim.step_tick() == ()
                trace.append(sim.robots[0].ground_truth())
            truths.append(trace)
    assert truths[0] == truths[1]
