"""Small frozen value types for what flows through handeyed.

A :class:`RawRecord` is one record from the glove (counts, as sent); a :class:`JointSample` is
the same instant mapped to joint angles (radians). Both carry the gap-free ``seq`` of the glove
link and ``t_ns``, the host wall clock (``time.time_ns()``) when the record's last byte was read.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True, slots=True)
class RawRecord:
    """One glove record.

    ``sensors`` are raw counts in record order (1..255 for 8-bit records, 0..4095 for the CG III
    16-bit stream, whose 12 significant bits are 1..4094 on a healthy channel).
    ``device_ticks`` is the glove's own 32-bit timestamp counter (1 tick = 1/115200 s) when the
    timestamp is enabled, else ``None``; ``status`` the status byte when enabled, else ``None``.
    ``errors`` holds the error codes appended to the record (``"s"``: sampling too fast,
    ``"g"``: glove unplugged). ``timecode`` is the CG III 16-bit timecode text, else ``None``.
    """

    seq: int
    t_ns: int
    sensors: tuple[int, ...]
    device_ticks: int | None = None
    status: int | None = None
    errors: tuple[str, ...] = ()
    timecode: str | None = None


@dataclass(frozen=True, slots=True, eq=False)
class JointSample:
    """One instant of calibrated joint angles.

    ``angles`` is a float64 array in radians, ordered as ``names`` (normally
    :data:`handeyed.hand.JOINT_NAMES`). ``calibration`` is the id of the profile that produced it.
    """

    seq: int
    t_ns: int
    glove: str
    calibration: str
    filtered: bool
    names: tuple[str, ...]
    angles: np.ndarray = field(repr=False)

    def as_dict(self) -> dict[str, float]:
        """Angles by joint name, radians."""
        return dict(zip(self.names, self.angles.tolist(), strict=True))


class LinkState(enum.Enum):
    """State of the glove link, as the driver reports it."""

    CONNECTING = "connecting"
    PROBING = "probing"
    STREAMING = "streaming"
    STALLED = "stalled"  # port open, but the glove stopped answering
    DISCONNECTED = "disconnected"  # port gone; reconnecting with backoff
    CLOSED = "closed"
