"""The glove side of the CyberGlove protocol, without I/O: what an emulator needs.

:class:`DeviceCodec` turns host bytes into the command values of :mod:`.commands` (the inverse of
:func:`~handeyed.protocol.commands.encode`); the ``encode_*`` builders produce the glove's replies
and records byte-exactly as protocol notes §2–§4 and the §10 checklist describe them.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

from handeyed.errors import ProtocolUsageError
from handeyed.protocol.commands import (
    FLAG_LETTERS,
    QUERY_LETTERS,
    REINIT_BYTE,
    RESTART_BYTE,
    STOP_BYTE,
    Actuate,
    Ascii,
    AsciiPoll,
    BatteryVoltage,
    ClearCts,
    Command,
    ControlMode,
    LevelOne,
    Poll,
    Query,
    Reinit,
    Restart,
    SetBaud,
    SetCount,
    SetFlag,
    SetMask,
    SetParameters,
    SetPeriod,
    StartStream,
    StartStream16,
    Stop,
    StopStream16,
    StreamSettings,
    UnknownCommand,
    WriteEeprom,
)
from handeyed.protocol.events import NEED_DATA, _NeedData
from handeyed.protocol.frames import (
    ERROR_CODES,
    RECORD16_MAX_VALUE,
    RECORD16_SENSORS,
    RECORD16_TRAILER,
    RECORD16_VALUES,
    RECORD_ERROR_CODES,
    TIMECODE_RE,
    encode_timestamp,
)

#: ASCII command lines longer than this without a CR are rejected as unknown.
_MAX_ASCII = 64
_FIXED_ARGS: dict[int, int] = {
    ord("M"): 3,
    ord("P"): 3,
    ord("T"): 4,
    ord("N"): 1,
    ord("B"): 1,
    ord("E"): 2,
    **{ord(c): 1 for c in FLAG_LETTERS},
}
_SIMPLE: dict[int, Command] = {
    ord("G"): Poll(),
    ord("S"): StartStream(),
    ord("V"): BatteryVoltage(),
    ord("z"): ClearCts(),
    ord("g"): AsciiPoll(),
    STOP_BYTE: Stop(),
    RESTART_BYTE: Restart(),
    REINIT_BYTE: Reinit(),
}
#: Level-one letters with one argument byte: binary (m u w s) or a letter (e d t).
_LEVEL_ONE_ARG = frozenset(b"muwsedt")


class DeviceCodec:
    """Host bytes in, commands out: ``receive_data(b"?S")`` then ``next_event()`` → ``Query("S")``.

    Binary commands wait for their argument bytes (``M`` 3, ``T`` 4, ``P`` 3, ``N`` 1, ``E`` 2,
    set flags 1, ``A`` 0xFF + 6 or n + n pairs). ``?`` + letter gives :class:`Query`; ``1`` +
    letter the CG III level-one commands (``1E`` + 7 digits, ``1m``/``1u``/``1w``/``1s`` + byte,
    ``1e``/``1d``/``1t`` + letter, ``1S``, and bare letters); lower-case letters start an ASCII
    command ended by CR (``t 1152 1\\r``), except ``g`` (:class:`AsciiPoll`) and ``z``.
    CR, LF and stray NULs between commands are ignored; the two characters ``^c`` are read as
    :class:`Stop` (Shadow and ASR send them), ``!!!`` as :class:`StopStream16`.
    Anything else yields :class:`UnknownCommand` (with the argument bytes when a known command
    had invalid arguments, e.g. ``N`` 0); remote bytes never raise.

    ``n_values`` is the number of values per record, needed only to size ``C A`` (hardware
    calibration: N offsets then N gains); the emulator updates it when ``N`` or ``M`` change.
    """

    def __init__(self, n_values: int = 22) -> None:
        self.n_values = n_values
        self._buf = bytearray()

    def receive_data(self, data: bytes) -> None:
        """Buffer bytes written by the host."""
        self._buf += data

    @property
    def buffered(self) -> int:
        """Bytes received and not yet parsed into commands."""
        return len(self._buf)

    def next_event(self) -> Command | UnknownCommand | _NeedData:
        """The next complete command, or :data:`NEED_DATA`."""
        buf = self._buf
        while buf and buf[0] in (0x00, 0x0A, 0x0D):
            del buf[0]  # "explicitly do nothing" for CR/LF; hosts leave stray NULs
        if not buf:
            return NEED_DATA
        result = self._parse(buf)
        if result is None:
            return NEED_DATA
        used, cmd = result
        del buf[:used]
        return cmd

    # --- parsing -------------------------------------------------------------------------------

    def _parse(self, buf: bytearray) -> tuple[int, Command | UnknownCommand] | None:
        """(bytes used, command) for the command at the start of ``buf``; None = need data."""
        b = buf[0]
        if b in _SIMPLE:
            return 1, _SIMPLE[b]
        if b in _FIXED_ARGS:
            n = _FIXED_ARGS[b]
            if len(buf) < 1 + n:
                return None
            return 1 + n, _binary(b, bytes(buf[1 : 1 + n]))
        if b == ord("?"):
            if len(buf) < 2:
                return None
            letter = chr(buf[1])
            if letter in QUERY_LETTERS:
                return 2, Query(letter)
            return 2, UnknownCommand(buf[1], b"?")
        if b == ord("1"):
            return self._parse_level_one(buf)
        if b == ord("^"):
            if len(buf) < 2:
                return None
            x = chr(buf[1])
            if x == "c":
                return 2, Stop()
            if x.isascii() and x.isalpha():
                return 2, ControlMode(x)
            return 1, UnknownCommand(b)
        if b == ord("!"):
            if not b"!!!".startswith(bytes(buf[:3])):
                return 1, UnknownCommand(b)
            return (3, StopStream16()) if len(buf) >= 3 else None
        if b == ord("A"):
            return self._parse_actuate(buf)
        if b == ord("C"):
            return self._parse_calibration(buf)
        if ord("a") <= b <= ord("z"):
            return self._parse_ascii(buf)
        return 1, UnknownCommand(b)

    def _parse_level_one(self, buf: bytearray) -> tuple[int, Command | UnknownCommand] | None:
        if len(buf) < 2:
            return None
        x = buf[1]
        if x == ord("S"):
            return 2, StartStream16()
        if x == ord("E"):
            if len(buf) < 9:
                return None
            digits = bytes(buf[2:9]).decode("latin-1")
            try:
                return 9, StreamSettings(digits)
            except ProtocolUsageError:
                return 9, UnknownCommand(x, bytes(buf[2:9]))
        if x in _LEVEL_ONE_ARG:
            if len(buf) < 3:
                return None
            return 3, LevelOne(bytes(buf[1:3]).decode("latin-1"))
        if chr(x).isascii() and chr(x).isalpha():
            return 2, LevelOne(chr(x))
        return 2, UnknownCommand(x, b"1")

    def _parse_actuate(self, buf: bytearray) -> tuple[int, Command | UnknownCommand] | None:
        if len(buf) < 2:
            return None
        n = buf[1]
        if n == 0xFF:
            if len(buf) < 8:
                return None
            a = tuple(buf[2:8])
            return 8, Actuate((a[0], a[1], a[2], a[3], a[4], a[5]))
        # A n (idx amp)×n: the other actuators keep their amplitude, which only the emulator
        # knows; report the bytes so it can apply them.
        size = 2 + 2 * n
        if len(buf) < size:
            return None
        return size, UnknownCommand(ord("A"), bytes(buf[1:size]))

    def _parse_calibration(self, buf: bytearray) -> tuple[int, Command | UnknownCommand] | None:
        if len(buf) < 2:
            return None
        sub = buf[1]
        size = 2 + (2 * self.n_values if sub == ord("A") else 2)
        if sub not in b"AOG":
            return 2, UnknownCommand(ord("C"), bytes(buf[1:2]))
        if len(buf) < size:
            return None
        # Pot calibration writes hardware state; the emulator only acknowledges it.
        return size, UnknownCommand(ord("C"), bytes(buf[1:size]))

    def _parse_ascii(self, buf: bytearray) -> tuple[int, Command | UnknownCommand] | None:
        end = -1
        for i, c in enumerate(buf[:_MAX_ASCII]):
            if c in (0x0D, 0x0A, 0x00):
                end = i
                break
        if end < 0:
            if len(buf) >= _MAX_ASCII:
                return 1, UnknownCommand(buf[0])
            return None
        try:
            text = bytes(buf[:end]).decode("ascii").rstrip()
            return end + 1, Ascii(text)
        except (UnicodeDecodeError, ProtocolUsageError):
            return end + 1, UnknownCommand(buf[0], bytes(buf[1:end]))


def _binary(b: int, args: bytes) -> Command | UnknownCommand:
    letter = chr(b)
    if letter in FLAG_LETTERS:
        return SetFlag(letter, args[0] != 0)
    try:
        if letter == "M":
            return SetMask(int.from_bytes(args, "little"))
        if letter == "P":
            return SetParameters(args)
        if letter == "T":
            return SetPeriod(int.from_bytes(args[:2], "big"), int.from_bytes(args[2:], "big"))
        if letter == "N":
            return SetCount(args[0])
        if letter == "B":
            return SetBaud(args[0])
        if letter == "E":
            return WriteEeprom(args[0], args[1])
    except ProtocolUsageError:
        pass  # e.g. N 0: the glove rejects it
    return UnknownCommand(b, args)


# --- reply and record builders -----------------------------------------------------------------


def _letter_byte(letter: str, what: str) -> bytes:
    if not isinstance(letter, str) or len(letter) != 1 or not letter.isascii():
        raise ProtocolUsageError(f"{what}: invalid letter {letter!r}")
    return letter.encode("ascii")


def encode_reply_query(letter: str, payload: bytes) -> bytes:
    """``?``, letter, payload, NUL: the reply to a query (payload bytes as the glove sends them)."""
    return b"?" + _letter_byte(letter, "encode_reply_query") + bytes(payload) + b"\x00"


def encode_ack(letter: str) -> bytes:
    """``X``, NUL: the reply to a binary set command (arguments are not echoed)."""
    return _letter_byte(letter, "encode_ack") + b"\x00"


def encode_control_reply(byte: int, *, crlf: bool = False) -> bytes:
    """The echo of a control byte then NUL (Ctrl-C ``03 00``); ``crlf`` puts CR LF before the
    NUL, as CG I/II do after Ctrl-R (``12 0D 0A 00``)."""
    if byte not in (STOP_BYTE, REINIT_BYTE, RESTART_BYTE):
        raise ProtocolUsageError(f"encode_control_reply: {byte!r} is not 0x03, 0x09 or 0x12")
    return bytes((byte,)) + (b"\r\n" if crlf else b"") + b"\x00"


def encode_error(code: str, ascii: bool = False, *, echo: bytes = b"") -> bytes:
    """An error reply for code ``code`` (``"?"``, ``"n"``, ``"y"``, ``"s"``, ``"g"``).

    Without ``echo``: the documented unknown-command reply `` e?\\r\\n\\0``. With ``echo`` (the
    command's echo): binary form ``echo e code \\0``; ASCII form (``ascii=True``)
    ``echo ' ' e code \\r\\n \\0``.
    """
    if code not in ERROR_CODES:
        raise ProtocolUsageError(f"encode_error: unknown code {code!r}")
    c = code.encode("ascii")
    if echo and not ascii:
        return bytes(echo) + b"e" + c + b"\x00"
    return bytes(echo) + b" e" + c + b"\r\n\x00"


def encode_text_reply(echo: bytes, text: str | bytes) -> bytes:
    """Echo, text, NUL: ``?i`` information, ASCII command replies, ``V`` voltage …"""
    body = text.encode("latin-1") if isinstance(text, str) else bytes(text)
    if 0 in body:
        raise ProtocolUsageError("encode_text_reply: the text must not contain NUL")
    return bytes(echo) + body + b"\x00"


def encode_record8(
    head: str,
    values: Sequence[int] | Iterable[int],
    *,
    ticks: int | None = None,
    status: int | None = None,
    errors: Sequence[str] = (),
) -> bytes:
    """An 8-bit record: head (``"G"``/``"S"``), values 1..255, timestamp, status, ``e`` pairs, NUL.

    ``ticks`` (32-bit, 1/115200 s) adds the 5-byte timestamp with the zero stand-in rules;
    ``status`` (bit 7 is forced on so it is never NUL) adds the status byte; ``errors`` adds
    ``e s`` / ``e g`` pairs.
    """
    if head not in ("G", "S"):
        raise ProtocolUsageError(f"encode_record8: head must be 'G' or 'S', got {head!r}")
    vals = bytes(_checked(values, 1, 255, "encode_record8"))
    out = bytearray(head.encode("ascii"))
    out += vals
    if ticks is not None:
        out += encode_timestamp(ticks)
    if status is not None:
        if not isinstance(status, int) or not 0 <= status <= 255:
            raise ProtocolUsageError(f"encode_record8: status {status!r} is not a byte")
        out.append(status | 0x80)
    for code in errors:
        if code not in RECORD_ERROR_CODES:
            raise ProtocolUsageError(f"encode_record8: record error {code!r} is not 's' or 'g'")
        out += b"e" + code.encode("ascii")
    out.append(0)
    return bytes(out)


def encode_record16(timecode: str, values: Sequence[int] | Iterable[int]) -> bytes:
    """A 61-byte CG III record: timecode (``HH:MM:SS:FF:nS``), 22 values 0..4095, ``\\r\\n\\0``."""
    tc = timecode.encode("ascii") if timecode.isascii() else b""
    if not TIMECODE_RE.fullmatch(tc):
        raise ProtocolUsageError(f"encode_record16: bad timecode {timecode!r} (HH:MM:SS:FF:nS)")
    vals = _checked(values, 0, RECORD16_MAX_VALUE, "encode_record16")
    if len(vals) != RECORD16_SENSORS:
        raise ProtocolUsageError(f"encode_record16: need 22 values, got {len(vals)}")
    return tc + RECORD16_VALUES.pack(*vals) + RECORD16_TRAILER


def encode_ascii_record(values: Sequence[int] | Iterable[int]) -> bytes:
    """An ASCII record: ``g`` + ``" %3d"`` per value + ``\\r\\n\\0`` (values 1..255)."""
    vals = _checked(values, 1, 255, "encode_ascii_record")
    return b"g" + "".join(f" {v:3d}" for v in vals).encode("ascii") + b"\r\n\x00"


def timecode_for(t_s: float, subframe: int) -> str:
    """The CG III timecode ``HH:MM:SS:FF:nS`` of time of day ``t_s`` (seconds, wraps at 24 h).

    FF is the 30 fps base frame 00..29 (what the real captures show), ``subframe`` the index
    within it (0..9, one digit). Only digits and ``:`` are used, so no ``\\n`` can appear.
    """
    if not isinstance(subframe, int) or not 0 <= subframe <= 9:
        raise ProtocolUsageError(f"timecode_for: subframe {subframe!r} is not 0..9")
    if t_s != t_s or t_s in (float("inf"), float("-inf")):
        raise ProtocolUsageError(f"timecode_for: time {t_s!r} is not finite")
    frames = int(t_s * 30) % (86400 * 30)  # whole 1/30 s frames since midnight
    seconds, ff = divmod(frames, 30)
    hh, rem = divmod(seconds, 3600)
    mm, ss = divmod(rem, 60)
    return f"{hh:02d}:{mm:02d}:{ss:02d}:{ff:02d}:{subframe}S"


def _checked(values: Sequence[int] | Iterable[int], lo: int, hi: int, what: str) -> list[int]:
    out = [int(v) for v in values]
    if not out:
        raise ProtocolUsageError(f"{what}: no values")
    bad = [v for v in out if not lo <= v <= hi]
    if bad:
        raise ProtocolUsageError(f"{what}: values must be {lo}..{hi}, got {bad[:5]}")
    return out
