"""The pure stepping engine through the real wheel joints: kinematics, encoders, contacts, lidar."""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest
from hypothesis import given
from hypothesis import strategies as st

from turnpath_hil.kinematics import PlanarPose, twist_to_wheels, wheels_to_twist, wrap_to_pi
from turnpath_hil.robot_model import load_robot_model
from turnpath_hil.sim.engine import OtherRobot, SimEngine, steps_for_tick
from turnpath_hil.sim.lidar import LidarConfig
from turnpath_hil.sim.robot import DEFAULT_MAX_WHEEL_ACCEL_RAD_S2, EncoderModel
from turnpath_hil.world import Bounds, CircleObstacle, PolygonObstacle, World

MODEL = load_robot_model()
OPEN = World(Bounds(-3.0, -3.0, 3.0, 3.0))


def run_ticks(sim: SimEngine, n: int) -> None:
    for _ in range(n):
        sim.step_tick()


def test_tick_schedule_is_5_5_5_5_4_and_exact_over_a_period() -> None:
    assert [steps_for_tick(k, 240, 50) for k in range(10)] == [5, 5, 5, 5, 4] * 2
    assert sum(steps_for_tick(k, 240, 50) for k in range(50)) == 240
    assert [steps_for_tick(k, 240, 60) for k in range(3)] == [4, 4, 4]


def test_drive_straight_one_metre_odometry_matches_ground_truth() -> None:
    with SimEngine(OPEN, [PlanarPose(0.0, 0.0, 0.0)]) as sim:
        sim.robots[0].apply_wheel_command(6.0, 6.0)
        while sim.robots[0].odometry().pose.x < 1.0:
            sim.step_tick()
            assert sim.tick < 400
        sim.robots[0].apply_wheel_command(0.0, 0.0)
        run_ticks(sim, 25)
        odo, truth = sim.robots[0].odometry(), sim.robots[0].ground_truth()
        # Quantised encoders (4096 ticks/rev) and tyre slip: within 1 % of the distance.
        assert truth.pose.x == pytest.approx(odo.pose.x, abs=0.01)
        assert abs(truth.pose.y) < 0.005 and abs(odo.pose.y) < 0.005
        assert abs(wrap_to_pi(truth.pose.yaw - odo.pose.yaw)) < 0.01
        assert abs(truth.twist.v) < 1e-3  # stopped


def spin_one_turn(sim: SimEngine, left: float, right: float, max_ticks: int) -> None:
    """Spin with these wheel speeds until odometry has turned a full turn, then stop and settle
    for 25 ticks (also bench/physics_rate.py's measurement)."""
    sim.robots[0].apply_wheel_command(left, right)
    turned, prev = 0.0, sim.robots[0].odometry().pose.yaw
    while turned < 2.0 * math.pi:
        sim.step_tick()
        yaw = sim.robots[0].odometry().pose.yaw
        turned += wrap_to_pi(yaw - prev)
        prev = yaw
        assert sim.tick < max_ticks
    sim.robots[0].apply_wheel_command(0.0, 0.0)
    run_ticks(sim, 25)


def test_spin_360_degrees_in_place() -> None:
    with SimEngine(OPEN, [PlanarPose(0.5, -0.5, 0.3)]) as sim:
        spin_one_turn(sim, -4.0, 4.0, 500)
        odo, truth = sim.robots[0].odometry(), sim.robots[0].ground_truth()
        assert abs(wrap_to_pi(truth.pose.yaw - odo.pose.yaw)) < 0.02  # 0.3 % of a turn
        assert math.hypot(truth.pose.x - 0.5, truth.pose.y + 0.5) < 0.005  # turned on the spot
        assert math.hypot(odo.pose.x - 0.5, odo.pose.y + 0.5) < 0.005


