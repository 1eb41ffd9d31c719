"""``turnpath-hil ros2``: the flags of the ROS 2 bridge process (:mod:`turnpath_hil.nodes.ros2_bridge`).

Their defaults are :class:`~turnpath_hil.nodes.ros2_bridge.Ros2NodeConfig`'s and
:class:`~turnpath_hil.ros2.bridge.BridgeConfig`'s; ``ROS_DOMAIN_ID`` is read when ``--ros-domain``
is not given. A bad setting is one line and exit 2, before any session opens (docs/ros2.md).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from turnpath_hil.argtypes import non_negative_float, non_negative_int, positive_float
from turnpath_hil.bus import BusConfig
from turnpath_hil.commands.bus_flags import add_bus_arguments, bus_config_from_args, keys_from_args

if TYPE_CHECKING:
    from turnpath_hil.nodes.ros2_bridge import Ros2NodeConfig
    from turnpath_hil.ros2.bridge import CmdVelType

__all__ = ["CMD_VEL_CHOICES", "add_parser", "config_from_args", "run_ros2"]

#: ``--cmd-vel`` choice -> the message types subscribed
CMD_VEL_CHOICES: dict[str, tuple[CmdVelType, ...]] = {
    "twist": ("twist",),
    "stamped": ("stamped",),
    "both": ("twist", "stamped"),
}


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    from turnpath_hil.nodes import ros2_bridge
    from turnpath_hil.ros2.hashes import DISTROS

    node = ros2_bridge.Ros2NodeConfig()
    d = node.bridge
    cmd_vel = next(k for k, v in CMD_VEL_CHOICES.items() if v == d.cmd_vel_types)
    p = subparsers.add_parser(
        "ros2",
        help="bridge the bus to ROS 2 topics over rmw_zenoh (/odom, /tf, /scan, /map, /cmd_vel, ...)",
        description=(ros2_bridge.__doc__ or "").splitlines()[0],
    )
    add_bus_arguments(p, listen_by_default=False)
    g = p.add_argument_group("ROS 2 side (rmw_zenoh)")
    g.add_argument(
        "--ros-connect",
        action="append",
        metavar="ENDPOINT",
        default=None,
        help="ROS Zenoh router (rmw_zenohd) to connect to, as a client"
        f" (repeatable; {', '.join(node.ros.connect)})",
    )
    g.add_argument(
        "--ros-zenoh-config",
        type=Path,
        metavar="FILE",
        default=node.ros.config_file,
        help="Zenoh JSON5 config of the ROS session",
    )
    g.add_argument(
        "--ros-distro",
        choices=DISTROS,
        default=d.distro,
        help=f"type hashes of this distro (default {d.distro})",
    )
    g.add_argument(
        "--ros-domain",
        type=non_negative_int,
        default=None,
        help="ROS_DOMAIN_ID (default: $ROS_DOMAIN_ID, else 0)",
    )
    g.add_argument(
        "--ros-namespace", default=d.namespace, help="namespace of the node and its topics (default /)"
    )
    g.add_argument("--ros-node-name", default=d.node_name, help=f"node name (default {d.node_name})")
    g.add_argument(
        "--cmd-vel",
        choices=tuple(CMD_VEL_CHOICES),
        default=cmd_vel,
        help=f"subscribe cmd_vel as geometry_msgs/Twist, TwistStamped or both (default {cmd_vel})",
    )
    g.add_argument(
        "--cmd-vel-timeout",
        type=positive_float,
        default=d.cmd_vel_timeout_s,
        help=f"sim seconds without /cmd_vel after which the robot is stopped (default {d.cmd_vel_timeout_s})",
    )
    g.add_argument(
        "--rtf",
        type=non_negative_float,
        default=d.rtf,
        help="lockstep pacing: sim seconds per wall second (default 1 = real time; 0 = as fast as possible)",
    )
    g.add_argument(
        "--map-resolution", type=positive_float, default=d.map_resolution_m, help="map cell size [m]"
    )
    g.add_argument("--map-frame", default=d.frames.map)
    g.add_argument("--odom-frame", default=d.frames.odom)
    g.add_argument("--base-frame", default=d.frames.base)
    p.set_defaults(handler=run_ros2)
    return p


def config_from_args(args: argparse.Namespace) -> Ros2NodeConfig:
    """The validated :class:`~turnpath_hil.nodes.ros2_bridge.Ros2NodeConfig`; ``ValueError``
    names the flag or variable and the value."""
    from turnpath_hil.nodes.ros2_bridge import Ros2NodeConfig
    from turnpath_hil.ros2.bridge import BridgeConfig
    from turnpath_hil.ros2.frames import Frames

    domain = args.ros_domain
    if domain is None:
        raw = os.environ.get("ROS_DOMAIN_ID", "").strip()
        try:
            domain = int(raw) if raw else 0
        except ValueError:
            raise ValueError(f"ROS_DOMAIN_ID must be an integer, got {raw!r}") from None
    frames = Frames(map=args.map_frame, odom=args.odom_frame, base=args.base_frame, scan=args.base_frame)
    bridge = BridgeConfig(
        distro=args.ros_distro,
        domain_id=domain,
        namespace=args.ros_namespace,
        node_name=args.ros_node_name,
        frames=frames,
        cmd_vel_types=CMD_VEL_CHOICES[args.cmd_vel],
        cmd_vel_timeout_s=args.cmd_vel_timeout,
        rtf=args.rtf,
        map_resolution_m=args.map_resolution,
    )
    default = Ros2NodeConfig().ros
    ros = BusConfig(connect=tuple(args.ros_connect or default.connect), config_file=args.ros_zenoh_config)
    return Ros2NodeConfig(
        bridge=bridge,
        keys=keys_from_args(args),
        bus=bus_config_from_args(args, listen_by_default=False),
        ros=ros,
    )


def run_ros2(args: argparse.Namespace) -> int:
    try:
        config = config_from_args(args)
    except ValueError as exc:
        print(f"turnpath-hil ros2: {exc}", file=sys.stderr)
        return 2
    try:
        import turnpath_hil.ros2.codec  # noqa: F401  (the ros2 extra: rosbags, xxhash)
    except ModuleNotFoundError as exc:
        print(
            f"turnpath-hil ros2: needs the ros2 extra ({(exc.name or 'rosbags').split('.')[0]} is missing): "
            "pip install 'turnpath-hil[ros2]'",
            file=sys.stderr,
        )
        return 2
    from turnpath_hil.nodes.ros2_bridge import main

    return main(config)
