"""Robot geometry and motor limits read from the URDF: the one source of truth for every part.

The simulator loads the URDF into PyBullet; the planner, the scenario checks and the controller
read the same file through :func:`load_robot_model` so wheel radius, wheel separation and the
footprint radius can never disagree between processes.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from turnpath_hil.errors import RobotModelError

__all__ = ["DEFAULT_URDF", "RobotModel", "load_robot_model"]

#: Bundled robot. Override with the ``TURNPATH_HIL_URDF`` environment variable or an explicit path.
DEFAULT_URDF = Path(__file__).resolve().parent.parent / "urdf" / "diffbot.urdf"

LEFT_WHEEL_JOINT = "left_wheel_joint"
RIGHT_WHEEL_JOINT = "right_wheel_joint"


@dataclass(frozen=True)
class RobotModel:
    """What the parts need to know about the robot, in SI units."""

    urdf_path: Path
    left_wheel_joint: str
    right_wheel_joint: str
    wheel_radius_m: float  # r of the seed paper
    wheel_separation_m: float  # 2a of the seed paper (distance between the wheel contact points)
    footprint_radius_m: float  # radius of the smallest base_link-centred circle holding every collision shape
    max_wheel_speed_rad_s: float  # from the wheel joints' <limit velocity>
    max_wheel_torque_nm: float  # from the wheel joints' <limit effort>

    @property
    def half_track_m(self) -> float:
        """a of the seed paper: half the wheel separation."""
        return self.wheel_separation_m / 2.0

    @property
    def max_speed_m_s(self) -> float:
        """Top linear speed when both wheels run at their limit."""
        return self.max_wheel_speed_rad_s * self.wheel_radius_m


def _floats(text: str | None, n: int, where: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in (text or "").split())
    except ValueError:
        raise RobotModelError(f"{where}: expected {n} numbers, got {text!r}") from None
    if len(values) != n:
        raise RobotModelError(f"{where}: expected {n} numbers, got {text!r}")
    return values


def _number(element: ET.Element, attr: str, where: str) -> float:
    """``element``'s attribute ``attr`` as a float; NaN when absent (the positivity check names
    the field), a :class:`RobotModelError` naming the element and the value when not a number."""
    text = element.get(attr)
    if text is None:
        return math.nan
    try:
        return float(text)
    except ValueError:
        raise RobotModelError(f"{where}/{element.tag}@{attr}: must be a number, got {text!r}") from None


def _shape_extent(geometry: ET.Element, where: str) -> tuple[float, float]:
    """(horizontal radius, half length along the shape's own axis) of a URDF collision geometry."""
    cyl = geometry.find("cylinder")
    if cyl is not None:
        return _number(cyl, "radius", where), _number(cyl, "length", where) / 2.0
    sphere = geometry.find("sphere")
    if sphere is not None:
        r = _number(sphere, "radius", where)
        return r, r
    box = geometry.find("box")
    if box is not None:
        sx, sy, sz = _floats(box.get("size"), 3, f"{where}/box@size")
        return math.hypot(sx, sy) / 2.0, sz / 2.0
    raise RobotModelError(f"{where}: only cylinder, sphere and box collision shapes are supported")


@lru_cache(maxsize=8)
def _load(path: Path) -> RobotModel:
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise RobotModelError(f"{path}: cannot read URDF: {exc}") from None
    joints = {j.get("name"): j for j in root.findall("joint")}
    links = {lk.get("name"): lk for lk in root.findall("link")}
    _check_meshes(path, links)

    def wheel(joint_name: str) -> tuple[float, float, float, float]:
        joint = joints.get(joint_name)
        if joint is None or joint.get("type") != "continuous":
            raise RobotModelError(f"{path}: needs a continuous joint named {joint_name!r}")
        origin = joint.find("origin")
        _x, y, _z = _floats(
            origin.get("xyz") if origin is not None else "0 0 0", 3, f"{path}: {joint_name}/origin"
        )
        child = joint.find("child")
        link = links.get(child.get("link") if child is not None else None)
        geom = link.find("collision/geometry") if link is not None else None
        shape = (
            None
            if geom is None
            else (geom.find("sphere") if geom.find("sphere") is not None else geom.find("cylinder"))
        )
        if shape is None:
            raise RobotModelError(
                f"{path}: the link of {joint_name!r} needs a sphere or cylinder collision shape"
            )
        where = f"{path}: {child.get('link') if child is not None else joint_name}/collision"
        radius = _number(shape, "radius", where)
        limit = joint.find("limit")
        if limit is None:
            raise RobotModelError(f"{path}: {joint_name!r} needs <limit effort=... velocity=...>")
        velocity = _number(limit, "velocity", f"{path}: {joint_name}")
        return y, radius, velocity, _number(limit, "effort", f"{path}: {joint_name}")

    y_left, r_left, v_left, t_left = wheel(LEFT_WHEEL_JOINT)
    y_right, r_right, v_right, t_right = wheel(RIGHT_WHEEL_JOINT)
    if not math.isclose(r_left, r_right, rel_tol=1e-9):
        raise RobotModelError(f"{path}: wheel radii differ ({r_left} vs {r_right})")

    # Footprint: every collision shape's horizontal reach from base_link (fixed joints one level deep).
    offsets: dict[str, tuple[float, float]] = {"base_link": (0.0, 0.0)}
    for joint in joints.values():
        parent, child = joint.find("parent"), joint.find("child")
        if parent is not None and child is not None and parent.get("link") == "base_link":
            origin = joint.find("origin")
            x, y, _z = _floats(
                origin.get("xyz") if origin is not None else "0 0 0", 3, f"{path}: joint origin"
            )
            offsets[child.get("link", "")] = (x, y)
    footprint = 0.0
    for name, (ox, oy) in offsets.items():
        link = links.get(name)
        if link is None:
            continue
        for coll in link.findall("collision"):
            origin = coll.find("origin")
            cx, cy, _cz = _floats(
                origin.get("xyz") if origin is not None else "0 0 0", 3, f"{path}: {name}/collision/origin"
            )
            geom = coll.find("geometry")
            if geom is None:
                continue
            radial, half_len = _shape_extent(geom, f"{path}: {name}/collision")
            rpy = origin.get("rpy", "0 0 0") if origin is not None else "0 0 0"
            roll = _floats(rpy, 3, f"{path}: {name}/collision/origin@rpy")[0]
            if geom.find("sphere") is not None:
                reach = math.hypot(ox + cx, oy + cy) + radial
            elif abs(abs(roll) - math.pi / 2) < 1e-3:
                # A wheel: cylinder axis horizontal along y; reach = hypot(radius, |y| + half width).
                reach = math.hypot(radial, abs(oy + cy) + half_len) if name != "base_link" else radial
                reach = max(reach, math.hypot(abs(ox + cx) + radial, abs(oy + cy) + half_len))
            else:
                reach = math.hypot(ox + cx, oy + cy) + radial
            footprint = max(footprint, reach)

    model = RobotModel(
        urdf_path=path,
        left_wheel_joint=LEFT_WHEEL_JOINT,
        right_wheel_joint=RIGHT_WHEEL_JOINT,
        wheel_radius_m=r_left,
        wheel_separation_m=abs(y_left - y_right),
        footprint_radius_m=footprint,
        max_wheel_speed_rad_s=min(v_left, v_right),
        max_wheel_torque_nm=min(t_left, t_right),
    )
    for field in (
        "wheel_radius_m",
        "wheel_separation_m",
        "footprint_radius_m",
        "max_wheel_speed_rad_s",
        "max_wheel_torque_nm",
    ):
        value = getattr(model, field)
        if not (math.isfinite(value) and value > 0):
            raise RobotModelError(f"{path}: {field} must be a positive number, got {value}")
    return model


def _check_meshes(path: Path, links: dict[str | None, ET.Element]) -> None:
    """Every mesh file the URDF names must exist: PyBullet refuses the whole robot otherwise
    ("Cannot load URDF file"), so the loader refuses it first, naming the element."""
    for name, link in links.items():
        for kind in ("visual", "collision"):
            for mesh in link.findall(f"{kind}/geometry/mesh"):
                filename = mesh.get("filename", "")
                where = f"{path}: {name}/{kind}/geometry/mesh@filename"
                if filename.startswith("package://"):
                    raise RobotModelError(
                        f"{where}: package:// URIs are not resolved; give a path relative to the URDF,"
                        f" got {filename!r}"
                    )
                local = Path(filename.removeprefix("file://"))
                target = local if local.is_absolute() else path.parent / local
                if not filename or not target.is_file():
                    raise RobotModelError(f"{where}: file not found, got {filename!r}")


def load_robot_model(path: str | os.PathLike[str] | None = None) -> RobotModel:
    """Read the robot model from ``path``, ``$TURNPATH_HIL_URDF`` or the bundled ``urdf/diffbot.urdf``.

    >>> m = load_robot_model()
    >>> round(m.wheel_radius_m, 3), round(m.wheel_separation_m, 3)
    (0.033, 0.16)
    """
    chosen = path or os.environ.get("TURNPATH_HIL_URDF") or DEFAULT_URDF
    return _load(Path(chosen).resolve())