def steady_twist(left: float, right: float) -> tuple[float, float, float, float, float]:
    """Drive these wheel speeds past the spin-up (25 ticks), then over 1 s: ground truth's v and
    θ̇, odometry's integrated v and θ̇, and odometry's last θ̇ estimate (also
    bench/physics_rate.py's measurement)."""
    v, _ = wheels_to_twist(left, right, MODEL.wheel_radius_m, MODEL.wheel_separation_m)
    with SimEngine(OPEN, [PlanarPose(0.0, 0.0, 0.0)]) as sim:
        sim.robots[0].apply_wheel_command(left, right)
        run_ticks(sim, 25)  # past the spin-up
        path, turned, odo_path, odo_turned = 0.0, 0.0, 0.0, 0.0
        prev, prev_odo = sim.robots[0].ground_truth(), sim.robots[0].odometry()
        for _ in range(50):
            sim.step_tick()
            now, odo = sim.robots[0].ground_truth(), sim.robots[0].odometry()
            step = math.hypot(now.pose.x - prev.pose.x, now.pose.y - prev.pose.y)
            heading = (
                math.cos(math.atan2(now.pose.y - prev.pose.y, now.pose.x - prev.pose.x) - prev.pose.yaw)
                if step > 0
                else 1.0
            )
            path += math.copysign(step, heading)
            turned += wrap_to_pi(now.pose.yaw - prev.pose.yaw)
            odo_path += math.hypot(odo.pose.x - prev_odo.pose.x, odo.pose.y - prev_odo.pose.y) * (
                1 if v >= 0 else -1
            )
            odo_turned += wrap_to_pi(odo.pose.yaw - prev_odo.pose.yaw)
            prev, prev_odo = now, odo
        duration = 50 * sim.control_dt_s
        return (
            path / duration,
            turned / duration,
            odo_path / duration,
            odo_turned / duration,
            sim.robots[0].odometry().twist.w,
        )


@pytest.mark.parametrize(
    ("left", "right", "rel"),
    [(6.0, 6.0, 0.005), (3.0, 6.0, 0.005), (6.0, 2.0, 0.005), (2.0, 8.0, 0.005), (-4.0, 4.0, 0.005)],
    ids=["straight", "R0.24-left", "R0.16-right", "R0.13-left", "spin"],
)
def test_steady_twist_matches_eq_8_to_12(left: float, right: float, rel: float) -> None:
    v, w = wheels_to_twist(left, right, MODEL.wheel_radius_m, MODEL.wheel_separation_m)
    v_truth, w_truth, v_odo, w_odo, w_estimate = steady_twist(left, right)
    # Ground truth over 1 s: eq. 8 (v) and eq. 12 (θ̇) within the scrub, plus a small floor.
    assert v_truth == pytest.approx(v, abs=rel * abs(v) + 2e-3)
    assert w_truth == pytest.approx(w, abs=rel * abs(w) + 5e-3)
    # Odometry integrates the same equations from the encoders.
    assert v_odo == pytest.approx(v, abs=0.01 * abs(v) + 2e-3)
    assert w_odo == pytest.approx(w, abs=0.01 * abs(w) + 5e-3)
    # One encoder tick over the shortest (4-step) interval is the resolution of the speed estimate.
    w_quantum = (2 * math.pi / 4096) * MODEL.wheel_radius_m / MODEL.wheel_separation_m / (4 / 240)
    assert w_estimate == pytest.approx(w, abs=0.02 * abs(w) + 1.5 * w_quantum)


@given(v=st.floats(-1.0, 1.0), w=st.floats(-5.0, 5.0))
def test_twist_wheel_round_trip(v: float, w: float) -> None:
    left, right = twist_to_wheels(v, w, MODEL.wheel_radius_m, MODEL.wheel_separation_m)
    v2, w2 = wheels_to_twist(left, right, MODEL.wheel_radius_m, MODEL.wheel_separation_m)
    assert v2 == pytest.approx(v, abs=1e-9) and w2 == pytest.approx(w, abs=1e-9)
    # θ̇ = (v_R − v_L) / (2a): the wheel rim speed difference over the separation.
    assert (right - left) * MODEL.wheel_radius_m / MODEL.wheel_separation_m == pytest.approx(w, abs=1e-9)


