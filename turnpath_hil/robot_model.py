"""Robot geometry and motor limits read from the URDF: the one source of truth for every part.

The simulator loads the URDF into PyBullet; the planner, the scenario checks and the controller
read the same file through :func:`load_robot_model` so wheel radius, wheel separation and the
footprint radius can never disagree between processes.

A URDF as ROS publishes it (xacro-expanded) loads with no edits (docs/robot.md, "Robots from ROS"):

- the root link is whatever link is no joint's child (``base_footprint`` or ``base_link``);
- the wheels are the two ``continuous`` joints attached to the root through fixed joints whose
  axes point sideways in the root frame (``wheel_joints=(left, right)`` names them instead);
- ``package://`` mesh URIs are resolved on ``$ROS_PACKAGE_PATH`` (and ``package_path``); the
  visual or collision element of a mesh that cannot be found is dropped, with one warning;
- a wheel joint without ``<limit>`` gets :data:`DEFAULT_WHEEL_SPEED_RAD_S` and
  :data:`DEFAULT_WHEEL_EFFORT_NM`, with one warning.

What PyBullet needs changed to drive such a robot the way the bundled one is driven (cylinder
tyres become spheres of the same radius, casters become spheres reaching the floor, tyre and
caster contacts, a tiny inertial for links without one) goes into
:attr:`RobotModel.pybullet_urdf_text`, a copy the simulator loads; the user's file is never
written (docs/robot.md says what changes and why).
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import math
import os
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from turnpath_hil.bundled import robot_urdf
from turnpath_hil.errors import RobotModelError

__all__ = [
    "DEFAULT_URDF",
    "DEFAULT_WHEEL_EFFORT_NM",
    "DEFAULT_WHEEL_SPEED_RAD_S",
    "RobotModel",
    "load_robot_model",
    "pybullet_urdf",
]

log = logging.getLogger(__name__)

#: Bundled robot (:func:`turnpath_hil.bundled.robot_urdf`, from any working directory). Override with
#: the ``TURNPATH_HIL_URDF`` environment variable or an explicit path.
DEFAULT_URDF = robot_urdf()

#: Wheel speed limit [rad/s] of a wheel joint without ``<limit velocity>``: the bundled robot's
#: (an XL430 servo, 0.33 m/s on 33 mm wheels). A scenario's ``robot.max_wheel_speed`` overrides it.
DEFAULT_WHEEL_SPEED_RAD_S = 10.0
#: Wheel torque limit [N m] of a wheel joint without ``<limit effort>``: the bundled robot's.
DEFAULT_WHEEL_EFFORT_NM = 1.5

#: A joint axis is lateral when its y component in the root frame is at least this (cos 8°).
_LATERAL_COS = 0.99
#: A link fixed to the base whose collision reaches this close to the floor [m] is a caster.
_CASTER_GAP_M = 0.005
#: Inertial given to a link without one (PyBullet would make it 1 kg with unit inertia).
_TINY_MASS_KG = 1e-5
_TINY_INERTIA_KG_M2 = 1e-9
#: The bundled robot's tyre and caster contacts (docs/robot.md, "Contacts and the caster").
_TYRE_CONTACT = {
    "lateral_friction": "1.0",
    "rolling_friction": "0.0",
    "spinning_friction": "0.0",
    "stiffness": "100000",
    "damping": "1000",
}
_CASTER_CONTACT = {
    "lateral_friction": "0.01",
    "rolling_friction": "0.0",
    "spinning_friction": "0.0",
    "stiffness": "100000",
    "damping": "1000",
}


@dataclass(frozen=True)
class RobotModel:
    """What the parts need to know about the robot, in SI units."""

    urdf_path: Path
    left_wheel_joint: str
    right_wheel_joint: str
    wheel_radius_m: float  # r of the seed paper
    wheel_separation_m: float  # 2a of the seed paper (distance between the wheel contact points)
    footprint_radius_m: float  # radius of the smallest P-centred circle holding every collision shape
    max_wheel_speed_rad_s: float  # from the wheel joints' <limit velocity> (or the default, or the scenario)
    max_wheel_torque_nm: float  # from the wheel joints' <limit effort> (or the default)
    root_link: str = "base_link"  # the URDF's root: PyBullet's base
    #: Point P (axle midpoint, on the floor) in the root link's frame [m]; ground truth is of P.
    p_in_root_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: The URDF PyBullet loads when it differs from the file (None: the file as it is).
    pybullet_urdf_text: str | None = dataclasses.field(default=None, repr=False, compare=False)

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
    if len(values) != n or not all(math.isfinite(v) for v in values):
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


def _rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF's fixed-axis roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                              math.cos(yaw), math.sin(yaw))  # fmt: skip
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _origin(element: ET.Element, where: str) -> np.ndarray:
    """The 4x4 transform of ``element``'s ``<origin>`` (identity when absent)."""
    t = np.eye(4)
    origin = element.find("origin")
    if origin is not None:
        t[:3, 3] = _floats(origin.get("xyz", "0 0 0"), 3, f"{where}/origin@xyz")
        t[:3, :3] = _rpy_matrix(*_floats(origin.get("rpy", "0 0 0"), 3, f"{where}/origin@rpy"))
    return t


