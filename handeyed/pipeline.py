"""The per-record path: raw counts → calibrated angles → Kalman → JSON payloads.

Pure and synchronous: no I/O, no Zenoh. The daemon swaps ``mapper`` (one reference, on the
loop thread) to hot-reload a calibration; the next record uses the new map, none is lost or
mapped twice.
"""

from __future__ import annotations

import json
import math

import numpy as np

from handeyed.filtering import JointKalman
from handeyed.hand import JOINT_NAMES
from handeyed.profile.mapper import Mapper
from handeyed.records import RawRecord

_ENC = json.JSONEncoder(allow_nan=False, separators=(",", ":"))


class Pipeline:
    """Maps records with ``mapper`` and smooths them with ``kalman`` (None: no smoothing).

    ``process`` returns the ``joints`` and ``raw`` payloads (UTF-8 JSON bytes, DESIGN §4.2).
    Non-finite angles (a profile that extrapolates badly, a NaN from the filter) are sent as
    ``null`` so the payload stays valid JSON.
    """

    def __init__(self, mapper: Mapper, kalman: JointKalman | None, glove: str) -> None:
        self.mapper = mapper
        self.kalman = kalman
        self.glove = glove
        self._angles = np.zeros(len(JOINT_NAMES))
        self._smoothed = np.zeros(len(JOINT_NAMES))
        self._names = JOINT_NAMES
        self.last_angles: np.ndarray = self._angles
        # The joints payload as a %-template: the keys never change, so only the numbers are
        # formatted per record (repr of a float is its shortest round-tripping form, as json's).
        angles = ",".join(f"{json.dumps(n)}:%r" for n in JOINT_NAMES)
        self._joints_head = '{"seq":%d,"t_ns":%d,"glove":' + json.dumps(glove) + ',"calibration":'
        self._joints_tail = ',"filtered":' + ("true" if kalman is not None else "false")
        self._joints_tail += ',"angles":{' + angles + "}}"

    def map(self, record: RawRecord) -> np.ndarray:
        """Calibrated (and, when enabled, smoothed) angles of ``record``, radians."""
        angles = self.mapper.map(record.sensors, out=self._angles)  # a tuple fills φ directly
        if self.kalman is not None:
            angles = self.kalman.step(angles, out=self._smoothed)
        self.last_angles = angles
        return angles

    def encode_joints(self, record: RawRecord, angles: np.ndarray) -> bytes:
        values = angles.tolist()
        if all(map(math.isfinite, values)):
            head = self._joints_head % (record.seq, record.t_ns)
            calibration = json.dumps(self.mapper.profile_id)
            return (head + calibration + self._joints_tail % tuple(values)).encode()
        values = [v if math.isfinite(v) else None for v in values]
        return _ENC.encode(
            {
                "seq": record.seq,
                "t_ns": record.t_ns,
                "glove": self.glove,
                "calibration": self.mapper.profile_id,
                "filtered": self.kalman is not None,
                "angles": dict(zip(self._names, values, strict=True)),
            }
        ).encode()

    def encode_raw(self, record: RawRecord) -> bytes:
        return _ENC.encode(
            {
                "seq": record.seq,
                "t_ns": record.t_ns,
                "glove": self.glove,
                "sensors": list(record.sensors),
                "device_ticks": record.device_ticks,
                "status": record.status,
            }
        ).encode()

    def process(self, record: RawRecord) -> tuple[bytes, bytes]:
        """The ``joints`` and ``raw`` payloads for one record."""
        angles = self.map(record)
        return self.encode_joints(record, angles), self.encode_raw(record)