def test_commands_saturate_at_the_motor_limit() -> None:
    with SimEngine(OPEN, [PlanarPose(0.0, 0.0, 0.0)]) as sim:
        assert sim.robots[0].apply_wheel_command(100.0, -100.0) == (
            MODEL.max_wheel_speed_rad_s,
            -MODEL.max_wheel_speed_rad_s,
        )
        run_ticks(sim, 50)
        wheels = sim.robots[0].wheels()
        assert abs(wheels.left_speed_rad_s) <= MODEL.max_wheel_speed_rad_s * 1.01
        assert abs(wheels.right_speed_rad_s) <= MODEL.max_wheel_speed_rad_s * 1.01
        with pytest.raises(ValueError, match="finite"):
            sim.robots[0].apply_wheel_command(math.nan, 0.0)


def test_motors_ramp_at_their_acceleration_limit_so_tyres_do_not_slip() -> None:
    with SimEngine(OPEN, [PlanarPose(0.0, 0.0, 0.0)]) as sim:
        accel = sim.max_wheel_accel_rad_s2
        assert accel == DEFAULT_MAX_WHEEL_ACCEL_RAD_S2 > 0
        sim.robots[0].apply_wheel_command(10.0, 10.0)
        sim.step_tick()  # 5 physics steps
        assert sim.robots[0].wheels().left_speed_rad_s == pytest.approx(accel * 5 / 240, abs=0.05)
        run_ticks(sim, 49)
        sim.robots[0].apply_wheel_command(-10.0, -10.0)  # full reversal
        run_ticks(sim, 50)
        sim.robots[0].apply_wheel_command(0.0, 0.0)
        run_ticks(sim, 25)
        assert sim.robots[0].odometry().pose.x == pytest.approx(sim.robots[0].ground_truth().pose.x, abs=5e-4)
    with SimEngine(OPEN, [PlanarPose(0.0, 0.0, 0.0)], max_wheel_accel_rad_s2=0.0) as sim:
        sim.robots[0].apply_wheel_command(10.0, 10.0)
        sim.step_tick()
        assert sim.robots[0].wheels().left_speed_rad_s == pytest.approx(10.0, abs=0.05)  # unlimited: at once
        run_ticks(sim, 49)
        assert (
            sim.robots[0].odometry().pose.x - sim.robots[0].ground_truth().pose.x > 3e-3
        )  # and the tyre slipped


def _drive(seed: int, encoder: EncoderModel) -> list[tuple[float, ...]]:
    commands = [(5.0, 5.0)] * 40 + [(2.0, 6.0)] * 40 + [(-3.0, 3.0)] * 20
    out = []
    with SimEngine(
        OPEN, [PlanarPose(0.0, 0.0, 0.0)], encoder=encoder, rng=np.random.default_rng(seed)
    ) as sim:
        for left, right in commands:
            sim.robots[0].apply_wheel_command(left, right)
            sim.step_tick()
            o = sim.robots[0].odometry()
            out.append((o.pose.x, o.pose.y, o.pose.yaw, o.twist.v, o.twist.w))
    return out


def test_same_commands_give_identical_odometry() -> None:
    assert _drive(0, EncoderModel()) == _drive(0, EncoderModel())


def test_seeded_encoder_noise_is_reproducible_and_seed_dependent() -> None:
    noisy = EncoderModel(noise_std_rad=0.002, slip_std=0.01)
    a, b, c = _drive(7, noisy), _drive(7, noisy), _drive(8, noisy)
    assert a == b
    assert a != c
    assert a != _drive(7, EncoderModel())


BASE_RADIUS_M = 0.1  # urdf/diffbot.urdf base_link collision cylinder


