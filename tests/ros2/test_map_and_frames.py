"""The world raster, the transforms, the path poses, and the bridge's tick decisions."""

from __future__ import annotations

import itertools
import math
import re
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import SCENARIOS
from turnpath_hil.kinematics import PlanarPose
from turnpath_hil.planner.path import ArcSegment, LineSegment
from turnpath_hil.ros2.bridge import BridgeConfig, CommandSlot, Pacer, endpoints
from turnpath_hil.ros2.frames import map_to_odom, path_poses
from turnpath_hil.ros2.grid import FREE, OCCUPIED, rasterise
from turnpath_hil.scenario import load_scenario
from turnpath_hil.world import Bounds, PolygonObstacle, World

COORD = st.floats(-50, 50)
ANGLE = st.floats(-math.pi, math.pi)


def test_fig9a_raster_has_its_obstacles_walls_and_free_space() -> None:
    world = load_scenario(SCENARIOS / "paper" / "fig9a.yaml").world
    grid = rasterise(world, 0.05)
    assert (grid.width, grid.height, grid.origin_x, grid.origin_y) == (100, 100, 0.0, 0.0)
    assert grid.cell(1.5, 1.5) == OCCUPIED  # obstacle1, the box 1.15..1.85 x 1.25..1.75
    assert grid.cell(1.12, 1.5) == OCCUPIED  # its cell reaches 1.10..1.15: touched, so occupied
    assert grid.cell(1.07, 1.5) == FREE
    assert grid.cell(2.5, 2.5) == OCCUPIED  # obstacle4, the diamond
    assert grid.cell(0.5, 0.5) == FREE and grid.cell(1.5, 2.5) == FREE  # start and goal
    assert grid.cell(0.01, 3.0) == grid.cell(4.99, 3.0) == grid.cell(3.0, 4.99) == OCCUPIED  # walls
    assert set(grid.data) == {FREE, OCCUPIED}


def test_an_obstacle_thinner_than_a_cell_still_shows() -> None:
    sliver = PolygonObstacle(((1.02, 0.2), (1.03, 0.2), (1.03, 0.8), (1.02, 0.8)))
    grid = rasterise(World(Bounds(0, 0, 2, 1), (sliver,)), 0.1)
    assert [grid.cell(1.05, y) for y in (0.25, 0.5, 0.75)] == [OCCUPIED] * 3


def test_a_too_fine_map_is_refused_with_its_size() -> None:
    with pytest.raises(ValueError, match=re.escape("has 10000 x 10000 cells, over 4000000")):
        rasterise(World(Bounds(0, 0, 10, 10)), 0.001)


@given(tx=COORD, ty=COORD, tyaw=ANGLE, ox=COORD, oy=COORD, oyaw=ANGLE)
def test_map_to_odom_then_odometry_gives_the_truth(
    tx: float, ty: float, tyaw: float, ox: float, oy: float, oyaw: float
) -> None:
    truth, odom = PlanarPose(tx, ty, tyaw), PlanarPose(ox, oy, oyaw)
    back = map_to_odom(truth, odom).compose(odom)
    assert back.x == pytest.approx(tx, abs=1e-9) and back.y == pytest.approx(ty, abs=1e-9)
    assert math.cos(back.yaw - tyaw) == pytest.approx(1.0, abs=1e-12)


def test_path_poses_follow_lines_and_arcs_at_the_step() -> None:
    line = LineSegment((0.5, 0.5), (0.5, 1.0))
    arc = ArcSegment((0.7, 1.0), 0.2, math.pi, -math.pi / 2)  # from (0.5, 1.0) clockwise to (0.7, 1.2)
    poses = path_poses([line, arc], 0.05)
    assert (poses[0].x, poses[0].y) == (0.5, 0.5) and poses[0].yaw == pytest.approx(math.pi / 2)
    assert poses[-1].x == pytest.approx(0.7) and poses[-1].y == pytest.approx(1.2)
    assert poses[-1].yaw == pytest.approx(0.0, abs=1e-9)  # leaving the arc heading +x
    gaps = [math.hypot(b.x - a.x, b.y - a.y) for a, b in itertools.pairwise(poses)]
    assert max(gaps) <= 0.05 + 1e-9
    assert path_poses([], 0.05) == ()


