"""How rmw_zenoh names a ROS 2 topic on Zenoh: data keys, liveliness tokens, attachments.

Pure (no Zenoh import): strings and bytes, built here and parsed back in the tests. Matched
against ros2/rmw_zenoh, ``rmw_zenoh_cpp/src/detail/`` (Jazzy/Rolling, zenoh 1.x):

* **Data key** (``liveliness_utils.cpp``, ``TopicInfo``): ``<domain_id>/<topic without its leading
  and trailing '/'>/<type>/<type hash>``, with the DDS-style type name
  (``type_support_common.hpp``): ``sensor_msgs::msg::dds_::JointState_``, and the RIHS01 hash
  (``rosidl_stringify_type_hash``).
* **Liveliness tokens** (``liveliness_utils.cpp``, ``Entity``), what ``ros2 node list`` and
  ``ros2 topic list/echo`` discover:
  ``@ros2_lv/<domain>/<zid>/<node id>/<entity id>/<NN|MP|MS|SS|SC>/<enclave>/<namespace>/<node>``
  and, for a topic entity, ``/<topic>/<type>/<type hash>/<qos>``; every ``/`` inside a part is
  written ``%`` (so the root namespace ``/`` is ``%``). The qos part is
  ``reliability:durability:history,depth:deadline_s,deadline_ns:lifespan_s,lifespan_ns:
  liveliness,lease_s,lease_ns`` with every value equal to rmw_zenoh's default left empty
  (``qos_to_keyexpr``; defaults in ``qos.cpp``: reliable, volatile, keep-last 42, infinite
  durations, automatic liveliness).
* **Attachment** (``attachment_helpers.cpp``; mandatory, a subscriber drops a sample without it):
  zenoh-ext serialization of ``int64 sequence_number`` (from 1, +1 per message),
  ``int64 source_timestamp`` (ns, system clock) and the 16-byte publisher gid as a sequence
  (LEB128 length, then the bytes): 33 bytes, little-endian.
* **GID**: rmw_zenoh fills it with XXH3-128 of the publisher's liveliness key; a subscriber only
  passes it on (``rmw_message_info_t.publisher_gid``), so handeyed uses another stable 16-byte
  digest of the same key (BLAKE2b-128) rather than a dependency for XXH3.

Humble's rmw_zenoh (24-byte gids, no type hashes) is not targeted.
"""

from __future__ import annotations

import hashlib
import re
import struct
from dataclasses import dataclass

ADMIN_SPACE = "@ros2_lv"
NODE, PUBLISHER, SUBSCRIPTION, SERVICE, CLIENT = "NN", "MP", "MS", "SS", "SC"
_KINDS = (NODE, PUBLISHER, SUBSCRIPTION, SERVICE, CLIENT)
#: ``RMW_GID_STORAGE_SIZE`` on Iron, Jazzy and Rolling.
GID_SIZE = 16
_ATTACHMENT = struct.Struct("<qqB")
ATTACHMENT_SIZE = _ATTACHMENT.size + GID_SIZE

# rmw's QoS enums (rmw/types.h).
RELIABLE, BEST_EFFORT = 1, 2
TRANSIENT_LOCAL, VOLATILE = 1, 2
KEEP_LAST, KEEP_ALL = 1, 2
#: rmw_zenoh's defaults: a value equal to one of these is left out of the token.
_DEFAULT = {"reliability": RELIABLE, "durability": VOLATILE, "history": KEEP_LAST, "depth": 42}

_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


class Ros2NameError(ValueError):
    """A ROS 2 topic, node or namespace name that ROS would refuse."""


def validate_topic(topic: str) -> str:
    """A fully qualified topic name (``/a/b_c``): ROS 2's rules for one, else Ros2NameError."""
    if not topic.startswith("/") or topic.endswith("/") or len(topic) < 2:
        raise Ros2NameError(f"{topic!r} is not a fully qualified topic name (e.g. /hand/joints)")
    for token in topic[1:].split("/"):
        if not _NAME.fullmatch(token):
            raise Ros2NameError(
                f"{topic!r}: {token!r} is not a name token (letters, digits, _; not first a digit)"
            )
    return topic


def validate_node_name(name: str) -> str:
    """A node name (no slashes): letters, digits and ``_``, not starting with a digit."""
    if not _NAME.fullmatch(name):
        raise Ros2NameError(f"{name!r} is not a node name (letters, digits, _; not first a digit)")
    return name


def validate_namespace(namespace: str) -> str:
    """``/`` or a fully qualified namespace (``/robot``)."""
    return namespace if namespace == "/" else validate_topic(namespace)


def dds_type_name(ros_type: str) -> str:
    """``sensor_msgs/msg/JointState`` → ``sensor_msgs::msg::dds_::JointState_``."""
    package, kind, name = ros_type.split("/")
    return f"{package}::{kind}::dds_::{name}_"


def mangle(name: str) -> str:
    """A name as one key segment: every ``/`` becomes ``%``."""
    return name.replace("/", "%")


def demangle(segment: str) -> str:
    return segment.replace("%", "/")


