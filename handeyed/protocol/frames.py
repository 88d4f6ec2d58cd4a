"""Record layouts shared by the host and device codecs (protocol notes §4).

8-bit records (``G`` poll, ``S`` stream)::

    head  v_1 .. v_N  [flags t0 t1 t2 t3]  [status]  [('e' code)...]  0x00

16-bit CG III records (``1S`` stream), 61 bytes, back to back, no sync byte::

    'HH:MM:SS:FF:nS' (14 ASCII)  22 × uint16 big-endian  '\\r' '\\n' 0x00
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass

from handeyed.errors import ProtocolUsageError
from handeyed.gloves import CG3_BASE_FPS

#: Device timestamp counter frequency: one tick is 1/115200 s (8.68 µs).
TICKS_PER_SECOND = 115200

TIMESTAMP_LENGTH = 5
#: Bit 7 of the timestamp flag byte is documented as always set ("1xxxDCBA").
TIMESTAMP_FLAG_ALWAYS = 0x80
#: A zero count byte is sent as this stand-in with its flag bit set (VTI XORs flagged bytes with 1).
TIMESTAMP_STAND_IN = 0x01
#: Status byte bits (§4.1): glove in, wrist switch, light; bit 7 is always 1 so it is never NUL.
STATUS_GLOVE_IN = 0x01
STATUS_SWITCH = 0x02
STATUS_LIGHT = 0x04
STATUS_ALWAYS = 0x80
#: Error codes a glove may append to a data record, before the NUL.
RECORD_ERROR_CODES = frozenset("sg")
#: Error codes of command replies (``e?`` unknown command, ``en`` too many numbers, ``ey`` sync
#: too fast) plus the record codes.
ERROR_CODES = frozenset("?nysg")

RECORD16_SENSORS = 22
TIMECODE_LENGTH = 14
RECORD16_TRAILER = b"\r\n\x00"
RECORD16_LENGTH = TIMECODE_LENGTH + 2 * RECORD16_SENSORS + len(RECORD16_TRAILER)  # 61
#: Largest 16-bit value: only 12 bits are significant.
RECORD16_MAX_VALUE = 0x0FFF
RECORD16_VALUES = struct.Struct(">22H")
#: ``HH:MM:SS:FF:nS``. Digits only, so the timecode can never hold a ``\\n`` or NUL.
TIMECODE_RE = re.compile(rb"[0-9]{2}:[0-9]{2}:[0-9]{2}:[0-9]{2}:[0-9]S")
#: Per-position check of a timecode prefix (``d`` = digit), for partial records at a chunk end.
_TIMECODE_SHAPE = b"dd:dd:dd:dd:dS"


@dataclass(frozen=True, slots=True)
class Layout8:
    """The shape of an 8-bit record under the current glove settings.

    ``n_values`` sensor bytes, then the 5-byte timestamp when ``timestamp`` (``D`` on), then the
    status byte when ``status`` (``U`` on). ``length`` excludes optional error pairs.
    """

    n_values: int
    timestamp: bool = False
    status: bool = False

    @property
    def length(self) -> int:
        return 1 + self.n_values + TIMESTAMP_LENGTH * self.timestamp + self.status + 1


def encode_timestamp(ticks: int) -> bytes:
    """The 5 wire bytes of a 32-bit tick count: a flag byte, then the count LSB first.

    Zero count bytes are replaced by :data:`TIMESTAMP_STAND_IN` and flagged (bits 0..3), and bit 7
    of the flag byte is always set, so no byte is ever NUL.
    """
    if not isinstance(ticks, int) or not 0 <= ticks <= 0xFFFFFFFF:
        raise ProtocolUsageError(f"timestamp ticks {ticks!r} is not a 32-bit unsigned integer")
    raw = ticks.to_bytes(4, "little")
    flags = TIMESTAMP_FLAG_ALWAYS
    out = bytearray(5)
    for i, b in enumerate(raw):
        if b == 0:
            flags |= 1 << i
            out[1 + i] = TIMESTAMP_STAND_IN
        else:
            out[1 + i] = b
    out[0] = flags
    return bytes(out)


def decode_timestamp(data: bytes | bytearray | memoryview) -> int:
    """The tick count of 5 timestamp wire bytes (flag byte first).

    A flagged byte reads as zero whatever stand-in the glove used (Vista's reading; VTI's XOR with
    1 gives the same result for the documented 0x01 stand-in). Bit 7 of the flag byte is ignored:
    the manual says it is set, Vista's author says it never is.
    """
    flags = data[0]
    ticks = 0
    for i in range(4):
        if not flags & (1 << i):
            ticks |= data[1 + i] << (8 * i)
    return ticks


def timecode_prefix_ok(data: bytes | bytearray, start: int, end: int) -> bool:
    """True if ``data[start:end]`` (at most 14 bytes) could begin a timecode."""
    for k in range(end - start):
        c = data[start + k]
        want = _TIMECODE_SHAPE[k]
        if want == 0x64:  # 'd'
            if not 0x30 <= c <= 0x39:
                return False
        elif c != want:
            return False
    return True


def values16_ok(values: tuple[int, ...]) -> bool:
    """True if every 16-bit value fits in 12 bits (0 is allowed: a dead channel reads 0)."""
    return max(values) <= RECORD16_MAX_VALUE


def timecode_index(timecode: str, multiplier: int) -> int:
    """Sub-frame index since midnight of a ``HH:MM:SS:FF:nS`` timecode (30 fps frames of
    ``multiplier`` samples each)."""
    hh, mm, ss, ff, n = timecode[0:2], timecode[3:5], timecode[6:8], timecode[9:11], timecode[12]
    frames = ((int(hh) * 60 + int(mm)) * 60 + int(ss)) * CG3_BASE_FPS + int(ff)
    return frames * multiplier + int(n)