def test_endpoints_of_the_default_and_of_a_humble_namespaced_bridge() -> None:
    default = {e.role: e for e in endpoints(BridgeConfig())}
    assert sorted(default) == [
        "clock",
        "cmd_vel_stamped",
        "cmd_vel_twist",
        "map",
        "odom",
        "plan",
        "scan",
        "tf",
    ]
    assert default["tf"].key.startswith("0/tf/tf2_msgs::msg::dds_::TFMessage_/RIHS01_e369d0f0")
    assert default["cmd_vel_twist"].any_hash_key == "0/cmd_vel/geometry_msgs::msg::dds_::Twist_/*"
    assert [e.entity_id for e in endpoints(BridgeConfig())] == list(range(1, 9))
    humble = {e.role: e for e in endpoints(BridgeConfig("humble", 7, "/r1", cmd_vel_types=("stamped",)))}
    assert "cmd_vel_twist" not in humble
    assert humble["odom"].key == "7/r1/odom/nav_msgs::msg::dds_::Odometry_/TypeHashNotSupported"
    assert humble["clock"].key.startswith("7/clock/")  # /clock is absolute: never namespaced


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"domain_id": 233}, "domain_id must be 0..232, got 233"),
        ({"namespace": "r1"}, "namespace must be '/' or '/name[/name...]'"),
        ({"cmd_vel_types": ()}, "cmd_vel_types must be twist and/or stamped, got ()"),
        ({"rtf": -1.0}, "rtf must be >= 0, got -1.0"),
        ({"map_resolution_m": 0.0}, "map_resolution_m must be a positive number, got 0.0"),
    ],
    ids=["domain", "namespace", "cmd_vel", "rtf", "resolution"],
)
def test_bad_bridge_configs_are_refused(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match=re.escape(message)):
        BridgeConfig(**kwargs)  # type: ignore[arg-type]


def test_command_slot_holds_the_latest_until_it_goes_stale_in_sim_time() -> None:
    slot = CommandSlot(timeout_s=0.5)
    assert slot.answer(3.0) == (0.0, 0.0)  # nothing yet: stand still
    slot.offer(0.2, 0.1, t=3.0)
    slot.offer(0.3, -0.2, t=3.1)
    assert slot.answer(3.6) == (0.3, -0.2)  # 0.5 s after the latest: still in force
    assert slot.answer(3.62) == (0.0, 0.0)
    assert slot.answer(0.0) == (0.3, -0.2)  # a reset took sim time back: the latest counts from there


def test_pacer_holds_answers_to_the_real_time_factor_or_not_at_all() -> None:
    paced = Pacer(rtf=1.0)
    assert [paced.due(t, wall=50.0) for t in (10.0, 10.02, 11.0)] == [50.0, pytest.approx(50.02), 51.0]
    free = Pacer(rtf=0.0)
    assert [free.due(t, wall=w) for t, w in ((0.0, 5.0), (9.0, 5.1))] == [5.0, 5.1]


def test_cmd_vel_samples_need_an_attachment_and_a_valid_twist() -> None:
    from turnpath_hil.ros2.attachment import Attachment
    from turnpath_hil.ros2.bridge import accept_cmd_vel
    from turnpath_hil.ros2.codec import RosCodec

    twist = RosCodec().decode_twist
    good_att = Attachment(1, 5, bytes(16)).encode()
    payload = b"\x00\x01\x00\x00" + struct.pack("<6d", 0.2, 0, 0, 0, 0, 0.5)
    assert accept_cmd_vel(payload, good_att, twist) == (0.2, 0.5)
    assert accept_cmd_vel(payload, None, twist) == "no_attachment"
    assert accept_cmd_vel(payload, good_att[:-1], twist) == "bad_attachment"
    assert accept_cmd_vel(payload[:20], good_att, twist) == "bad_value"
