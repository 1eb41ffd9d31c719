"""RIHS01 type hashes of the message types the bridge speaks, per ROS 2 distro.

Since Iron, rosidl hashes every type description (REP-2011, "RIHS01": SHA-256 over a canonical
JSON of the type and everything it references) and rmw_zenoh puts the hash in every data key and
token, so a subscriber only meets publishers of exactly its type definition. Humble has no type
descriptions: rmw_zenoh's humble branch writes the constant ``TypeHashNotSupported`` instead.

The table is pinned here so the bridge's keys do not hinge on a library's computation at run time;
``tests/ros2/test_hashes.py`` checks it two ways: against ``rosbags``' own RIHS01 computation from
its Jazzy and Kilted message definitions, and against hashes published by rmw_zenoh's design doc
and others' golden tests. None of these definitions changed between Jazzy and Kilted.
"""

from __future__ import annotations

from typing import Literal

__all__ = ["DISTROS", "HUMBLE_PLACEHOLDER", "TYPE_HASHES", "Distro", "type_hash"]

Distro = Literal["jazzy", "kilted", "humble"]
DISTROS: tuple[Distro, ...] = ("jazzy", "kilted", "humble")
HUMBLE_PLACEHOLDER = "TypeHashNotSupported"

#: Jazzy and Kilted hashes (identical for these types): the SHA-256 hex digest after ``RIHS01_``.
TYPE_HASHES: dict[str, str] = {
    "geometry_msgs/msg/Twist": "9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a",
    "geometry_msgs/msg/TwistStamped": "5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64",
    "nav_msgs/msg/OccupancyGrid": "8d348150c12913a31ee0ec170fbf25089e4745d17035792a1ba94d6f0bc0cfc7",
    "nav_msgs/msg/Odometry": "3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
    "nav_msgs/msg/Path": "1957a5bb3cee5da65c4e52e52b65a93df227efce4c20f8458b36e73066ca334b",
    "rosgraph_msgs/msg/Clock": "692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564",
    "sensor_msgs/msg/LaserScan": "64c191398013af96509d518dac71d5164f9382553fce5c1f8cca5be7924bd828",
    "tf2_msgs/msg/TFMessage": "e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
}


def type_hash(ros_type: str, distro: Distro) -> str:
    """The hash chunk of keys and tokens for ``ros_type`` on ``distro``.

    >>> type_hash("nav_msgs/msg/Odometry", "humble")
    'TypeHashNotSupported'
    """
    if distro == "humble":
        return HUMBLE_PLACEHOLDER
    try:
        return "RIHS01_" + TYPE_HASHES[ros_type]
    except KeyError:
        raise ValueError(f"no RIHS01 hash pinned for {ros_type!r}") from None