def _link_frames(path: Path, root: ET.Element) -> tuple[str, dict[str, np.ndarray], dict[str, bool]]:
    """(root link, every link's frame in the root frame at zero joint angles, whether a link hangs
    off the root through fixed joints only)."""
    links = [lk.get("name", "") for lk in root.findall("link")]
    children: dict[str, list[ET.Element]] = {}
    is_child: set[str] = set()
    for joint in root.findall("joint"):
        parent, child = joint.find("parent"), joint.find("child")
        if parent is None or child is None:
            raise RobotModelError(f"{path}: joint {joint.get('name')!r} needs <parent> and <child>")
        children.setdefault(parent.get("link", ""), []).append(joint)
        is_child.add(child.get("link", ""))
    roots = [name for name in links if name not in is_child]
    if len(roots) != 1:
        raise RobotModelError(f"{path}: needs exactly one root link (no joint's child), got {roots}")
    frames = {roots[0]: np.eye(4)}
    rigid = {roots[0]: True}
    todo = [roots[0]]
    while todo:
        parent_link = todo.pop()
        for joint in children.get(parent_link, []):
            child_tag = joint.find("child")
            link = child_tag.get("link", "") if child_tag is not None else ""
            if link in frames:
                raise RobotModelError(f"{path}: link {link!r} is reached twice (a loop)")
            frames[link] = frames[parent_link] @ _origin(joint, f"{path}: {joint.get('name')}")
            rigid[link] = rigid[parent_link] and joint.get("type") == "fixed"
            todo.append(link)
    return roots[0], frames, rigid


def _wheel_axis(joint: ET.Element, frames: dict[str, np.ndarray], path: Path) -> np.ndarray:
    """The joint's axis in the root frame (unit vector)."""
    name = joint.get("name")
    axis_el = joint.find("axis")
    axis = np.array(
        _floats(axis_el.get("xyz") if axis_el is not None else "1 0 0", 3, f"{path}: {name}/axis@xyz")
    )
    norm = float(np.linalg.norm(axis))
    if norm == 0.0:
        raise RobotModelError(f"{path}: {name}/axis@xyz: must not be zero")
    parent = joint.find("parent").get("link", "")  # type: ignore[union-attr]
    joint_frame = frames[parent] @ _origin(joint, f"{path}: {name}")
    return joint_frame[:3, :3] @ axis / norm


