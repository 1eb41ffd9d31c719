"""The URDF is the one source of the robot's geometry and limits."""

from __future__ import annotations

import logging
import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from turnpath_hil.errors import RobotModelError
from turnpath_hil.robot_model import (
    DEFAULT_URDF,
    DEFAULT_WHEEL_EFFORT_NM,
    DEFAULT_WHEEL_SPEED_RAD_S,
    load_robot_model,
    pybullet_urdf,
)


def test_bundled_urdf_is_turtlebot3_class() -> None:
    m = load_robot_model()
    assert m.urdf_path == DEFAULT_URDF
    assert m.wheel_radius_m == pytest.approx(0.033)
    assert 0.16 <= m.wheel_separation_m <= 0.29
    assert 0.0 < m.footprint_radius_m <= 0.17
    assert m.max_wheel_speed_rad_s > 0 and m.max_wheel_torque_nm > 0
    assert m.half_track_m == pytest.approx(m.wheel_separation_m / 2)


def test_values_follow_the_file(tmp_path: Path) -> None:
    text = DEFAULT_URDF.read_text().replace('xyz="0 0.08 0.033"', 'xyz="0 0.12 0.033"')
    text = text.replace('xyz="0 -0.08 0.033"', 'xyz="0 -0.12 0.033"')
    f = tmp_path / "wide.urdf"
    f.write_text(text)
    m = load_robot_model(f)
    assert m.wheel_separation_m == pytest.approx(0.24)
    assert m.footprint_radius_m == pytest.approx(0.12 + 0.033)  # sphere tyres reach this far


def test_wheel_joints_are_found_by_their_axes_not_their_names(tmp_path: Path) -> None:
    f = tmp_path / "renamed.urdf"
    f.write_text(DEFAULT_URDF.read_text().replace('name="left_wheel_joint"', 'name="lw"'))
    m = load_robot_model(f)
    assert (m.left_wheel_joint, m.right_wheel_joint, m.root_link) == ("lw", "right_wheel_joint", "base_link")
    assert m.pybullet_urdf_text is None  # nothing to change: PyBullet loads the file itself


def test_named_wheel_joints_must_exist(tmp_path: Path) -> None:
    with pytest.raises(RobotModelError, match=re.escape("needs a continuous joint named 'lw'")):
        load_robot_model(DEFAULT_URDF, wheel_joints=("lw", "right_wheel_joint"))


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        (
            '<sphere radius="0.033"/>',
            '<sphere radius="big"/>',
            "left_wheel/collision/sphere@radius: must be a number, got 'big'",
        ),
        (
            'velocity="',
            'velocity="fast" x="',
            "left_wheel_joint/limit@velocity: must be a number, got 'fast'",
        ),
    ],
    ids=["wheel-radius", "wheel-velocity"],
)
def test_a_non_numeric_attribute_is_one_line_naming_file_element_and_value(
    tmp_path: Path, old: str, new: str, message: str
) -> None:
    text = DEFAULT_URDF.read_text()
    assert old in text
    f = tmp_path / "bad.urdf"
    f.write_text(text.replace(old, new, 1))
    with pytest.raises(RobotModelError) as info:
        load_robot_model(f)
    assert str(info.value) == f"{f.resolve()}: {message}"


def test_a_missing_mesh_file_is_refused_by_the_loader_naming_the_element(tmp_path) -> None:
    """PyBullet refuses a URDF whose mesh file is missing; the loader says so first (exit 2)."""
    import pytest

    from turnpath_hil.errors import RobotModelError
    from turnpath_hil.robot_model import DEFAULT_URDF, load_robot_model

    text = DEFAULT_URDF.read_text()
    box = '<geometry><cylinder radius="0.1" length="0.08"/></geometry>'
    assert box in text
    bad = tmp_path / "mesh.urdf"
    bad.write_text(text.replace(box, '<geometry><mesh filename="meshes/base.stl"/></geometry>', 1))
    with pytest.raises(RobotModelError, match=r"base_link/visual/geometry/mesh@filename: file not found"):
        load_robot_model(bad)
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "base.stl").write_text("solid x\nendsolid x\n")
    assert load_robot_model(bad).wheel_radius_m == 0.033
    pkg = tmp_path / "pkg.urdf"
    pkg.write_text(text.replace(box, '<geometry><mesh filename="package://robot/base.stl"/></geometry>', 1))
    model = load_robot_model(pkg)  # an absent package:// mesh is dropped (with a warning), not refused
    assert model.pybullet_urdf_text is not None and "package://" not in model.pybullet_urdf_text


