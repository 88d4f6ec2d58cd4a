"""Host → glove commands as small frozen values, and :func:`encode` to put them on the wire.

One dataclass per command kind (protocol notes §3). Constructing a command validates its
arguments, so an invalid command can never be encoded: bad letters, a mask wider than 24 bits or
a count out of range raise :class:`~handeyed.errors.ProtocolUsageError` (our fault, not the
glove's). The device side (:mod:`handeyed.protocol.device`) parses the same values back out of
bytes, so ``DeviceCodec`` round-trips everything :func:`encode` produces.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TypeAlias

from handeyed.errors import ProtocolUsageError

STOP_BYTE = 0x03  # Ctrl-C
REINIT_BYTE = 0x09  # Ctrl-I
RESTART_BYTE = 0x12  # Ctrl-R

#: Letters accepted after ``?`` (§3.2). Upper case is binary; the lower-case ones are the
#: verbose/ASCII forms and the CG III text queries.
QUERY_LETTERS = frozenset("GSNKMPRTFJLUDWVBQCAIEYZcpvirbgmnulz")
#: Query letters whose payload is not 1 byte: ``?K ?M ?P`` 3 bytes, ``?T ?V`` 4 bytes. ``?C``
#: (offsets then gains) is 2 × N bytes and depends on the sensor count, see the host codec.
QUERY_PAYLOAD_LENGTH: dict[str, int] = {"K": 3, "M": 3, "P": 3, "T": 4, "V": 4}
#: Queries whose payload is text read up to the terminating NUL instead of by length: the
#: verbose/ASCII forms (lower case, except the CG II CTS count ``?z``) and the CG III file name
#: ``?A`` and SD card info ``?I``.
QUERY_TEXT_LETTERS = frozenset("cpvirbgmnulAI")

#: Binary on/off set commands that take a single 0/1 byte (§3.1).
FLAG_LETTERS = frozenset("FJLWUDQZY")
#: Level-one letters (CG III, §3.3) that take one binary argument byte (``1m``\\x03, ``1u``\\x01).
LEVEL_ONE_BYTE_ARG = frozenset("muws")
#: Level-one letters that take one ASCII destination letter (``1eu``, ``1dw``, ``1ts``).
LEVEL_ONE_DEST_ARG = frozenset("edt")
LEVEL_ONE_DESTINATIONS = frozenset("uws")


def _check_letter(letter: str, allowed: frozenset[str], what: str) -> None:
    if not isinstance(letter, str) or len(letter) != 1 or letter not in allowed:
        raise ProtocolUsageError(
            f"{what}: invalid letter {letter!r} (allowed: {' '.join(sorted(allowed))})"
        )


def _check_byte(value: int, what: str, lo: int = 0, hi: int = 255) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or not lo <= value <= hi:
        raise ProtocolUsageError(f"{what}: {value!r} is not an integer in {lo}..{hi}")


# --- main level (binary) -----------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Poll:
    """``G``: one 8-bit record (reply: a :class:`~handeyed.records.RawRecord` with head ``G``)."""


@dataclass(frozen=True, slots=True)
class StartStream:
    """``S``: start the 8-bit stream; records follow at the sample period until :class:`Stop`."""


@dataclass(frozen=True, slots=True)
class Stop:
    """Ctrl-C (0x03): stop any stream; the glove replies ``0x03 0x00``."""


@dataclass(frozen=True, slots=True)
class Restart:
    """Ctrl-R (0x12): restart the firmware; reply ``0x12 \\r \\n \\0`` (CG II) or ``0x12 \\0``."""


@dataclass(frozen=True, slots=True)
class Reinit:
    """Ctrl-I (0x09): reload the glove info and pot values from EEPROM; reply ``0x09 0x00``."""


@dataclass(frozen=True, slots=True)
class Query:
    """``?`` + letter; the reply payload length depends on the letter (§3.2)."""

    letter: str

    def __post_init__(self) -> None:
        _check_letter(self.letter, QUERY_LETTERS, "Query")


@dataclass(frozen=True, slots=True)
class SetFlag:
    """``X`` + 0/1 for the on/off settings F J L W U D Q Z Y (§3.1)."""

    letter: str
    on: bool

    def __post_init__(self) -> None:
        _check_letter(self.letter, FLAG_LETTERS, "SetFlag")
        if not isinstance(self.on, bool):
            raise ProtocolUsageError(
                f"SetFlag({self.letter!r}): on must be a bool, got {self.on!r}"
            )


@dataclass(frozen=True, slots=True)
class SetMask:
    """``M`` b0 b1 b2: the software sensor mask (24 bits, sent LSB first, §6)."""

    mask: int

    def __post_init__(self) -> None:
        _check_byte(self.mask, "SetMask mask", 0, 0xFFFFFF)


@dataclass(frozen=True, slots=True)
class SetCount:
    """``N`` n: send only the first ``n`` enabled sensors (1..24)."""

    n: int

    def __post_init__(self) -> None:
        _check_byte(self.n, "SetCount n", 1, 24)


@dataclass(frozen=True, slots=True)
class SetParameters:
    """``P`` b0 b1 b2: all parameter flags at once (§7); ``flags`` is exactly 3 bytes."""

    flags: bytes

    def __post_init__(self) -> None:
        if not isinstance(self.flags, bytes) or len(self.flags) != 3:
            raise ProtocolUsageError(f"SetParameters: flags must be 3 bytes, got {self.flags!r}")


@dataclass(frozen=True, slots=True)
class SetPeriod:
    """``T`` w1 w2 (big-endian uint16 each): sample period w1 × w2 / 115200 s (§5)."""

    w1: int
    w2: int

    def __post_init__(self) -> None:
        _check_byte(self.w1, "SetPeriod w1", 0, 0xFFFF)
        _check_byte(self.w2, "SetPeriod w2", 0, 0xFFFF)


@dataclass(frozen=True, slots=True)
class SetBaud:
    """``B`` code: the baud divisor byte (§1; the bit layout is disputed, sent as given)."""

    code: int

    def __post_init__(self) -> None:
        _check_byte(self.code, "SetBaud code")


@dataclass(frozen=True, slots=True)
class BatteryVoltage:
    """CG III ``V``: battery voltage; reply ``V`` + ASCII millivolts + ``Volts\\r\\n`` (+ NUL)."""


@dataclass(frozen=True, slots=True)
class ClearCts:
    """CG II ``z``: clear the CTS count; reply ``z``,``\\0``."""


@dataclass(frozen=True, slots=True)
class ControlMode:
    """``^`` x: CG III control mode (only ``^W`` is documented). ``^c`` is decoded as Stop."""

    letter: str

    def __post_init__(self) -> None:
        if not isinstance(self.letter, str) or len(self.letter) != 1 or not self.letter.isalpha():
            raise ProtocolUsageError(f"ControlMode: invalid letter {self.letter!r}")


@dataclass(frozen=True, slots=True)
class WriteEeprom:
    """``E`` addr data: write one EEPROM byte (emulators must not act on it destructively)."""

    address: int
    data: int

    def __post_init__(self) -> None:
        _check_byte(self.address, "WriteEeprom address")
        _check_byte(self.data, "WriteEeprom data")


@dataclass(frozen=True, slots=True)
class Actuate:
    """CyberTouch ``A`` 0xFF a0..a5: set all six vibrotactile amplitudes (0..255)."""

    amplitudes: tuple[int, int, int, int, int, int]

    def __post_init__(self) -> None:
        if not isinstance(self.amplitudes, tuple) or len(self.amplitudes) != 6:
            raise ProtocolUsageError(f"Actuate: need 6 amplitudes, got {self.amplitudes!r}")
        for a in self.amplitudes:
            _check_byte(a, "Actuate amplitude")


# --- CG III level one --------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class LevelOne:
    """``1`` + text: a CG III level-one command, e.g. ``LevelOne("eu")`` → ``1eu``.

    The text is sent as Latin-1 bytes, so one-byte binary arguments (``1m\\x03``) are written
    as ``LevelOne("m\\x03")``. ``1E`` and ``1S`` have their own classes.
    """

    text: str

    def __post_init__(self) -> None:
        if not isinstance(self.text, str) or not self.text:
            raise ProtocolUsageError(f"LevelOne: empty or non-text command {self.text!r}")
        try:
            self.text.encode("latin-1")
        except UnicodeEncodeError as err:
            raise ProtocolUsageError(f"LevelOne: {self.text!r} is not one byte per char") from err
        if self.text[0] in "ES":
            raise ProtocolUsageError(
                f"LevelOne: use StreamSettings / StartStream16 for {('1' + self.text)!r}"
            )


@dataclass(frozen=True, slots=True)
class StreamSettings:
    """``1E`` + 7 ASCII digits FM ES EU EW SD UD WD (§3.3), e.g. ``"4010111"``."""

    digits: str

    def __post_init__(self) -> None:
        d = self.digits
        ok = (
            isinstance(d, str)
            and len(d) == 7
            and d.isascii()
            and d.isdigit()
            and "1" <= d[0] <= "4"
            and all(c in "01" for c in d[1:4])
            and all("1" <= c <= "9" for c in d[4:])
        )
        if not ok:
            raise ProtocolUsageError(
                f"StreamSettings: {d!r} is not FM(1-4) ES EU EW(0/1) SD UD WD(1-9)"
            )


@dataclass(frozen=True, slots=True)
class StartStream16:
    """``1S``: start the CG III 16-bit time-coded stream (echo ``1S``, then 61-byte records)."""


@dataclass(frozen=True, slots=True)
class StopStream16:
    """``!!!``: the alternative stop of the 16-bit stream (Ctrl-C, :class:`Stop`, also works)."""


# --- ASCII (CG I/II) ---------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Ascii:
    """A lower-case ASCII command ended by CR, e.g. ``Ascii("t 1152 1")`` → ``t 1152 1\\r``."""

    text: str

    def __post_init__(self) -> None:
        t = self.text
        if (
            not isinstance(t, str)
            or not t
            or not t.isascii()
            or not t[0].islower()
            or any(c in "\r\n\0" for c in t)
        ):
            raise ProtocolUsageError(
                f"Ascii: {t!r} must be ASCII text starting with a lower-case letter,"
                " without CR/LF/NUL"
            )

    @property
    def letter(self) -> str:
        return self.text[0]

    @property
    def args(self) -> tuple[str, ...]:
        return tuple(self.text[1:].split())


@dataclass(frozen=True, slots=True)
class AsciiPoll:
    """``g``: one ASCII record (``g`` + ``" %3d"`` × N + ``\\r\\n\\0``)."""


# --- device side only --------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class UnknownCommand:
    """A byte the device side does not understand (the glove answers `` e?\\r\\n\\0``).

    ``args`` holds the bytes read with it when a known command letter had arguments the codec
    could not represent (``N`` 0, ``1E`` with bad digits, ``A`` n pairs, ``C`` pot calibration);
    the emulator may acknowledge or reject those.
    """

    byte: int
    args: bytes = b""


Command: TypeAlias = (
    Poll
    | StartStream
    | Stop
    | Restart
    | Reinit
    | Query
    | SetFlag
    | SetMask
    | SetCount
    | SetParameters
    | SetPeriod
    | SetBaud
    | BatteryVoltage
    | ClearCts
    | ControlMode
    | WriteEeprom
    | Actuate
    | LevelOne
    | StreamSettings
    | StartStream16
    | StopStream16
    | Ascii
    | AsciiPoll
)


def encode(cmd: Command) -> bytes:
    """The bytes the host writes for ``cmd``."""
    match cmd:
        case Poll():
            return b"G"
        case StartStream():
            return b"S"
        case Stop():
            return bytes((STOP_BYTE,))
        case Restart():
            return bytes((RESTART_BYTE,))
        case Reinit():
            return bytes((REINIT_BYTE,))
        case Query(letter=letter):
            return b"?" + letter.encode("ascii")
        case SetFlag(letter=letter, on=on):
            return letter.encode("ascii") + (b"\x01" if on else b"\x00")
        case SetMask(mask=mask):
            return b"M" + mask.to_bytes(3, "little")
        case SetCount(n=n):
            return b"N" + bytes((n,))
        case SetParameters(flags=flags):
            return b"P" + flags
        case SetPeriod(w1=w1, w2=w2):
            return b"T" + w1.to_bytes(2, "big") + w2.to_bytes(2, "big")
        case SetBaud(code=code):
            return b"B" + bytes((code,))
        case BatteryVoltage():
            return b"V"
        case ClearCts():
            return b"z"
        case ControlMode(letter=letter):
            return b"^" + letter.encode("ascii")
        case WriteEeprom(address=address, data=data):
            return b"E" + bytes((address, data))
        case Actuate(amplitudes=amps):
            return b"A\xff" + bytes(amps)
        case LevelOne(text=text):
            return b"1" + text.encode("latin-1")
        case StreamSettings(digits=digits):
            return b"1E" + digits.encode("ascii")
        case StartStream16():
            return b"1S"
        case StopStream16():
            return b"!!!"
        case Ascii(text=text):
            return text.encode("ascii") + b"\r"
        case AsciiPoll():
            return b"g"
    raise ProtocolUsageError(f"cannot encode {cmd!r}: not a glove command")