def _discover_wheels(
    path: Path, root: ET.Element, frames: dict[str, np.ndarray], rigid: dict[str, bool],
    wheel_joints: tuple[str, str] | None,
) -> tuple[ET.Element, ET.Element]:  # fmt: skip
    joints = {j.get("name", ""): j for j in root.findall("joint")}
    if wheel_joints is not None:
        chosen = []
        for name in wheel_joints:
            joint = joints.get(name)
            if joint is None or joint.get("type") not in ("continuous", "revolute"):
                raise RobotModelError(f"{path}: needs a continuous joint named {name!r}")
            chosen.append(joint)
        return chosen[0], chosen[1]
    candidates = [
        j
        for j in joints.values()
        if j.get("type") == "continuous"
        and rigid.get(j.find("parent").get("link", ""), False)  # type: ignore[union-attr]
        and abs(_wheel_axis(j, frames, path)[1]) >= _LATERAL_COS
    ]
    if len(candidates) != 2:
        names = [j.get("name") for j in candidates]
        raise RobotModelError(
            f"{path}: needs exactly two continuous joints of the base with lateral axes (the wheels),"
            f" found {len(candidates)} {names}; name them with robot.wheel_joints: [left, right]"
        )
    # Left is the one further along +y (the root frame's left).
    a, b = sorted(candidates, key=lambda j: -frames[j.find("child").get("link", "")][1, 3])  # type: ignore[union-attr]
    return a, b


def _shape_reach(geometry: ET.Element, pose: np.ndarray, p_xy: np.ndarray, where: str) -> float | None:
    """Horizontal reach from P of a collision shape at ``pose`` (root frame); None for a mesh."""
    centre = pose[:3, 3]
    sphere, cyl, box = geometry.find("sphere"), geometry.find("cylinder"), geometry.find("box")
    if sphere is not None:
        return float(np.hypot(*(centre[:2] - p_xy))) + _number(sphere, "radius", where)
    if box is not None:
        size = np.array(_floats(box.get("size"), 3, f"{where}/box@size")) / 2.0
        corners = [centre + pose[:3, :3] @ (size * (2 * np.array(s) - 1)) for s in np.ndindex(2, 2, 2)]
        return max(float(np.hypot(*(c[:2] - p_xy))) for c in corners)
    if cyl is not None:
        radius, half = _number(cyl, "radius", where), _number(cyl, "length", where) / 2.0
        axis, u, v = pose[:3, 2], pose[:3, 0], pose[:3, 1]
        if abs(axis[2]) > 1 - 1e-9:  # upright: exact
            return float(np.hypot(*(centre[:2] - p_xy))) + radius
        # 180 rim points of each end disc: the farthest rim point is within 1° of a sample, so
        # dividing the sampled reach by cos 1° bounds the exact one from above.
        theta = np.linspace(0.0, 2 * math.pi, 180, endpoint=False)
        rim = np.outer(np.cos(theta), u) + np.outer(np.sin(theta), v)
        pts = np.concatenate([centre + s * half * axis + radius * rim for s in (-1.0, 1.0)])
        return float(np.max(np.hypot(pts[:, 0] - p_xy[0], pts[:, 1] - p_xy[1]))) / math.cos(math.pi / 180)
    if geometry.find("mesh") is not None:
        return None
    raise RobotModelError(f"{where}: only cylinder, sphere, box and mesh collision shapes are supported")


def _lowest_z(geometry: ET.Element, pose: np.ndarray, where: str) -> float | None:
    """Lowest point of a primitive collision shape at ``pose`` (root frame); None for a mesh."""
    centre, r = pose[:3, 3], pose[:3, :3]
    if (s := geometry.find("sphere")) is not None:
        return float(centre[2]) - _number(s, "radius", where)
    if (b := geometry.find("box")) is not None:
        half = np.array(_floats(b.get("size"), 3, f"{where}/box@size")) / 2.0
        return float(centre[2] - np.abs(r[2, :]) @ half)
    if (c := geometry.find("cylinder")) is not None:
        az = abs(float(r[2, 2]))
        return (
            float(centre[2])
            - az * _number(c, "length", where) / 2.0
            - math.sqrt(max(0.0, 1 - az * az)) * _number(c, "radius", where)
        )
    return None


def _package_dir(package: str, package_path: str) -> Path | None:
    """The directory of ROS package ``package`` on the ``os.pathsep``-separated ``package_path``:
    an entry named like it or holding a directory named like it, else a ``package.xml`` naming it
    anywhere below an entry (as ``ROS_PACKAGE_PATH`` is searched)."""
    entries = [Path(e) for e in package_path.split(os.pathsep) if e]
    for base in entries:
        for candidate in (base, base / package):
            if candidate.name == package and candidate.is_dir():
                return candidate
    return _manifests(package_path).get(package)