def test_bumping_an_obstacle_reports_one_contact_event() -> None:
    world = World(
        Bounds(-1.0, -1.0, 3.0, 1.0), (PolygonObstacle(((1.0, -0.5), (1.4, -0.5), (1.4, 0.5), (1.0, 0.5))),)
    )
    with SimEngine(world, [PlanarPose(0.0, 0.0, 0.0)]) as sim:
        sim.robots[0].apply_wheel_command(8.0, 8.0)
        begun = []
        for _ in range(200):
            begun += sim.step_tick()
            if begun:
                break
        assert len(begun) == 1 and begun[0].label == 0
        assert begun[0].x == pytest.approx(1.0, abs=0.01)
        assert abs(begun[0].y) < 0.05
        # Pushing on: still touching, but no new event.
        for _ in range(10):
            assert sim.step_tick() == ()
        assert [c.label for c in sim.robots[0].contacts()][:1] == [0]
        assert (
            sim.robots[0].ground_truth().pose.x < 1.0 - BASE_RADIUS_M + 0.01
        )  # the base's front is what touches


def test_lidar_sees_the_walls_at_the_right_range() -> None:
    world = World(Bounds(0.0, 0.0, 3.0, 2.0))
    with SimEngine(world, [PlanarPose(1.0, 0.5, 0.0)], lidar=LidarConfig(beams=360, range_max_m=3.5)) as sim:
        scan = sim.robots[0].scan()
        ahead = round((0.0 - scan.angle_min_rad) / scan.angle_increment_rad)
        left = round((math.pi / 2 - scan.angle_min_rad) / scan.angle_increment_rad)
        behind = 0  # angle_min = -pi
        assert scan.hit[ahead] and scan.ranges[ahead] == pytest.approx(2.0, abs=0.005)
        assert scan.ranges[left] == pytest.approx(1.5, abs=0.005)
        assert scan.ranges[behind] == pytest.approx(1.0, abs=0.005)
        sim.robots[0].teleport(PlanarPose(1.0, 0.5, math.pi / 2))
        scan = sim.robots[0].scan()
        assert scan.ranges[ahead] == pytest.approx(1.5, abs=0.005)


def test_lidar_sees_a_cylinder_and_reports_range_max_for_no_hit() -> None:
    world = World(Bounds(-10.0, -10.0, 10.0, 10.0), (CircleObstacle((1.5, 0.0), 0.25),))
    with SimEngine(world, [PlanarPose(0.0, 0.0, 0.0)], lidar=LidarConfig(beams=4, range_max_m=3.0)) as sim:
        scan = sim.robots[0].scan()  # beams at -pi, -pi/2, 0, pi/2
        assert scan.ranges[2] == pytest.approx(1.25, abs=0.005) and scan.hit[2]
        assert scan.ranges[0] == 3.0 and not scan.hit[0]


U_SHAPE = PolygonObstacle(
    ((0.0, 0.0), (1.5, 0.0), (1.5, 1.5), (1.0, 1.5), (1.0, 0.5), (0.5, 0.5), (0.5, 1.5), (0.0, 1.5))
)


def test_concave_polygon_is_not_filled_in() -> None:
    world = World(Bounds(-1.0, -1.0, 2.5, 2.5), (U_SHAPE,))
    # The robot (footprint 0.10 m) parks in the notch (0.5 m wide) and touches nothing.
    with SimEngine(world, [PlanarPose(0.75, 1.1, math.pi / 2)]) as sim:
        assert len([b for b, label in sim.world_bodies.labels.items() if label == 0]) >= 2
        run_ticks(sim, 25)
        assert sim.robots[0].contacts() == ()
        scan = sim.robots[0].scan()
        ahead = round((0.0 - scan.angle_min_rad) / scan.angle_increment_rad)
        right = round((-math.pi / 2 - scan.angle_min_rad) / scan.angle_increment_rad)
        behind = 0
        assert scan.ranges[right] == pytest.approx(0.25, abs=0.005)  # the notch's side at x = 1.0
        assert scan.ranges[behind] == pytest.approx(0.6, abs=0.005)  # the notch's floor at y = 0.5
        assert scan.ranges[ahead] == pytest.approx(1.4, abs=0.005)  # out of the notch to the wall
        # Driving down into the notch ends on its floor, not at its mouth.
        sim.robots[0].teleport(PlanarPose(0.75, 1.3, -math.pi / 2))
        sim.robots[0].apply_wheel_command(6.0, 6.0)
        begun = []
        for _ in range(300):
            begun += sim.step_tick()
            if begun:
                break
        assert begun and begun[0].label == 0 and begun[0].y == pytest.approx(0.5, abs=0.01)


