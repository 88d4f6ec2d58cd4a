"""``[outputs.zenoh]``: the JSON ``joints`` and ``raw`` streams and the ``alive`` token.

DESIGN §4.2. On by default. Runs inline (``put`` with congestion control DROP never waits
more than a moment). A stream nobody subscribes to is not encoded (its publisher's matching
status, :class:`~handeyed.transport.session.StreamPublisher`). The liveliness token is held
while frames flow: declared with the first sample, dropped when the link stops streaming
(stalled, unplugged, disconnected), declared again with the next sample.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from handeyed.errors import ConfigError
from handeyed.records import JointSample, LinkState, RawRecord
from handeyed.sinks.base import Sink, SinkContext
from handeyed.transport.payloads import JointsEncoder, encode_raw


@dataclass(frozen=True, slots=True)
class ZenohJsonOptions:
    """``joints``/``raw``: publish that stream (both by default)."""

    joints: bool = True
    raw: bool = True


class ZenohJsonSink(Sink):
    """Publishes every sample on ``<prefix>/joints`` and its record on ``<prefix>/raw``."""

    Options = ZenohJsonOptions
    blocking = False

    def open(self, context: SinkContext) -> None:
        if context.zenoh is None:
            raise ConfigError("needs the daemon's Zenoh session", key=f"outputs.{self.name}")
        self._zenoh = context.zenoh
        self._keys = context.keys
        self._glove = context.keys.glove
        self._encoder = JointsEncoder(self._glove)
        opts: ZenohJsonOptions = self.options
        self._joints = self._zenoh.stream_publisher(self._keys.joints) if opts.joints else None
        self._raw = self._zenoh.stream_publisher(self._keys.raw) if opts.raw else None
        self._token: Any = None
        self.published = 0

    def on_sample(self, sample: JointSample) -> None:
        if self._token is None:
            self._token = self._zenoh.token(self._keys.alive)
        joints = self._joints
        if joints is not None and joints.matching:
            joints.put(self._encoder.encode(sample))
            self.published += 1

    def on_raw(self, record: RawRecord) -> None:
        raw = self._raw
        if raw is not None and raw.matching:
            raw.put(encode_raw(record, self._glove))

    def on_link(self, state: LinkState) -> None:
        if state is not LinkState.STREAMING:
            self._drop_token()

    @property
    def alive(self) -> bool:
        return getattr(self, "_token", None) is not None

    def status(self) -> dict[str, Any]:
        keys = getattr(self, "_keys", None)
        return {
            "alive": self.alive,
            "published": getattr(self, "published", 0),
            "subscribed": {
                name: bool(pub is not None and pub.matching)
                for name, pub in (
                    ("joints", getattr(self, "_joints", None)),
                    ("raw", getattr(self, "_raw", None)),
                )
            },  # fmt: skip
            "key_prefix": keys.prefix if keys else None,
        }

    def close(self) -> None:
        self._drop_token()

    def _drop_token(self) -> None:
        token, self._token = getattr(self, "_token", None), None
        if token is not None:
            token.undeclare()
