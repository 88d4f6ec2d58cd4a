"""The emulated glove's settings (what the set commands change) and the timing they imply.

Kept apart from the serving loop so the rules (which sensors a record carries, how long the
glove takes to sample, what ``?P`` reports) are plain functions of plain data.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from handeyed.gloves import (
    BAUD,
    BITS_PER_BYTE,
    CG3_BASE_FPS,
    SAMPLE_NS_PER_SENSOR,
    SAMPLE_NS_PER_SENSOR_FILTERED,
    GloveModel,
)
from handeyed.hand import SENSOR_MASK_BIT

# Status byte and ``?P`` bits (§7).
STATUS_GLOVE_IN = 0x01
STATUS_SWITCH = 0x02
STATUS_LIGHT = 0x04
STATUS_ALWAYS = 0x80


@dataclass(slots=True)
class GloveSettings:
    """Power-up settings of one glove; the set commands mutate a copy of this."""

    model: GloveModel
    right_hand: bool = True
    filter: bool = True  # F, digital filter (default on, §7)
    switch_controls_light: bool = True  # J
    led: bool = True  # L, wrist LED
    switch: bool = False  # W
    status_byte: bool = False  # U
    timestamp: bool = False  # D
    quantised: bool = False  # Q
    analog_off: bool = False  # Z (CG III)
    sync: bool = False  # Y
    mask: int = 0  # software mask M; 0 means "not set yet": use the hardware mask
    count: int = 0  # N; 0 means "not set yet": all enabled sensors
    w1: int = 0  # T: 0 means "not set yet": the power-up period (see power_up_period_ticks)
    w2: int = 1
    baud_code: int = 0
    # CG III level one (16-bit stream): multiplier × 30 fps / USB divider.
    multiplier: int = 3  # 90 Hz, as in the real captures
    usb_enabled: bool = True
    usb_divider: int = 1

    def __post_init__(self) -> None:
        if not self.mask:
            self.mask = self.model.hardware_mask
        if not self.count:
            self.count = self.model.n_sensors
        if not self.w1:
            self.w1 = power_up_period_ticks(self.model)

    # -- what a record carries --

    def value_indices(self) -> list[int]:
        """Indices (into ``model.sensors``) of the values an 8-bit record carries, in order."""
        enabled = self.mask & self.model.hardware_mask
        chosen = [
            i for i, name in enumerate(self.model.sensors) if enabled >> SENSOR_MASK_BIT[name] & 1
        ]
        return chosen[: self.count]

    def record_length(self, errors: int = 0) -> int:
        """Bytes of an 8-bit record: head, values, timestamp, status, error pairs, NUL."""
        n = len(self.value_indices())
        return (
            1 + n + (5 if self.timestamp else 0) + (1 if self.status_byte else 0) + 2 * errors + 1
        )

    def sample_ns(self) -> int:
        """Time to sample the record's sensors, ns (§5)."""
        per = SAMPLE_NS_PER_SENSOR_FILTERED if self.filter else SAMPLE_NS_PER_SENSOR
        return len(self.value_indices()) * per

    def period_ns(self) -> int:
        """The ``T`` stream period w1 × w2 / 115200 s, in ns; 0 means "as fast as possible"."""
        return self.w1 * self.w2 * 1_000_000_000 // BAUD

    def min_period_ns(self) -> int:
        """The shortest period the glove can keep: sampling plus sending one record (§5)."""
        return self.sample_ns() + self.record_length() * BITS_PER_BYTE * 1_000_000_000 // BAUD

    def stream16_period_ns(self) -> int:
        """Period of the CG III 16-bit stream, ns."""
        return self.usb_divider * 1_000_000_000 // (CG3_BASE_FPS * self.multiplier)

    # -- what the queries report --

    def status(self, plugged: bool) -> int:
        """The status byte: bit 7 always set, glove-in, switch and light bits (§4.1)."""
        # The light bit follows the wrist LED (on at power-up; Shadow drops records without it).
        light = self.led
        return (
            STATUS_ALWAYS
            | (STATUS_GLOVE_IN if plugged else 0)
            | (STATUS_SWITCH if self.switch else 0)
            | (STATUS_LIGHT if light else 0)
        )

    def parameters(self, plugged: bool) -> bytes:
        """The 3 ``?P`` bytes (§7)."""
        b1 = (
            (0x01 if self.sync else 0)
            | (0x04 if self.status_byte else 0)
            | (0x08 if self.switch_controls_light else 0)
            | (0x10 if self.filter else 0)
            | (0x20 if self.timestamp else 0)
            | (0x40 if self.right_hand else 0)
            | (0x80 if plugged else 0)
        )
        b2 = 0x01 if self.quantised else 0
        return bytes((self.status(plugged), b1, b2))

    def apply_parameters(self, flags: bytes) -> None:
        """``P`` b0 b1 b2: set every flag at once (the hand and validity bits are read-only)."""
        b1, b2 = flags[1], flags[2]
        self.sync = bool(b1 & 0x01)
        self.status_byte = bool(b1 & 0x04)
        self.switch_controls_light = bool(b1 & 0x08)
        self.filter = bool(b1 & 0x10)
        self.timestamp = bool(b1 & 0x20)
        self.quantised = bool(b2 & 0x01)

    def flag(self, letter: str) -> bool:
        """Current value of the on/off setting ``letter`` (F J L W U D Q Z Y)."""
        return bool(getattr(self, _FLAG_FIELDS[letter]))

    def set_flag(self, letter: str, on: bool) -> None:
        setattr(self, _FLAG_FIELDS[letter], on)


_FLAG_FIELDS = {
    "F": "filter",
    "J": "switch_controls_light",
    "L": "led",
    "W": "switch",
    "U": "status_byte",
    "D": "timestamp",
    "Q": "quantised",
    "Z": "analog_off",
    "Y": "sync",
}


def power_up_period_ticks(model: GloveModel) -> int:
    """The ``T`` period (w1, with w2 = 1) a fresh glove streams ``S`` records at, ticks.

    Undocumented for the real glove (protocol notes §11). The emulator uses 100 Hz (1152 ticks)
    where the glove can keep it with its power-up digital filter on, even with timestamp and
    status bytes added, and otherwise the next multiple of 128 ticks that it can keep (90 Hz for
    22 sensors), so that a host which sends a plain ``S`` gets no ``e s`` errors.
    """
    n = model.n_sensors
    longest = 1 + n + 5 + 1 + 1  # head, values, timestamp, status, NUL
    need_ns = n * SAMPLE_NS_PER_SENSOR_FILTERED + longest * BITS_PER_BYTE * 1e9 / BAUD
    need_ticks = math.ceil(need_ns * BAUD / 1e9)
    return 1152 if need_ticks <= 1152 else -(-need_ticks // 128) * 128
