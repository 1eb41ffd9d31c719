"""Keys, liveliness tokens and the QoS string against the examples of rmw_zenoh's docs/design.md."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

from turnpath_hil.ros2.graph import NodeInfo, QoS, dds_type_name, fully_qualified_name, topic_key

STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"  # design.md


def test_data_keys_of_the_design_doc() -> None:
    assert topic_key(0, "/chatter", "std_msgs/msg/String", STRING_HASH) == (
        "0/chatter/std_msgs::msg::dds_::String_/" + STRING_HASH
    )
    assert topic_key(0, fully_qualified_name("/robot1", "chatter"), "std_msgs/msg/String", STRING_HASH) == (
        "0/robot1/chatter/std_msgs::msg::dds_::String_/" + STRING_HASH
    )


def test_node_and_endpoint_tokens_of_the_design_doc() -> None:
    listener = NodeInfo(2, "aac3178e146ba6f1fc6e6a4085e77f21", "listener")
    assert listener.node_token() == "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener"
    assert listener.endpoint_token(
        "MS", 10, "/chatter", "std_msgs/msg/String", STRING_HASH, QoS(depth=10)
    ) == (
        "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/10/MS/%/%/listener/%chatter/"
        f"std_msgs::msg::dds_::String_/{STRING_HASH}/::,10:,:,:,,"
    )
    talker = NodeInfo(2, "8b20917502ee955ac4476e0266340d5c", "talker")
    assert talker.endpoint_token("MP", 10, "/chatter", "std_msgs/msg/String", STRING_HASH, QoS(depth=7)) == (
        "@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/"
        f"std_msgs::msg::dds_::String_/{STRING_HASH}/::,7:,:,:,,"
    )


def test_a_namespaced_node_mangles_its_namespace_and_topics() -> None:
    node = NodeInfo(0, "ab", "bridge", namespace="/robot1/arm")
    assert node.node_token() == "@ros2_lv/0/ab/0/0/NN/%/%robot1%arm/bridge"
    token = node.endpoint_token("MP", 3, "/robot1/arm/odom", "nav_msgs/msg/Odometry", "H", QoS(depth=10))
    assert token.split("/")[8:10] == ["bridge", "%robot1%arm%odom"]


@pytest.mark.parametrize(
    ("qos", "text"),
    [
        (QoS(depth=42), "::,:,:,:,,"),  # all of rmw_zenoh's defaults: nothing written
        (QoS(reliability="best_effort", depth=5), "2::,5:,:,:,,"),
        (QoS(durability="transient_local", depth=1), ":1:,1:,:,:,,"),
        (QoS(history="keep_all", depth=42), "::2,:,:,:,,"),
    ],
    ids=["defaults", "best_effort", "transient_local", "keep_all"],
)
def test_qos_string_writes_only_what_differs_from_rmw_zenohs_defaults(qos: QoS, text: str) -> None:
    assert qos.keyexpr() == text
    # keyexpr_to_qos needs 6 ':'-parts, history with 2 ','-parts, liveliness with 3
    parts = text.split(":")
    assert len(parts) == 6 and len(parts[2].split(",")) == 2 and len(parts[5].split(",")) == 3


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: dds_type_name("Odometry"), "not a ROS 2 message type name (pkg/msg/Type): 'Odometry'"),
        (lambda: NodeInfo(0, "ab", "my-node"), "node name must be letters, digits and '_', got 'my-node'"),
        (lambda: fully_qualified_name("robot1", "odom"), "namespace must be '/' or '/name[/name...]'"),
        (lambda: NodeInfo(0, "ab", "n", namespace="/a//b"), "got '/a//b'"),
    ],
    ids=["type", "node_name", "relative_namespace", "empty_segment"],
)
def test_bad_names_are_refused_with_the_value(call: object, message: str) -> None:
    with pytest.raises(ValueError, match=re.escape(message)):
        call()  # type: ignore[operator]


def test_the_pure_ros2_modules_load_neither_zenoh_nor_rosbags() -> None:
    code = (
        "import sys\n"
        "import turnpath_hil.ros2.graph, turnpath_hil.ros2.attachment, turnpath_hil.ros2.hashes\n"
        "import turnpath_hil.ros2.bridge, turnpath_hil.ros2.frames, turnpath_hil.ros2.grid\n"
        "print(sorted(m for m in ('zenoh', 'rosbags', 'pybullet', 'xxhash') if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