def test_reset_restarts_time_pose_and_odometry_teleport_keeps_odometry() -> None:
    with SimEngine(OPEN, [PlanarPose(0.0, 0.0, 0.0)]) as sim:
        sim.robots[0].apply_wheel_command(5.0, 5.0)
        run_ticks(sim, 30)
        before = sim.robots[0].odometry()
        sim.robots[0].teleport(PlanarPose(-1.0, 1.0, 1.0))
        assert sim.robots[0].odometry() == before  # the encoders cannot see a teleport
        truth = sim.robots[0].ground_truth()
        assert (truth.pose.x, truth.pose.y, truth.pose.yaw) == pytest.approx((-1.0, 1.0, 1.0), abs=1e-6)
        assert sim.robots[0].wheel_target() == (5.0, 5.0)
        sim.reset()
        assert sim.tick == 0 and sim.physics_steps == 0 and sim.sim_time_s == 0.0
        assert sim.robots[0].wheel_target() == (0.0, 0.0)
        odo = sim.robots[0].odometry()
        assert (odo.pose.x, odo.pose.y, odo.pose.yaw) == (0.0, 0.0, 0.0)
        sim.reset([PlanarPose(1.0, 2.0, -0.5)])
        odo = sim.robots[0].odometry()
        assert (odo.pose.x, odo.pose.y, odo.pose.yaw) == (1.0, 2.0, -0.5)


def test_two_robots_have_their_own_motors_and_odometry_and_touch_as_other_robot() -> None:
    starts = [PlanarPose(-1.0, 0.0, 0.0), PlanarPose(0.5, 0.0, 3.0)]
    with SimEngine(OPEN, starts) as sim:
        assert len(sim.robots) == 2 and tuple(r.start for r in sim.robots) == tuple(starts)
        sim.robots[0].apply_wheel_command(8.0, 8.0)  # robot 1 is held still
        begun = []
        for _ in range(300):
            begun += sim.step_tick()
            if begun:
                break
            assert math.hypot(sim.robots[1].odometry().pose.x - 0.5, sim.robots[1].odometry().pose.y) < 1e-3
        assert sim.robots[0].odometry().pose.x > -0.5 and sim.robots[1].wheel_target() == (0.0, 0.0)
        assert sorted((c.robot, c.label) for c in begun) == [(0, OtherRobot(1)), (1, OtherRobot(0))]
        assert sim.robots[0].ground_truth().pose.x < sim.robots[1].ground_truth().pose.x
        sim.reset()
        assert [(round(r.ground_truth().pose.x, 3), r.contacts()) for r in sim.robots] == [
            (-1.0, ()),
            (0.5, ()),
        ]


# -- isotropy: a flat floor must not care about the direction of travel -------------------------------
HEADINGS_DEG = (0, 15, 30, 45, 60, 90, 135)
DRIVE_M = 18.0
CRUISE_M_S = 0.25
#: One encoder tick of rim travel (2π/4096 x 33 mm = 0.051 mm): the resolution of the measurement, so
#: the floor under the smallest drift in the max/min ratio (a perfect zero must not blow it up).
DRIFT_FLOOR_M = 0.05e-3


