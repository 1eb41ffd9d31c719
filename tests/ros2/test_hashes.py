"""The pinned RIHS01 table, checked against rosbags' REP-2011 computation and published values."""

from __future__ import annotations

import pytest
from rosbags.typesys import Stores, get_typestore

from turnpath_hil.ros2.hashes import HUMBLE_PLACEHOLDER, TYPE_HASHES, type_hash

# Published: rmw_zenoh's docs/design.md (String) and others' golden tests of Jazzy's hashes.
PUBLISHED = {
    "std_msgs/msg/String": "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
    "nav_msgs/msg/Odometry": "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
    "nav_msgs/msg/Path": "RIHS01_1957a5bb3cee5da65c4e52e52b65a93df227efce4c20f8458b36e73066ca334b",
    "geometry_msgs/msg/Twist": "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a",
    "sensor_msgs/msg/LaserScan": "RIHS01_64c191398013af96509d518dac71d5164f9382553fce5c1f8cca5be7924bd828",
}


@pytest.mark.parametrize("store", [Stores.ROS2_JAZZY, Stores.ROS2_KILTED], ids=["jazzy", "kilted"])
@pytest.mark.parametrize("ros_type", sorted(TYPE_HASHES))
def test_pinned_hash_is_what_rosbags_computes(store: Stores, ros_type: str) -> None:
    assert get_typestore(store).hash_rihs01(ros_type) == type_hash(ros_type, "jazzy")
    assert type_hash(ros_type, "kilted") == type_hash(ros_type, "jazzy")


@pytest.mark.parametrize("ros_type", sorted(PUBLISHED))
def test_published_hashes(ros_type: str) -> None:
    assert get_typestore(Stores.ROS2_JAZZY).hash_rihs01(ros_type) == PUBLISHED[ros_type]
    if ros_type in TYPE_HASHES:
        assert type_hash(ros_type, "jazzy") == PUBLISHED[ros_type]


def test_humble_has_the_placeholder_and_unknown_types_are_refused() -> None:
    assert {type_hash(t, "humble") for t in TYPE_HASHES} == {HUMBLE_PLACEHOLDER}
    with pytest.raises(ValueError, match="no RIHS01 hash pinned for 'std_msgs/msg/String'"):
        type_hash("std_msgs/msg/String", "jazzy")