@lru_cache(maxsize=4)
def _manifests(package_path: str) -> dict[str, Path]:
    """Package name -> directory of every ``package.xml`` below the entries (walked once)."""
    found: dict[str, Path] = {}
    for entry in filter(None, package_path.split(os.pathsep)):
        base = Path(entry)
        if not base.is_dir():
            continue
        for manifest in sorted(base.rglob("package.xml")):
            try:
                name = ET.parse(manifest).getroot().findtext("name")
            except (OSError, ET.ParseError):
                name = None
            found.setdefault((name or manifest.parent.name).strip(), manifest.parent)
    return found


def _resolve_meshes(path: Path, root: ET.Element, package_path: str) -> tuple[bool, list[str]]:
    """Make every mesh filename absolute; drop the visual/collision element of each package://
    mesh that is not found. Returns (changed, the dropped elements). A relative or file:// mesh
    that does not exist is an error (PyBullet refuses the whole robot otherwise)."""
    changed, dropped = False, []
    for link in root.findall("link"):
        name = link.get("name")
        for kind in ("visual", "collision"):
            for element in link.findall(kind):
                mesh = element.find("geometry/mesh")
                if mesh is None:
                    continue
                filename = mesh.get("filename", "")
                where = f"{path}: {name}/{kind}/geometry/mesh@filename"
                if filename.startswith("package://"):
                    package, _, rest = filename.removeprefix("package://").partition("/")
                    home = _package_dir(package, package_path)
                    target = home / rest if home is not None else None
                    if target is None or not target.is_file():
                        link.remove(element)
                        dropped.append(f"{name}/{kind}")
                        changed = True
                        continue
                else:
                    local = Path(filename.removeprefix("file://"))
                    target = local if local.is_absolute() else path.parent / local
                    if not filename or not target.is_file():
                        raise RobotModelError(f"{where}: file not found, got {filename!r}")
                mesh.set("filename", str(target.resolve()))
                changed = changed or filename != str(target.resolve())
    return changed, dropped


def _set_contact(link: ET.Element, values: dict[str, str]) -> None:
    contact = ET.Element("contact")
    for key, value in values.items():
        ET.SubElement(contact, key, value=value)
    link.insert(0, contact)


