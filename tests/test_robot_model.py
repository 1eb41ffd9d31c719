"""The URDF is the one source of the robot's geometry and limits."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from turnpath_hil.errors import RobotModelError
from turnpath_hil.robot_model import DEFAULT_URDF, load_robot_model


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
