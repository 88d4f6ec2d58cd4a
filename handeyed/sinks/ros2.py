"""``[outputs.ros2]``: ``sensor_msgs/msg/JointState`` for ROS 2 graphs on rmw_zenoh, no bridge.

Off by default. On the daemon's own Zenoh session, each sample is put on the key rmw_zenoh
would use for the topic (:func:`handeyed.transport.ros2_graph.topic_key`), as XCDR1 bytes
(:mod:`handeyed.transport.ros2_cdr`) with the attachment rmw_zenoh requires, and the node and
its publisher are announced with rmw_zenoh's liveliness tokens, so ``ros2 node list``,
``ros2 topic list`` and ``ros2 topic echo`` see them. The message:

* ``header.stamp`` from the record's ``t_ns`` (host wall clock), ``header.frame_id`` from the
  table (default ``handeyed_<glove>``);
* ``name``: the 25 joints of :data:`handeyed.hand.JOINT_NAMES`, each renamed by ``names``
  (``index_mcp = "rh_FFJ3"``) when the table maps it;
* ``position`` in radians; ``velocity`` the Kalman filter's rates (rad/s) when filtering is on,
  else empty; ``effort`` empty.

Runs inline: a ``put`` with congestion control DROP returns at once.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from handeyed.errors import ConfigError
from handeyed.hand import JOINT_NAMES
from handeyed.records import JointSample
from handeyed.sinks.base import Sink, SinkContext
from handeyed.transport import ros2_graph as graph
from handeyed.transport.ros2_cdr import JOINT_STATE_HASH, JOINT_STATE_TYPE, JointStateEncoder

_MAX_DOMAIN_ID = 232  # ROS 2's largest domain id


@dataclass(frozen=True, slots=True)
class Ros2Options:
    """``domain_id`` (0..232); ``topic`` (fully qualified; empty: ``/<namespace>/<glove>/
    joint_states``); ``frame_id`` (empty: ``handeyed_<glove>``); ``node`` name (empty: the
    same) in ``namespace``; ``names``: handeyed joint → published joint name."""

    domain_id: int = 0
    topic: str = ""
    frame_id: str = ""
    node: str = ""
    namespace: str = "/"
    names: Mapping[str, str] = field(default_factory=lambda: MappingProxyType({}))


def published_names(names: Mapping[str, str], key: str) -> tuple[str, ...]:
    """:data:`JOINT_NAMES` renamed by ``names``; ConfigError naming ``key.JOINT`` for a joint
    handeyed does not have, an empty name or a name given twice."""
    for joint, name in names.items():
        if joint not in JOINT_NAMES:
            raise ConfigError(f"no such joint (joints: {', '.join(JOINT_NAMES)})",
                              key=f"{key}.{joint}")  # fmt: skip
        if not isinstance(name, str) or not name.strip():
            raise ConfigError(f"expected a joint name, got {name!r}", key=f"{key}.{joint}")
    out = tuple(names.get(joint, joint) for joint in JOINT_NAMES)
    seen: dict[str, str] = {}
    for joint, name in zip(JOINT_NAMES, out, strict=True):
        if name in seen:
            # blame the entry of the table (the other joint may just keep its own name)
            blamed, other = (joint, seen[name]) if joint in names else (seen[name], joint)
            raise ConfigError(f"{name!r} is also the name of {other}", key=f"{key}.{blamed}")
        seen[name] = joint
    return out


class Ros2Sink(Sink):
    """Publishes every sample as a JointState on the rmw_zenoh key of ``topic``."""

    Options = Ros2Options
    blocking = False

    def __init__(self, name: str, options: Any = None, *, queue_limit: int = 0) -> None:
        super().__init__(name, options, queue_limit=queue_limit)
        opts: Ros2Options = self.options
        key = f"outputs.{name}"
        if not 0 <= opts.domain_id <= _MAX_DOMAIN_ID:
            raise ConfigError(f"must be 0..{_MAX_DOMAIN_ID}, got {opts.domain_id}",
                              key=f"{key}.domain_id")  # fmt: skip
        for option, check in (("topic", graph.validate_topic), ("node", graph.validate_node_name),
                              ("namespace", graph.validate_namespace)):  # fmt: skip
            value = getattr(opts, option)
            if value or option == "namespace":
                try:
                    check(value)
                except graph.Ros2NameError as err:
                    raise ConfigError(str(err), key=f"{key}.{option}") from err
        self.joint_names = published_names(opts.names, f"{key}.names")
        self.published = 0

    def open(self, context: SinkContext) -> None:
        if context.zenoh is None:
            raise ConfigError("needs the daemon's Zenoh session", key=f"outputs.{self.name}")
        opts: Ros2Options = self.options
        glove = context.keys.glove
        self.topic = opts.topic or f"/{context.keys.namespace}/{glove}/joint_states"
        node = opts.node or f"handeyed_{glove}"
        try:  # the defaults come from the Zenoh namespace and glove key, which ROS may refuse
            graph.validate_topic(self.topic)
            graph.validate_node_name(node)
        except graph.Ros2NameError as err:
            raise ConfigError(f"{err}: name the topic and node in this table",
                              key=f"outputs.{self.name}") from err  # fmt: skip
        self._encoder = JointStateEncoder(opts.frame_id or f"handeyed_{glove}", self.joint_names)
        self.key = graph.topic_key(opts.domain_id, self.topic, JOINT_STATE_TYPE, JOINT_STATE_HASH)
        zid = context.zenoh.zid
        # As rmw_zenoh numbers them: the node is entity 0 of its context, its publisher 1.
        node_entity = graph.Entity(opts.domain_id, zid, 0, 0, graph.NODE, "/", opts.namespace,
                                   node)  # fmt: skip
        publisher = graph.Entity(opts.domain_id, zid, 0, 1, graph.PUBLISHER, "/", opts.namespace,
                                 node, self.topic, graph.dds_type_name(JOINT_STATE_TYPE),
                                 JOINT_STATE_HASH, graph.Qos())  # fmt: skip
        self._gid = publisher.gid
        self._time_ns = context.clock.time_ns
        # binary (application/octet-stream): rmw_zenoh sets no encoding and reads none
        self._publisher: Any = context.zenoh.stream_publisher(self.key, binary=True)
        self._tokens = [context.zenoh.token(node_entity.key), context.zenoh.token(publisher.key)]
        self.tokens = [node_entity.key, publisher.key]

    def on_sample(self, sample: JointSample) -> None:
        if not self._publisher.matching:
            return  # no ROS 2 subscriber: nothing to encode
        velocity = sample.rates if sample.filtered else None
        payload = self._encoder.encode(sample.t_ns, sample.angles, velocity)
        # rmw_zenoh numbers a publisher's messages from 1
        attachment = graph.attachment(self.published + 1, self._time_ns(), self._gid)
        self._publisher.put(payload, attachment=attachment)
        self.published += 1

    def status(self) -> dict[str, Any]:
        return {"published": self.published, "topic": getattr(self, "topic", None),
                "key": getattr(self, "key", None)}  # fmt: skip

    def close(self) -> None:
        for token in reversed(getattr(self, "_tokens", [])):
            token.undeclare()
        self._tokens = []
        publisher, self._publisher = getattr(self, "_publisher", None), None
        if publisher is not None:
            publisher.undeclare()
