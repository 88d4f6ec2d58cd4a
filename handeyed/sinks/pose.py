"""``[outputs.pose]``: the 26 OpenXR hand joint poses on ``<prefix>/pose`` (binary).

On by default. Every sample is posed by forward kinematics on the hand's skeleton
(:class:`handeyed.pose.HandPoser`) and published as an 856-byte :mod:`handeyed.pose.payload`
message. The skeleton is the generic one (:data:`handeyed.hand.LINK_LENGTHS`, fractions of the
hand length) scaled to ``hand_length_mm``: calibration profiles carry no link lengths or hand
length yet. Poses are in the wrist joint's space, unless ``wrist_key`` names a Zenoh key on
which a tracker publishes the wrist joint's pose (28 bytes, :func:`handeyed.pose.unpack_wrist`);
from its first valid message on, poses are in the tracker's space (flag bit 2), the latest
wrist pose applying to each sample. A wrist message that is not valid is counted, logged once
and ignored (the previous wrist pose stays).

Runs inline: the pose is vectorised numpy (tens of µs, ``handeyed bench outputs``) and the
``put`` drops under congestion rather than wait. While no subscriber matches the key the
pose is not computed at all.
"""

from __future__ import annotations

import logging
import math
import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from handeyed.errors import ConfigError
from handeyed.pose.openxr import HandPoser, matrix
from handeyed.pose.payload import pack, unpack_wrist
from handeyed.records import JointSample
from handeyed.sinks.base import Sink, SinkContext
from handeyed.transport.payloads import PayloadError

log = logging.getLogger(__name__)

#: Hand lengths (wrist crease to middle fingertip, mm) a pose can be made for.
HAND_LENGTH_MM = (100.0, 300.0)
_KEY_EXPR = re.compile(r"^[^\s/*?#$]+(/[^\s/?#$]+)*$")
#: Log the wrist errors the first time and then every this many.
ERROR_LOG_EVERY = 1000


@dataclass(frozen=True, slots=True)
class PoseOptions:
    """``hand_length_mm``: the wearer's hand, wrist crease to the tip of the middle finger;
    ``wrist_key``: a Zenoh key expression a tracker publishes the wrist pose on (empty: none)."""

    hand_length_mm: float = 185.0
    wrist_key: str = ""


class PoseSink(Sink):
    """Publishes the OpenXR joint poses of every sample on ``<prefix>/pose``."""

    Options = PoseOptions
    blocking = False

    def __init__(self, name: str, options: Any = None, *, queue_limit: int = 0) -> None:
        super().__init__(name, options, queue_limit=queue_limit)
        opts: PoseOptions = self.options
        key = f"outputs.{name}"
        lo, hi = HAND_LENGTH_MM
        if not lo <= opts.hand_length_mm <= hi:
            raise ConfigError(f"must be {lo:g}..{hi:g} mm, got {opts.hand_length_mm:g}",
                              key=f"{key}.hand_length_mm")  # fmt: skip
        if opts.wrist_key and not _KEY_EXPR.match(opts.wrist_key):
            raise ConfigError(f"not a Zenoh key expression: {opts.wrist_key!r}",
                              key=f"{key}.wrist_key")  # fmt: skip
        self.sent = 0
        self.invalid = 0
        self.wrist_received = 0
        self.wrist_errors = 0
        self.last_wrist_error: str | None = None
        self._key: str | None = None
        self._wrist: tuple[np.ndarray, np.ndarray] | None = None
        self._wrist_payload: bytes | None = None
        self._wrist_seen: bytes | None = None
        self._subscriber: Any = None

    def open(self, context: SinkContext) -> None:
        if context.zenoh is None:
            raise ConfigError("needs the daemon's Zenoh session", key=f"outputs.{self.name}")
        opts: PoseOptions = self.options
        self._left = context.glove.hand == "left"
        self._poser = HandPoser(hand="left" if self._left else "right",
                                hand_length_m=opts.hand_length_mm / 1000.0)  # fmt: skip
        self._key = context.keys.pose
        self._publisher = context.zenoh.stream_publisher(self._key, binary=True)
        if opts.wrist_key:
            self._subscriber = context.zenoh.subscriber(opts.wrist_key, self._on_wrist)

    def _on_wrist(self, payload: bytes) -> None:
        """A tracker's message, on Zenoh's thread: keep it (one reference), nothing else."""
        self._wrist_payload = payload
        self.wrist_received += 1

    def _current_wrist(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The latest valid wrist pose (position m, rotation matrix), decoding a new message."""
        payload = self._wrist_payload
        if payload is not self._wrist_seen and payload is not None:
            self._wrist_seen = payload
            try:
                wrist = unpack_wrist(payload)
            except PayloadError as err:
                self.wrist_errors += 1
                self.last_wrist_error = str(err)
                if self.wrist_errors == 1 or self.wrist_errors % ERROR_LOG_EVERY == 0:
                    log.warning("output %s: wrist pose on %s ignored (%d so far): %s", self.name,
                                self.options.wrist_key, self.wrist_errors, err)  # fmt: skip
            else:
                self._wrist = (wrist.position, matrix(wrist.rotation))
        return self._wrist

    def on_sample(self, sample: JointSample) -> None:
        if not self._publisher.matching:
            return  # nobody subscribes to the poses: nothing to compute
        angles = sample.angles
        if not math.isfinite(angles.sum()):  # one sum is the cheapest test for a NaN or inf
            # a joint the map gave no number (listed as invalid in joints) stays at rest
            angles = np.where(np.isfinite(angles), angles, 0.0)
            self.invalid += 1
        wrist = self._current_wrist()
        joints = self._poser.pose(angles, wrist)
        self._publisher.put(pack(sample.seq, sample.t_ns, joints, filtered=sample.filtered,
                                 left=self._left, wrist_tracked=wrist is not None))  # fmt: skip
        self.sent += 1

    def status(self) -> dict[str, Any]:
        opts: PoseOptions = self.options
        return {
            "key": self._key,
            "sent": self.sent,
            "subscribed": bool(getattr(self, "_publisher", None) and self._publisher.matching),
            "invalid": self.invalid,
            "hand_length_mm": opts.hand_length_mm,
            "skeleton": "generic",
            "wrist_key": opts.wrist_key or None,
            "wrist_tracked": self._wrist is not None,
            "wrist_received": self.wrist_received,
            "wrist_errors": self.wrist_errors,
            "last_wrist_error": self.last_wrist_error,
        }

    def close(self) -> None:
        subscriber, self._subscriber = self._subscriber, None
        if subscriber is not None:
            subscriber.undeclare()