def straight_drift_m(heading_deg: float, **engine: float) -> float:
    """Odometry vs ground truth [m] after driving DRIVE_M straight at ``heading_deg`` and stopping."""
    yaw = math.radians(heading_deg)
    x0, y0 = -DRIVE_M / 2 * math.cos(yaw), -DRIVE_M / 2 * math.sin(yaw)
    wheel, _ = twist_to_wheels(CRUISE_M_S, 0.0, MODEL.wheel_radius_m, MODEL.wheel_separation_m)
    with SimEngine(World(Bounds(-10.0, -10.0, 10.0, 10.0)), [PlanarPose(x0, y0, yaw)], **engine) as sim:
        sim.robots[0].apply_wheel_command(wheel, wheel)
        while (
            math.hypot(sim.robots[0].odometry().pose.x - x0, sim.robots[0].odometry().pose.y - y0) < DRIVE_M
        ):
            sim.step_tick()
            assert sim.tick < 2 * DRIVE_M / CRUISE_M_S * sim.control_hz
        sim.robots[0].apply_wheel_command(0.0, 0.0)
        run_ticks(sim, 25)
        odo, truth = sim.robots[0].odometry(), sim.robots[0].ground_truth()
        return math.hypot(odo.pose.x - truth.pose.x, odo.pose.y - truth.pose.y)


def test_straight_drive_drift_does_not_depend_on_the_heading() -> None:
    drift = {deg: straight_drift_m(deg) for deg in HEADINGS_DEG}
    shown = ", ".join(f"{deg} deg: {d * 1e3:.3f} mm" for deg, d in drift.items())
    assert all(d < 1e-3 for d in drift.values()), shown  # under 1 mm per 18 m
    assert max(drift.values()) / max(min(drift.values()), DRIFT_FLOOR_M) <= 2.0, shown


def test_without_the_wheel_armature_the_drift_depends_on_the_heading() -> None:
    # The cause (docs/robot.md): with the wheel's bare inertia the solver stops short of converging,
    # and what it leaves over depends on how the travel lines up with Bullet's x/y friction rows.
    along_x, oblique = (straight_drift_m(deg, wheel_armature_kg_m2=0.0) for deg in (0, 30))
    assert oblique > 5.0 * max(along_x, DRIFT_FLOOR_M)
    assert oblique > 1e-3


def _bumping_drive(engine: SimEngine, ticks: int = 400) -> list[object]:
    """Two robots in a row: the one behind rams the one in front into an obstacle, then both back
    into the wall; everything a tick reports."""
    seen: list[object] = []
    for k in range(ticks):
        for i, robot in enumerate(engine.robots):
            speed = (4.0, 9.0)[i] if k < 200 else -9.0
            robot.apply_wheel_command(speed, speed + (0.3 if k > 300 else 0.0))
        begun = engine.step_tick()
        seen.append([(c.label, c.x, c.y, c.z, c.normal_force_n, c.robot) for c in begun])
        for robot in engine.robots:
            seen += [robot.ground_truth(), robot.odometry(), robot.wheels()]
            seen.append([(c.label, c.x, c.y, c.normal_force_n) for c in robot.contacts()])
    return seen


CROWDED = World(
    Bounds(-1.0, -1.0, 1.5, 1.0),
    (PolygonObstacle(((0.5, -0.3), (0.8, -0.3), (0.8, 0.3), (0.5, 0.3))), CircleObstacle((-0.5, 0.6), 0.15)),
)
CROWDED_STARTS = [PlanarPose(0.0, 0.0, 0.0), PlanarPose(-0.5, 0.0, 0.0)]