# -- robots as ROS publishes them (tests/fixtures/urdf/) ----------------------------------------

FIXTURES = Path(__file__).parent / "fixtures" / "urdf"
BURGER = FIXTURES / "burger_style.urdf"
KOBUKI = FIXTURES / "kobuki_style.urdf"
COMPACT = FIXTURES / "compact_jackal_style.urdf"
COMPACT_WHEELS = ("left_drive_joint", "right_drive_joint")


@pytest.mark.parametrize(
    ("path", "wheels", "expected"),
    [
        (BURGER, None, ("base_footprint", "wheel_left_joint", "wheel_right_joint", 0.033, 0.16, (0, 0, 0))),
        (KOBUKI, None, ("base_footprint", "wheel_left_joint", "wheel_right_joint", 0.0352, 0.23, (0, 0, 0))),
        (COMPACT, COMPACT_WHEELS, ("base_link", *COMPACT_WHEELS, 0.06, 0.28, (0.04, 0, -0.06))),
    ],
    ids=["burger", "kobuki", "compact"],
)
def test_ros_style_urdfs_load_without_edits(path: Path, wheels, expected) -> None:
    m = load_robot_model(path, wheel_joints=wheels)
    root, left, right, radius, separation, p_in_root = expected
    assert (m.root_link, m.left_wheel_joint, m.right_wheel_joint) == (root, left, right)
    assert m.wheel_radius_m == pytest.approx(radius)
    assert m.wheel_separation_m == pytest.approx(separation)
    assert m.p_in_root_m == pytest.approx(p_in_root, abs=1e-3)
    # No <limit>: the documented defaults.
    assert (m.max_wheel_speed_rad_s, m.max_wheel_torque_nm) == (
        DEFAULT_WHEEL_SPEED_RAD_S,
        DEFAULT_WHEEL_EFFORT_NM,
    )
    text = m.pybullet_urdf_text
    assert text is not None and "package://" not in text
    copy = ET.fromstring(text)
    for joint in (left, right):  # cylinder tyres became spheres of the same radius, with tyre contacts
        child = copy.find(f"joint[@name='{joint}']/child").get("link")
        link = copy.find(f"link[@name='{child}']")
        assert link.find("collision/geometry/sphere").get("radius") == repr(radius)
        assert link.find("collision/geometry/cylinder") is None
        assert link.find("contact/lateral_friction").get("value") == "1.0"
    assert all(lk.find("inertial") is not None for lk in copy.findall("link"))
    assert pybullet_urdf(m).read_text() == text


def test_footprint_counts_the_boxes_corners_from_p() -> None:
    # Burger: the 0.14 m box 0.032 m behind P reaches hypot(0.032 + 0.07, 0.07).
    assert load_robot_model(BURGER).footprint_radius_m == pytest.approx(math.hypot(0.102, 0.07))
    # Compact: the box is centred on base_link, 0.04 m behind P: hypot(0.13 + 0.04, 0.10).
    assert load_robot_model(COMPACT, wheel_joints=COMPACT_WHEELS).footprint_radius_m == pytest.approx(
        math.hypot(0.17, 0.10)
    )
    # Kobuki: the 0.178 m upright body cylinder around P.
    assert load_robot_model(KOBUKI).footprint_radius_m == pytest.approx(0.178)


def test_casters_get_a_sliding_contact_and_other_links_do_not() -> None:
    copy = ET.fromstring(load_robot_model(KOBUKI).pybullet_urdf_text or "")
    friction = {
        lk.get("name"): lk.find("contact/lateral_friction").get("value")
        for lk in copy.findall("link")
        if lk.find("contact") is not None
    }
    assert friction == {
        "wheel_left_link": "1.0",
        "wheel_right_link": "1.0",
        "caster_front_link": "0.01",
        "caster_back_link": "0.01",
    }
    # The cylinder casters became spheres about the same centres reaching down to the floor:
    # front 0.0102 + 0.007 m, back 0.0102 + 0.009 m above it.
    radii = [
        copy.find(f"link[@name='{n}']/collision/geometry/sphere").get("radius")
        for n in ("caster_front_link", "caster_back_link")
    ]
    assert [float(r) for r in radii] == pytest.approx([0.0172, 0.0192])