@lru_cache(maxsize=8)
def _load(path: Path, wheel_joints: tuple[str, str] | None, package_path: str) -> RobotModel:
    try:
        tree = ET.parse(path)
    except (OSError, ET.ParseError) as exc:
        raise RobotModelError(f"{path}: cannot read URDF: {exc}") from None
    root = tree.getroot()
    links = {lk.get("name", ""): lk for lk in root.findall("link")}
    changed, dropped = _resolve_meshes(path, root, package_path)
    if dropped:
        log.warning(
            "%s: %d package:// mesh(es) not found on ROS_PACKAGE_PATH (%s); dropped their visual or"
            " collision elements (%s): a link's collision is its other shapes",
            path, len(dropped), package_path or "empty", ", ".join(dropped),
        )  # fmt: skip
    root_link, frames, rigid = _link_frames(path, root)
    left, right = _discover_wheels(path, root, frames, rigid, wheel_joints)

    def wheel(joint: ET.Element) -> tuple[np.ndarray, float, float, float, bool]:
        """(contact centre in the root frame, radius, speed limit, torque limit, limit given)."""
        name = joint.get("name", "")
        child = joint.find("child").get("link", "")  # type: ignore[union-attr]
        link = links[child]
        coll = link.find("collision")
        geom = coll.find("geometry") if coll is not None else None
        shape = (
            None
            if geom is None
            else next((s for s in (geom.find("sphere"), geom.find("cylinder")) if s is not None), None)
        )
        if shape is None:
            raise RobotModelError(f"{path}: the link of {name!r} needs a sphere or cylinder collision shape")
        where = f"{path}: {child}/collision"
        radius = _number(shape, "radius", where)
        centre = (frames[child] @ _origin(coll, where))[:3, 3]  # type: ignore[arg-type]
        limit = joint.find("limit")
        speed = effort = math.nan
        if limit is not None:
            speed = _number(limit, "velocity", f"{path}: {name}")
            effort = _number(limit, "effort", f"{path}: {name}")
        given = limit is not None and not math.isnan(speed) and not math.isnan(effort)
        if math.isnan(speed):
            speed = DEFAULT_WHEEL_SPEED_RAD_S
        if math.isnan(effort):
            effort = DEFAULT_WHEEL_EFFORT_NM
        return centre, radius, speed, effort, given

    c_left, r_left, v_left, t_left, given_l = wheel(left)
    c_right, r_right, v_right, t_right, given_r = wheel(right)
    if not math.isclose(r_left, r_right, rel_tol=1e-9):
        raise RobotModelError(f"{path}: wheel radii differ ({r_left} vs {r_right})")
    if not (given_l and given_r):
        log.warning(
            "%s: wheel joints %r, %r lack <limit velocity effort>; using %g rad/s and %g N m"
            " (a scenario's robot.max_wheel_speed sets the speed)",
            path, left.get("name"), right.get("name"), DEFAULT_WHEEL_SPEED_RAD_S, DEFAULT_WHEEL_EFFORT_NM,
        )  # fmt: skip
    p_in_root = (c_left + c_right) / 2.0
    p_in_root[2] -= r_left
    p_xy = p_in_root[:2]

    # Footprint: every primitive collision shape's horizontal reach from P at zero joint angles.
    footprint, meshes = 0.0, []
    for name, link in links.items():
        for coll in link.findall("collision"):
            geom = coll.find("geometry")
            if geom is None:
                continue
            where = f"{path}: {name}/collision"
            reach = _shape_reach(geom, frames[name] @ _origin(coll, where), p_xy, where)
            if reach is None:
                meshes.append(name)
            else:
                footprint = max(footprint, reach)
    if meshes:
        log.warning(
            "%s: collision meshes of %s are not counted in the footprint radius", path, ", ".join(meshes)
        )

    wheel_links = {j.find("child").get("link", "") for j in (left, right)}  # type: ignore[union-attr]
    for joint in (left, right):
        link = links[joint.find("child").get("link", "")]  # type: ignore[union-attr]
        cyl_geom = link.find("collision/geometry")
        if cyl_geom is not None and (cyl := cyl_geom.find("cylinder")) is not None:
            # A cylinder tyre touches the floor at its rim edges and the contact wanders between
            # them (docs/robot.md): a sphere of the same radius at the same centre touches on the
            # mid-plane, as the bundled robot's tyres do.
            cyl_geom.remove(cyl)
            ET.SubElement(cyl_geom, "sphere", radius=cyl.get("radius", ""))
            changed = True
            log.info(
                "%s: %s: cylinder tyre simulated as a sphere of radius %s",
                path,
                link.get("name"),
                cyl.get("radius"),
            )
        if link.find("contact") is None:
            _set_contact(link, _TYRE_CONTACT)
            changed = True
    for name, link in links.items():
        if name in wheel_links or not rigid.get(name, False):
            continue
        caster = False
        for coll in link.findall("collision"):
            geom = coll.find("geometry")
            where = f"{path}: {name}/collision"
            low = None if geom is None else _lowest_z(geom, frames[name] @ _origin(coll, where), where)
            if geom is None or low is None or low - p_in_root[2] > _CASTER_GAP_M:
                continue
            caster = True
            # A box or cylinder caster touches the floor along an edge or a face, and Bullet's
            # contact points jump between its corners; a caster hovering over the floor (published
            # robots leave 0.2-2 mm) lets the chassis pitch onto it and the tyres slip. Both made
            # the burger fixture's odometry drift up to 7 mm per 2.5 m; a sphere about the shape's
            # centre that reaches exactly down to the wheels' floor drifts 0.02 mm (docs/robot.md).
            centre_z = float((frames[name] @ _origin(coll, where))[2, 3])
            radius = f"{centre_z - p_in_root[2]:.6g}"
            sphere = geom.find("sphere")
            if sphere is None or sphere.get("radius") != radius:
                for old in list(geom):
                    geom.remove(old)
                ET.SubElement(geom, "sphere", radius=radius)
                changed = True
        if caster and link.find("contact") is None:
            _set_contact(link, _CASTER_CONTACT)  # slides freely in every direction, like a ball caster
            changed = True
    for link in links.values():
        if link.find("inertial") is None:
            inertial = ET.SubElement(link, "inertial")
            ET.SubElement(inertial, "mass", value=repr(_TINY_MASS_KG))
            tiny = repr(_TINY_INERTIA_KG_M2)
            ET.SubElement(inertial, "inertia", ixx=tiny, ixy="0", ixz="0", iyy=tiny, iyz="0", izz=tiny)
            changed = True

    model = RobotModel(
        urdf_path=path,
        left_wheel_joint=left.get("name", ""),
        right_wheel_joint=right.get("name", ""),
        wheel_radius_m=r_left,
        wheel_separation_m=abs(float(c_left[1] - c_right[1])),
        footprint_radius_m=footprint,
        max_wheel_speed_rad_s=min(v_left, v_right),
        max_wheel_torque_nm=min(t_left, t_right),
        root_link=root_link,
        p_in_root_m=(float(p_in_root[0]), float(p_in_root[1]), float(p_in_root[2])),
        pybullet_urdf_text=ET.tostring(root, encoding="unicode") if changed else None,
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
    if c_left[1] <= c_right[1]:
        raise RobotModelError(
            f"{path}: wheel {model.left_wheel_joint!r} must be left (+y of {root_link})"
            f" of {model.right_wheel_joint!r}"
        )
    return model


def load_robot_model(
    path: str | os.PathLike[str] | None = None,
    *,
    wheel_joints: Sequence[str] | None = None,
    max_wheel_speed_rad_s: float | None = None,
    package_path: Sequence[str | os.PathLike[str]] = (),
) -> RobotModel:
    """Read the robot model from ``path``, ``$TURNPATH_HIL_URDF`` or the bundled ``urdf/diffbot.urdf``.

    ``wheel_joints`` names the (left, right) wheel joints instead of finding them;
    ``max_wheel_speed_rad_s`` replaces the wheel joints' speed limit; ``package_path`` adds
    directories to search for ``package://`` meshes before ``$ROS_PACKAGE_PATH``.

    >>> m = load_robot_model()
    >>> round(m.wheel_radius_m, 3), round(m.wheel_separation_m, 3), m.left_wheel_joint
    (0.033, 0.16, 'left_wheel_joint')
    """
    chosen = path or os.environ.get("TURNPATH_HIL_URDF") or DEFAULT_URDF
    joints = None
    if wheel_joints is not None:
        if len(wheel_joints) != 2:
            raise ValueError(f"wheel_joints must be (left, right), got {wheel_joints!r}")
        joints = (str(wheel_joints[0]), str(wheel_joints[1]))
    search = os.pathsep.join([*(os.fspath(d) for d in package_path), os.environ.get("ROS_PACKAGE_PATH", "")])
    model = _load(Path(chosen).resolve(), joints, search.strip(os.pathsep))
    if max_wheel_speed_rad_s is not None:
        if not (math.isfinite(max_wheel_speed_rad_s) and max_wheel_speed_rad_s > 0):
            raise ValueError(f"max_wheel_speed_rad_s must be > 0, got {max_wheel_speed_rad_s}")
        model = dataclasses.replace(model, max_wheel_speed_rad_s=float(max_wheel_speed_rad_s))
    return model


def pybullet_urdf(model: RobotModel) -> Path:
    """The file PyBullet should load for ``model``: the URDF itself, or the sanitised copy
    (:attr:`RobotModel.pybullet_urdf_text`) written once under the temp directory, named by its
    content's hash so concurrent processes share it."""
    text = model.pybullet_urdf_text
    if text is None:
        return model.urdf_path
    digest = hashlib.sha256(text.encode()).hexdigest()[:16]
    folder = Path(tempfile.gettempdir()) / "turnpath-hil-urdf"
    target = folder / f"{model.urdf_path.stem}-{digest}.urdf"
    if not target.is_file():
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, suffix=".tmp")
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, target)  # atomic: a concurrent reader sees the whole file or none
    return target
