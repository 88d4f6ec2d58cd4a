"""The glove models handeyed knows, and the line and timing facts every part shares.

One registry (:data:`GLOVE_MODELS`) is read by the configuration, the command-line choices, the
profile store, the driver, the codec and the emulator: a model's sensors in record order, its
native resolution, the modes it can stream in and the generic profile that fits it. The timing
constants (protocol notes §1, §5) are here too, so the driver's rate limits and the emulator's
pacing are computed from the same numbers.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

from handeyed.hand import SENSORS_18, SENSORS_22

#: Line rate of every CyberGlove II/III serial link (protocol notes §1), bits/s.
BAUD = 115200
#: Firmware version hi/lo and info-format version hi/lo a glove handeyed plays (the emulator,
#: a replayed recording) returns to ``?V``, by generation (no zero bytes, so NUL-delimited
#: readers cope).
FIRMWARE_VERSION = {2: bytes((2, 10, 1, 1)), 3: bytes((3, 2, 1, 1))}
#: Baud rates a CyberGlove can be set to (``?B``/``B``).
BAUD_RATES = (9600, 19200, 38400, 57600, 115200)
#: Bits on the wire per byte at 8N1 (start + 8 data + stop).
BITS_PER_BYTE = 10
#: Time the glove takes per sensor before a record can be sent (§5), ns.
SAMPLE_NS_PER_SENSOR = 250_000
SAMPLE_NS_PER_SENSOR_FILTERED = 375_600
#: CyberGlove III base frame rate of the 16-bit stream, frames per second (§3.3, §5).
CG3_BASE_FPS = 30
#: The rate handeyed asks for unless told otherwise (the glove's nominal rate), records/s.
NOMINAL_RATE_HZ = 100.0

#: How the driver can read records: ``poll`` (``G`` on deadlines), ``stream`` (8-bit ``S``
#: records at the ``T`` period), ``stream16`` (the CyberGlove III 12-bit time-coded stream).
MODES = ("poll", "stream", "stream16")
#: ``[glove] model`` may also say ``auto``: ask the glove.
AUTO = "auto"
#: How a glove can be reached (``[glove] interface``): a serial device, an emulated glove
#: in-process, or a recording played back as a glove (:mod:`handeyed.glove.ports`).
INTERFACES = ("serial", "virtual", "replay")

MASK_18 = 0x7BBB3F
MASK_22 = 0x7FFF7F


@dataclass(frozen=True, slots=True)
class GloveModel:
    """A glove model the driver and emulator know.

    ``sensors`` are the names in record order; ``generation`` 2 (CyberGlove II) or 3
    (CyberGlove III); ``bits`` the resolution of its native high-resolution stream (8 or 12);
    ``generic`` the shipped generic profile file for each record resolution it can send.
    """

    name: str
    sensors: tuple[str, ...]
    generation: int
    bits: int
    generic: Mapping[int, str]

    @property
    def n_sensors(self) -> int:
        return len(self.sensors)

    @property
    def max_count(self) -> int:
        """The largest value a healthy channel sends at the native resolution, counts."""
        return 255 if self.bits == 8 else 4094

    @property
    def hardware_mask(self) -> int:
        return MASK_22 if self.n_sensors == 22 else MASK_18

    @property
    def measures_dip(self) -> bool:
        return "index_dip" in self.sensors

    @property
    def modes(self) -> tuple[str, ...]:
        """The :data:`MODES` this glove can stream in."""
        return MODES if self.generation == 3 else MODES[:2]

    def record_bits(self, mode: str) -> int:
        """Resolution of the counts a record carries in ``mode``: 12 for ``stream16``, else 8."""
        return 12 if mode == "stream16" else 8


GLOVE_MODELS: Mapping[str, GloveModel] = MappingProxyType(
    {
        "cg2-18": GloveModel("cg2-18", SENSORS_18, 2, 8, {8: "generic-cg2-18.json"}),
        "cg2-22": GloveModel("cg2-22", SENSORS_22, 2, 8, {8: "generic.json"}),
        # A CyberGlove III polled with 8-bit G records uses the 22-sensor 8-bit map.
        "cg3": GloveModel("cg3", SENSORS_22, 3, 12, {8: "generic.json", 12: "generic-cg3.json"}),
    }
)
#: The model names, in registry order (command-line choices).
MODEL_NAMES: tuple[str, ...] = tuple(GLOVE_MODELS)


def glove_model(name: str) -> GloveModel:
    """The :class:`GloveModel` called ``name``; ``KeyError`` lists the known names."""
    try:
        return GLOVE_MODELS[name]
    except KeyError:
        raise KeyError(f"unknown glove model {name!r} (known: {', '.join(MODEL_NAMES)})") from None


def detect_model(n_sensors: int, info_text: str) -> str | None:
    """The model a glove that reports ``n_sensors`` (``?S``) and ``info_text`` (``?i``) is, or
    ``None`` when no model has that many sensors."""
    if n_sensors not in (18, 22):
        return None
    if "CyberGlove III" in info_text or info_text.startswith("CG3"):
        return "cg3"
    return f"cg2-{n_sensors}"


def achievable_rate_hz(n_values: int, *, filtered: bool, record_bytes: int | None = None) -> float:
    """The highest 8-bit record rate a glove can keep (protocol notes §5), records/s.

    1/f = 10 × L / baud + N × d, with L the record length in bytes (default N + 2) and d the
    per-sensor sampling time (0.25 ms, or 0.3756 ms with the digital filter on).
    """
    length = n_values + 2 if record_bytes is None else record_bytes
    d_ns = SAMPLE_NS_PER_SENSOR_FILTERED if filtered else SAMPLE_NS_PER_SENSOR
    return 1.0 / (BITS_PER_BYTE * length / BAUD + n_values * d_ns * 1e-9)