def test_three_lateral_continuous_joints_are_one_line_naming_the_file() -> None:
    with pytest.raises(RobotModelError) as info:
        load_robot_model(COMPACT)
    assert str(info.value) == (
        f"{COMPACT}: needs exactly two continuous joints of the base with lateral axes (the wheels), found 3"
        " ['left_drive_joint', 'right_drive_joint', 'lidar_tilt_joint']; name them with robot.wheel_joints:"
        " [left, right]"
    )


def test_a_wheel_turning_about_the_vertical_is_not_a_wheel(tmp_path: Path) -> None:
    f = tmp_path / "one.urdf"
    text = DEFAULT_URDF.read_text()
    left = text.index('<joint name="left_wheel_joint"')
    f.write_text(text[:left] + text[left:].replace('<axis xyz="0 1 0"/>', '<axis xyz="0 0 1"/>', 1))
    with pytest.raises(
        RobotModelError, match=re.escape(f"{f.resolve()}: needs exactly two continuous joints")
    ):
        load_robot_model(f)


def test_left_and_right_swapped_are_refused(tmp_path: Path) -> None:
    with pytest.raises(RobotModelError, match="must be left"):
        load_robot_model(BURGER, wheel_joints=("wheel_right_joint", "wheel_left_joint"))


def test_missing_limits_and_meshes_warn_once_each(caplog: pytest.LogCaptureFixture, tmp_path: Path) -> None:
    f = tmp_path / "burger.urdf"
    f.write_text(BURGER.read_text())
    with caplog.at_level(logging.WARNING, logger="turnpath_hil.robot_model"):
        load_robot_model(f)
        load_robot_model(f)
    messages = [r.getMessage() for r in caplog.records]
    assert len(messages) == 2, messages
    assert "4 package:// mesh(es) not found" in messages[0]
    assert "lack <limit velocity effort>; using 10 rad/s and 1.5 N m" in messages[1]


def test_the_scenario_speed_limit_replaces_the_urdfs() -> None:
    m = load_robot_model(BURGER, max_wheel_speed_rad_s=4.0)
    assert m.max_wheel_speed_rad_s == 4.0 and m.max_speed_m_s == pytest.approx(0.132)
    assert load_robot_model(BURGER).max_wheel_speed_rad_s == DEFAULT_WHEEL_SPEED_RAD_S  # cache untouched


def test_package_meshes_resolve_on_ros_package_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    share = tmp_path / "share" / "robot_description"
    (share / "meshes" / "wheels").mkdir(parents=True)
    (share / "package.xml").write_text("<package><name>robot_description</name></package>")
    tire = share / "meshes" / "wheels" / "left_tire.stl"
    tire.write_text("solid x\nendsolid x\n")
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(tmp_path / "share"))
    m = load_robot_model(BURGER)
    copy = ET.fromstring(m.pybullet_urdf_text or "")
    meshes = [e.get("filename") for e in copy.iter("mesh")]
    assert meshes == [str(tire.resolve())]  # the one that exists; the three others are dropped


def test_the_loader_and_the_scenario_agree(tmp_path: Path) -> None:
    from turnpath_hil.scenario import load_scenario

    f = tmp_path / "s.yaml"
    f.write_text(
        "bounds: [0, 0, 4, 4]\nsafety_radius: 0.25\ngoal: [3, 3]\n"
        f"robot:\n  start: [0.5, 0.5, 0]\n  urdf: {COMPACT}\n"
        "  wheel_joints: [left_drive_joint, right_drive_joint]\n  max_wheel_speed: 3\n"
    )
    (robot,) = load_scenario(f).robots
    model = robot.model
    assert (model.left_wheel_joint, model.max_wheel_speed_rad_s) == ("left_drive_joint", 3.0)


def test_a_wheel_joint_the_urdf_lacks_is_a_scenario_error_at_wheel_joints(tmp_path: Path) -> None:
    from turnpath_hil.errors import ScenarioError
    from turnpath_hil.scenario import load_scenario

    f = tmp_path / "s.yaml"
    f.write_text(
        "bounds: [0, 0, 4, 4]\nsafety_radius: 0.25\ngoal: [3, 3]\n"
        f"robot:\n  start: [0.5, 0.5, 0]\n  urdf: {BURGER}\n  wheel_joints: [wheel_left_joint, rw]\n"
    )
    with pytest.raises(ScenarioError) as info:
        load_scenario(f)
    assert str(info.value) == f"s.yaml: robot.wheel_joints: {BURGER}: needs a continuous joint named 'rw'"