def topic_key(domain_id: int, topic: str, ros_type: str, type_hash: str) -> str:
    """The Zenoh key a topic's messages are put on, e.g.
    ``0/handeyed/right/joint_states/sensor_msgs::msg::dds_::JointState_/RIHS01_a13e…``."""
    return f"{domain_id}/{topic.strip('/')}/{dds_type_name(ros_type)}/{type_hash}"


@dataclass(frozen=True, slots=True)
class Qos:
    """The QoS a publisher offers (rmw enums; durations infinite). Default: ROS 2's default
    publisher profile, reliable, volatile, keep last 10."""

    reliability: int = RELIABLE
    durability: int = VOLATILE
    history: int = KEEP_LAST
    depth: int = 10

    def keyexpr(self) -> str:
        """The token's qos part: ``::,10:,:,:,,`` for the default."""

        def part(name: str) -> str:
            value = getattr(self, name)
            return "" if value == _DEFAULT[name] else str(value)

        return (f"{part('reliability')}:{part('durability')}:{part('history')},{part('depth')}"
                ":,:,:,,")  # fmt: skip

    @classmethod
    def parse(cls, text: str) -> Qos:
        """The inverse of :meth:`keyexpr` (finite deadlines, lifespans and leases refused)."""
        parts = text.split(":")
        if len(parts) != 6 or parts[3:] != [",", ",", ",,"]:
            raise ValueError(f"not an rmw_zenoh qos part with infinite durations: {text!r}")
        history, _, depth = parts[2].partition(",")

        def value(text: str, name: str) -> int:
            return int(text) if text else _DEFAULT[name]

        return cls(value(parts[0], "reliability"), value(parts[1], "durability"),
                   value(history, "history"), value(depth, "depth"))  # fmt: skip


@dataclass(frozen=True, slots=True)
class Entity:
    """One graph entity's liveliness token, as built by :func:`token` and parsed by
    :meth:`parse`. ``topic``/``ros_type``/``type_hash``/``qos`` are set for topic entities only;
    ``ros_type`` is the DDS-style name as it appears in the key."""

    domain_id: int
    zid: str
    node_id: int
    entity_id: int
    kind: str
    enclave: str
    namespace: str
    node: str
    topic: str | None = None
    ros_type: str | None = None
    type_hash: str | None = None
    qos: Qos | None = None

    @property
    def key(self) -> str:
        parts = [ADMIN_SPACE, str(self.domain_id), self.zid, str(self.node_id),
                 str(self.entity_id), self.kind, mangle(self.enclave), mangle(self.namespace),
                 mangle(self.node)]  # fmt: skip
        if self.kind != NODE:
            if self.topic is None or self.ros_type is None or self.type_hash is None:
                raise ValueError("a topic entity needs its topic, type and type hash")
            parts += [mangle(self.topic), mangle(self.ros_type), mangle(self.type_hash),
                      (self.qos or Qos()).keyexpr()]  # fmt: skip
        return "/".join(parts)

    @property
    def gid(self) -> bytes:
        """The 16-byte gid of this entity (a digest of its token; see the module docstring)."""
        return hashlib.blake2b(self.key.encode(), digest_size=GID_SIZE).digest()

    @classmethod
    def parse(cls, key: str) -> Entity:
        """The entity a liveliness token names; ValueError when it is not one of rmw_zenoh's."""
        parts = key.split("/")
        if len(parts) < 9 or parts[0] != ADMIN_SPACE or "" in parts or parts[5] not in _KINDS:
            raise ValueError(f"not an rmw_zenoh liveliness token: {key!r}")
        kind = parts[5]
        head = (int(parts[1]), parts[2], int(parts[3]), int(parts[4]), kind,
                demangle(parts[6]), demangle(parts[7]), demangle(parts[8]))  # fmt: skip
        if kind == NODE:
            if len(parts) != 9:
                raise ValueError(f"a node token has 9 parts, this one {len(parts)}: {key!r}")
            return cls(*head)
        if len(parts) != 13:
            raise ValueError(f"a topic token has 13 parts, this one {len(parts)}: {key!r}")
        return cls(*head, demangle(parts[9]), demangle(parts[10]), demangle(parts[11]),
                   Qos.parse(parts[12]))  # fmt: skip


def attachment(sequence_number: int, source_timestamp_ns: int, gid: bytes) -> bytes:
    """The attachment rmw_zenoh requires on every message (33 bytes)."""
    if len(gid) != GID_SIZE:
        raise ValueError(f"a gid has {GID_SIZE} bytes, got {len(gid)}")
    return _ATTACHMENT.pack(sequence_number, source_timestamp_ns, GID_SIZE) + gid


def parse_attachment(data: bytes) -> tuple[int, int, bytes]:
    """``(sequence_number, source_timestamp_ns, gid)`` of an attachment; ValueError if malformed."""
    if len(data) != ATTACHMENT_SIZE or data[_ATTACHMENT.size - 1] != GID_SIZE:
        raise ValueError(f"not an rmw_zenoh attachment ({len(data)} bytes): {data!r}")
    seq, ts, _ = _ATTACHMENT.unpack_from(data)
    return seq, ts, bytes(data[_ATTACHMENT.size :])
