"""DeviceCodec: every command of protocol notes §3.1–§3.3 and §10.7 parses, encode() round-trips,
and the builders produce the documented bytes."""

from __future__ import annotations

import pytest

from handeyed.errors import ProtocolUsageError
from handeyed.protocol import (
    NEED_DATA,
    Actuate,
    Ascii,
    AsciiPoll,
    BatteryVoltage,
    ClearCts,
    ControlMode,
    DeviceCodec,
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
    encode,
    encode_ack,
    encode_ascii_record,
    encode_control_reply,
    encode_error,
    encode_record8,
    encode_record16,
    encode_reply_query,
    timecode_for,
)
from handeyed.protocol.commands import FLAG_LETTERS, QUERY_LETTERS


def parse_all(data: bytes, byte_at_a_time: bool = False) -> list:
    dev = DeviceCodec()
    out = []
    for chunk in [data[i : i + 1] for i in range(len(data))] if byte_at_a_time else [data]:
        dev.receive_data(chunk)
        while (ev := dev.next_event()) is not NEED_DATA:
            out.append(ev)
    return out


COMMANDS = [
    Poll(), StartStream(), Stop(), Restart(), Reinit(), BatteryVoltage(), ClearCts(),
    *(Query(c) for c in sorted(QUERY_LETTERS)),
    *(SetFlag(c, on) for c in sorted(FLAG_LETTERS) for on in (False, True)),
    SetMask(0x7BBB3F), SetMask(0), SetMask(0xFFFFFF), SetCount(18), SetCount(24),
    SetParameters(b"\x80\x50\x00"), SetPeriod(1152, 1), SetPeriod(0, 0), SetPeriod(57600, 2),
    SetBaud(0x12), WriteEeprom(3, 0), ControlMode("W"), Actuate((0, 1, 2, 255, 128, 7)),
    LevelOne("eu"), LevelOne("dw"), LevelOne("ds"), LevelOne("m\x03"), LevelOne("u\x01"),
    LevelOne("w\xff"), LevelOne("s\x09"), LevelOne("ts"), LevelOne("G"), LevelOne("D"),
    StreamSettings("4010111"), StartStream16(), StopStream16(),
    Ascii("t 1152 1"), Ascii("u 1"), Ascii("l ?"), Ascii("f 0"), Ascii("a 6 0 255 1 128"),
    AsciiPoll(),
]  # fmt: skip


@pytest.mark.parametrize("cmd", COMMANDS, ids=repr)
def test_round_trip(cmd):
    assert parse_all(encode(cmd)) == [cmd]
    assert parse_all(encode(cmd), byte_at_a_time=True) == [cmd]


def test_all_commands_back_to_back():
    data = b"".join(encode(c) for c in COMMANDS)
    assert parse_all(data) == COMMANDS
    assert parse_all(data, byte_at_a_time=True) == COMMANDS


@pytest.mark.parametrize(
    ("data", "expected"),
    [
        (b"^c", [Stop()]),  # Shadow's destructor, ASR's stream stop
        (b"1E4010111\x001S\x00", [StreamSettings("4010111"), StartStream16()]),  # OpenAI
        (b"1eu1S", [LevelOne("eu"), StartStream16()]),  # Shadow, no reply read in between
        (b"\r\n\x00G\r\n", [Poll()]),
        (
            b"l ?\rf 0\rt 1152 1\ru 0\rl 1\r",
            [Ascii("l ?"), Ascii("f 0"), Ascii("t 1152 1"), Ascii("u 0"), Ascii("l 1")],
        ),  # toon
        (b"?i\r?n\r", [Query("i"), Query("n")]),  # FreeVR verbose forms
        (b"u 1\r\ng", [Ascii("u 1"), AsciiPoll()]),
        (b"!!!", [StopStream16()]),
        (b"X", [UnknownCommand(ord("X"))]),
        (b"\xff", [UnknownCommand(0xFF)]),
        (b"N\x00", [UnknownCommand(ord("N"), b"\x00")]),  # count 0 is not a valid N
        (b"1E9999999", [UnknownCommand(ord("E"), b"9999999")]),
        (b"A\x01\x02\x80", [UnknownCommand(ord("A"), b"\x01\x02\x80")]),  # A n (idx amp)*n
        (b"!x", [UnknownCommand(ord("!")), UnknownCommand(ord("x"))]),
    ],
)
def test_tolerated_and_unknown_input(data, expected):
    if expected[-1] == UnknownCommand(ord("x")):
        # 'x' starts an ASCII command: it completes only at CR
        data += b"\r"
        expected = [expected[0], Ascii("x")]
    assert parse_all(data) == expected
    assert parse_all(data, byte_at_a_time=True) == expected


def test_incomplete_arguments_wait():
    dev = DeviceCodec()
    dev.receive_data(b"T\x04\x80")
    assert dev.next_event() is NEED_DATA
    dev.receive_data(b"\x00\x01")
    assert dev.next_event() == SetPeriod(1152, 1)


def test_builders():
    assert encode_reply_query("S", b"\x16") == b"?S\x16\x00"
    assert encode_ack("F") == b"F\x00"
    assert encode_error("?") == b" e?\r\n\x00"
    assert encode_error("n", echo=b"N") == b"Nen\x00"
    assert encode_error("?", ascii=True, echo=b"x 1") == b"x 1 e?\r\n\x00"
    assert encode_control_reply(0x12, crlf=True) == b"\x12\r\n\x00"
    assert encode_control_reply(0x03) == b"\x03\x00"
    assert encode_ascii_record([1, 76, 255]) == b"g   1  76 255\r\n\x00"
    assert (
        encode_record8("S", [1, 2], ticks=0, status=0) == b"S\x01\x02\x8f\x01\x01\x01\x01\x80\x00"
    )
    assert encode_record8("G", [9], errors=("s",)) == b"G\x09es\x00"
    assert len(encode_record16(timecode_for(0.0, 0), [0] * 22)) == 61


@pytest.mark.parametrize(
    ("t_s", "sub", "text"),
    [
        (0.0, 0, "00:00:00:00:0S"),
        (36001.5, 2, "10:00:01:15:2S"),
        (86399.99, 3, "23:59:59:29:3S"),
        (86400.0, 1, "00:00:00:00:1S"),
    ],
)
def test_timecode_for(t_s, sub, text):
    assert timecode_for(t_s, sub) == text


@pytest.mark.parametrize(
    "call",
    [
        lambda: encode_record8("G", [0, 5]),
        lambda: encode_record8("G", [256]),
        lambda: encode_record8("X", [1]),
        lambda: encode_record16("1:2", [0] * 22),
        lambda: encode_record16(timecode_for(0, 0), [4096] + [0] * 21),
        lambda: encode_record16(timecode_for(0, 0), [0] * 18),
        lambda: timecode_for(1.0, 10),
        lambda: SetMask(1 << 24),
        lambda: SetCount(0),
        lambda: SetCount(25),
        lambda: Query("x"),
        lambda: SetFlag("M", True),
        lambda: StreamSettings("5010111"),
        lambda: Ascii("T 1"),
        lambda: Ascii("t 1\r"),
        lambda: SetParameters(b"\x00"),
        lambda: encode_error("q"),
    ],
)
def test_local_misuse_raises(call):
    with pytest.raises(ProtocolUsageError):
        call()
