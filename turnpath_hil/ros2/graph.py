"""Names on rmw_zenoh's wire: data key expressions, liveliness tokens and the compact QoS string.

From ``ros2/rmw_zenoh`` ``docs/design.md`` ("Topic and Service name mapping to Zenoh key
expressions", "Graph Cache") and ``rmw_zenoh_cpp/src/detail/liveliness_utils.cpp``:

- data key: ``<domain_id>/<fully qualified name without its leading slash>/<dds type>/<type hash>``,
  e.g. ``0/chatter/std_msgs::msg::dds_::String_/RIHS01_df66...``;
- node token: ``@ros2_lv/<domain>/<zid>/<node id>/<node id>/NN/<enclave>/<namespace>/<node name>``;
- endpoint token: ``@ros2_lv/<domain>/<zid>/<node id>/<entity id>/<MP|MS>/<enclave>/<namespace>/
  <node name>/<topic>/<dds type>/<type hash>/<qos>``,

where enclave, namespace, node name and topic are *mangled* (every ``/`` becomes ``%``, so the
default namespace ``/`` is ``%`` and ``/odom`` is ``%odom``). ``@ros2_lv`` is a hermetic Zenoh
chunk: ``**`` never matches it, a subscriber must name it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal

__all__ = [
    "ADMIN_SPACE",
    "NodeInfo",
    "QoS",
    "check_namespace",
    "check_node_name",
    "dds_type_name",
    "fully_qualified_name",
    "mangle",
    "topic_key",
]

ADMIN_SPACE = "@ros2_lv"
_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_TYPE = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)/msg/([A-Za-z_][A-Za-z0-9_]*)$")

# rmw's enum values (rmw/types.h) as rmw_zenoh writes them in the QoS string.
_RELIABILITY = {"reliable": 1, "best_effort": 2}
_DURABILITY = {"transient_local": 1, "volatile": 2}
_HISTORY = {"keep_last": 1, "keep_all": 2}


@dataclass(frozen=True)
class QoS:
    """The QoS policies a liveliness token states; deadline, lifespan and liveliness stay default.

    ``keyexpr`` writes only what differs from rmw_zenoh's defaults (reliable, volatile, keep_last,
    depth 42), as ``qos_to_keyexpr`` does:

    >>> QoS(depth=7).keyexpr()
    '::,7:,:,:,,'
    >>> QoS(durability="transient_local", depth=1).keyexpr()
    ':1:,1:,:,:,,'
    """

    reliability: Literal["reliable", "best_effort"] = "reliable"
    durability: Literal["volatile", "transient_local"] = "volatile"
    history: Literal["keep_last", "keep_all"] = "keep_last"
    depth: int = 10

    def keyexpr(self) -> str:
        rel = "" if self.reliability == "reliable" else str(_RELIABILITY[self.reliability])
        dur = "" if self.durability == "volatile" else str(_DURABILITY[self.durability])
        hist = "" if self.history == "keep_last" else str(_HISTORY[self.history])
        depth = "" if self.depth == 42 else str(self.depth)
        return f"{rel}:{dur}:{hist},{depth}:,:,:,,"


def mangle(name: str) -> str:
    """rmw_zenoh's ``mangle_name``: every ``/`` becomes ``%``.

    >>> mangle("/robot1/odom")
    '%robot1%odom'
    """
    return name.replace("/", "%")


def dds_type_name(ros_type: str) -> str:
    """The type name as declared in DDS for CDR, which rmw_zenoh puts in keys and tokens.

    >>> dds_type_name("nav_msgs/msg/Odometry")
    'nav_msgs::msg::dds_::Odometry_'
    """
    m = _TYPE.match(ros_type)
    if m is None:
        raise ValueError(f"not a ROS 2 message type name (pkg/msg/Type): {ros_type!r}")
    return f"{m.group(1)}::msg::dds_::{m.group(2)}_"


def check_node_name(name: str) -> str:
    """``name`` if it is a valid ROS node name, else ValueError naming it."""
    if not _IDENT.match(name):
        raise ValueError(f"node name must be letters, digits and '_', got {name!r}")
    return name


def check_namespace(namespace: str) -> str:
    """``namespace`` in its canonical form (``/`` or ``/a/b``), or ValueError naming it."""
    ns = namespace or "/"
    if ns == "/":
        return ns
    parts = ns.split("/")
    if parts[0] != "" or not all(_IDENT.match(p) for p in parts[1:]):
        raise ValueError(
            f"namespace must be '/' or '/name[/name...]' of letters, digits and '_', got {namespace!r}"
        )
    return ns


def fully_qualified_name(namespace: str, name: str) -> str:
    """A topic name resolved in ``namespace``: absolute names stay, relative ones get the prefix.

    >>> fully_qualified_name("/robot1", "odom"), fully_qualified_name("/robot1", "/clock")
    ('/robot1/odom', '/clock')
    """
    if name.startswith("/"):
        return name
    ns = check_namespace(namespace)
    return f"/{name}" if ns == "/" else f"{ns}/{name}"


def topic_key(domain_id: int, fq_name: str, ros_type: str, type_hash: str) -> str:
    """The Zenoh key a topic's samples travel on.

    >>> topic_key(0, "/chatter", "std_msgs/msg/String", "RIHS01_00")
    '0/chatter/std_msgs::msg::dds_::String_/RIHS01_00'
    """
    return f"{domain_id}/{fq_name.strip('/')}/{dds_type_name(ros_type)}/{type_hash}"


@dataclass(frozen=True)
class NodeInfo:
    """One ROS 2 node as rmw_zenoh announces it. ``zid`` is the Zenoh session id in hex."""

    domain_id: int
    zid: str
    name: str
    namespace: str = "/"
    node_id: int = 0
    enclave: str = "/"

    def __post_init__(self) -> None:
        check_node_name(self.name)
        object.__setattr__(self, "namespace", check_namespace(self.namespace))

    def _head(self, entity_id: int, kind: str) -> str:
        return (
            f"{ADMIN_SPACE}/{self.domain_id}/{self.zid}/{self.node_id}/{entity_id}/{kind}/"
            f"{mangle(self.enclave)}/{mangle(self.namespace)}/{mangle(self.name)}"
        )

    def node_token(self) -> str:
        """The ``NN`` token: the node's own id stands in both id places."""
        return self._head(self.node_id, "NN")

    def endpoint_token(
        self,
        kind: Literal["MP", "MS"],
        entity_id: int,
        fq_name: str,
        ros_type: str,
        type_hash: str,
        qos: QoS,
    ) -> str:
        """The token of a publisher (``MP``) or subscription (``MS``) of this node."""
        return (
            f"{self._head(entity_id, kind)}/{mangle(fq_name)}/{mangle(dds_type_name(ros_type))}/"
            f"{mangle(type_hash)}/{qos.keyexpr()}"
        )