def test_skipping_contact_queries_far_from_everything_changes_nothing(monkeypatch) -> None:
    """The per-tick broadphase check only saves calls: querying contacts after every physics
    step of every tick (no check) gives the same contacts, poses and odometry bit for bit."""
    watched_ticks = []
    steps_watched = SimEngine._steps_watched

    def counting(self, steps, ramps, watched):  # type: ignore[no-untyped-def]
        watched_ticks.append(len(watched))
        return steps_watched(self, steps, ramps, watched)

    monkeypatch.setattr(SimEngine, "_steps_watched", counting)
    with SimEngine(CROWDED, CROWDED_STARTS) as sim:
        gated = _bumping_drive(sim)
    assert 0 < len(watched_ticks) < 400  # some ticks were checked, not all: the gate did skip
    monkeypatch.setattr(SimEngine, "_may_touch", lambda self, slot, tick_s: True)
    with SimEngine(CROWDED, CROWDED_STARTS) as sim:
        always = _bumping_drive(sim)
    assert gated == always
    labels = [c[0][0] for c in gated if isinstance(c, list) and c]
    assert "wall" in labels and any(isinstance(label, OtherRobot) for label in labels)  # it did touch


def test_the_contact_gate_sees_what_is_near_and_nothing_else() -> None:
    with SimEngine(OPEN, [PlanarPose(0.0, 0.0, 0.0)]) as sim:
        slot = sim.robots[0]
        assert not sim._may_touch(slot, 0.02)  # 3 m from every wall
        sim.robots[0].teleport(PlanarPose(2.8, 0.0, 0.0))
        assert sim._may_touch(slot, 0.02)  # the wall is 0.2 m away


def test_a_reused_client_gives_the_same_results_as_a_fresh_one(monkeypatch) -> None:
    import turnpath_hil.sim.engine as engine_module

    monkeypatch.setattr(engine_module, "_idle", [])
    with SimEngine(CROWDED, CROWDED_STARTS) as sim:
        fresh_cid, fresh = sim.client_id, _bumping_drive(sim, 200)
    assert engine_module._idle == [fresh_cid]  # reset and kept, not disconnected
    with SimEngine(CROWDED, CROWDED_STARTS) as sim:
        assert sim.client_id == fresh_cid
        again = _bumping_drive(sim, 200)
    assert again == fresh
    monkeypatch.setattr(engine_module, "IDLE_CLIENTS", 0)
    with SimEngine(OPEN, [PlanarPose(0.0, 0.0, 0.0)]) as sim:
        cid = sim.client_id
    assert engine_module._idle == [] and not p.isConnected(cid)  # none kept: disconnected


def test_motor_ramp_plan_is_what_advance_does_step_by_step() -> None:
    with SimEngine(OPEN, [PlanarPose(0.0, 0.0, 0.0)]) as a, SimEngine(OPEN, [PlanarPose(0.0, 0.0, 0.0)]) as b:
        planned, stepped = a.robots[0].sim, b.robots[0].sim
        for target in [(10.0, -3.0), (2.5, 2.5), (-10.0, 10.0), (0.0, 0.0), (0.0, 0.0)]:
            planned.command(*target)
            stepped.command(*target)
            by_plan, by_step = [], []
            for setpoint in planned.ramp(12, 1 / 240):
                if setpoint is not None:
                    planned.send(setpoint)
                by_plan.append(planned.setpoint)
                stepped.advance(1 / 240)
                by_step.append(stepped.setpoint)
            assert by_plan == by_step


def test_sweeps_cast_together_read_as_sweeps_cast_alone() -> None:
    """``SimEngine.scans`` casts every robot's beams in one batch: each sweep is the one its robot
    casts alone, bit for bit (and more beams than one ``rayTestBatch`` takes are split)."""
    starts = [PlanarPose(-1.0, 0.0, 0.0), PlanarPose(0.5, 0.5, 3.0), PlanarPose(2.0, -1.5, -1.0)]
    with SimEngine(OPEN, starts, lidar=LidarConfig(beams=7000)) as sim:
        alone = [robot.scan() for robot in sim.robots]
        together = sim.scans(sim.robots)
        assert together == alone and len(together[0].ranges) == 7000
        assert sim.scans(sim.robots[2:]) == alone[2:] and sim.scans([]) == []
