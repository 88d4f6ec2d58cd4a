"""HostCodec: raw frame vectors decoded whole, split in two at every position and byte by byte,
with leading and trailing junk; resynchronisation cases; seq and t_ns accounting."""

from __future__ import annotations

import dataclasses

import pytest

from handeyed.errors import ProtocolUsageError
from handeyed.protocol import (
    NEED_DATA,
    Ascii,
    AsciiPoll,
    BatteryVoltage,
    ErrorReply,
    FrameDropped,
    HostCodec,
    LevelOne,
    Poll,
    Query,
    Reinit,
    Reply,
    Restart,
    SetCount,
    SetFlag,
    SetMask,
    SetPeriod,
    StartStream,
    StartStream16,
    Stop,
    StopStream16,
    StreamSettings,
    encode_record8,
    encode_record16,
)
from handeyed.records import RawRecord

V22 = tuple(range(1, 23))
V18 = tuple(range(100, 118))
REC_G = b"G" + bytes(V22) + b"\x00"  # literal bytes, independent of the device builders
REC_S = b"S" + bytes(V22) + b"\x00"
V16 = (0, 4095, 1, 2048, *range(1000, 1018))
TC = "10:03:21:18:2S"
REC16 = TC.encode() + b"".join(v.to_bytes(2, "big") for v in V16) + b"\r\n\x00"


def rec(sensors, seq=0, **kw) -> RawRecord:
    return RawRecord(seq=seq, t_ns=0, sensors=tuple(sensors), **kw)


def drain(codec: HostCodec) -> list:
    out = []
    while (ev := codec.next_event()) is not NEED_DATA:
        out.append(ev)
    return out


def norm(events: list) -> list:
    """t_ns depends on chunking and reasons are prose: compare everything else."""
    out = []
    for ev in events:
        if isinstance(ev, RawRecord):
            out.append(dataclasses.replace(ev, t_ns=0))
        elif isinstance(ev, FrameDropped):
            out.append(("dropped", ev.nbytes, ev.command))
        else:
            out.append(ev)
    return out


def make(setup: str) -> HostCodec:
    """A codec in a named state, with the setting acks already fed."""
    n = 18 if setup.endswith("18") else 22
    codec = HostCodec(n)
    if "DU" in setup:
        codec.send(SetFlag("D", True))
        codec.send(SetFlag("U", True))
        codec.receive_data(b"D\x00U\x00", 1)
        assert norm(drain(codec)) == [
            Reply(SetFlag("D", True), b""),
            Reply(SetFlag("U", True), b""),
        ]
    return codec


DU_REC = encode_record8("G", V22, ticks=0x01_00_FF_00, status=0x05)
# By hand: flag byte 0x80 | bit0 (byte0 = 0) | bit2 (byte2 = 0); stand-ins 0x01; status 0x85.
assert b"G" + bytes(V22) + b"\x85\x01\xff\x01\x01\x85\x00" == DU_REC

# (id, setup, commands sent, glove bytes, expected events)
VECTORS = [
    ("poll22", "22", [Poll()], REC_G, [rec(V22)]),
    ("poll18", "18", [Poll()], b"G" + bytes(V18) + b"\x00", [rec(V18)]),
    (
        "poll_ts_status",
        "DU",
        [Poll()],
        DU_REC,
        [rec(V22, device_ticks=0x0100FF00, status=0x85)],
    ),
    (
        "poll_errors",
        "22",
        [Poll()],
        b"G" + bytes(V22) + b"eseg" + b"\x00",
        [rec(V22, errors=("s", "g"))],
    ),
    ("query_S", "22", [Query("S")], b"?S\x16\x00", [Reply(Query("S"), b"\x16")]),
    ("query_U_zero", "22", [Query("U")], b"?U\x00\x00", [Reply(Query("U"), b"\x00")]),
    ("query_K", "22", [Query("K")], b"?K\x7f\xff\x7f\x00", [Reply(Query("K"), b"\x7f\xff\x7f")]),
    (
        "query_T",
        "22",
        [Query("T")],
        b"?T\x04\x80\x00\x01\x00",
        [Reply(Query("T"), b"\x04\x80\x00\x01")],
    ),
    (
        "query_i",
        "22",
        [Query("i")],
        b"?i \r\nCG right CyberGlove II\r\n\x00",
        [Reply(Query("i"), b" \r\nCG right CyberGlove II\r\n")],
    ),
    (
        "acks",
        "22",
        [SetFlag("F", True), SetMask(0x7BBB3F), SetPeriod(1152, 1)],
        b"F\x00M\x00T\x00",
        [
            Reply(SetFlag("F", True), b""),
            Reply(SetMask(0x7BBB3F), b""),
            Reply(SetPeriod(1152, 1), b""),
        ],
    ),
    ("stop", "22", [Stop()], b"\x03\x00", [Reply(Stop(), b"")]),
    ("restart_cg2", "22", [Restart()], b"\x12\r\n\x00", [Reply(Restart(), b"")]),
    ("restart_cg3", "22", [Restart()], b"\x12\x00", [Reply(Restart(), b"")]),
    ("reinit", "22", [Reinit()], b"\x09\x00", [Reply(Reinit(), b"")]),
    ("unknown", "22", [Query("Q")], b" e?\r\n\x00", [ErrorReply(Query("Q"), "?")]),
    ("binary_error", "22", [SetCount(24)], b"Nen\x00", [ErrorReply(SetCount(24), "n")]),
    ("level1_echo", "22", [LevelOne("eu")], b"1eu\x00", [Reply(LevelOne("eu"), b"")]),
    ("level1_bare", "22", [LevelOne("m\x03")], b"\x00", [Reply(LevelOne("m\x03"), b"")]),
    (
        "settings16",
        "22",
        [StreamSettings("4010111")],
        b"\x00",
        [Reply(StreamSettings("4010111"), b"")],
    ),
    (
        "ascii",
        "22",
        [Ascii("t 1152 1")],
        b"t 1152 1\r\n\x00",
        [Reply(Ascii("t 1152 1"), b"t 1152 1\r\n")],
    ),
    (
        "ascii_poll",
        "22",
        [AsciiPoll()],
        b"g" + "".join(f" {v:3d}" for v in V22).encode() + b"\r\n\x00",
        [rec(V22)],
    ),
    (
        "voltage",
        "22",
        [BatteryVoltage()],
        b"V7445Volts\r\n\x00",
        [Reply(BatteryVoltage(), b"7445Volts\r\n")],
    ),
    (
        "stream8",
        "22",
        [StartStream(), Stop()],
        REC_S * 3 + b"\x03\x00",
        [rec(V22, 0), rec(V22, 1), rec(V22, 2), Reply(Stop(), b"")],
    ),
    (
        "stream8_ts_status",
        "DU",
        [StartStream(), Stop()],
        (b"S" + DU_REC[1:]) * 2 + b"\x03\x00",
        [
            rec(V22, 0, device_ticks=0x0100FF00, status=0x85),
            rec(V22, 1, device_ticks=0x0100FF00, status=0x85),
            Reply(Stop(), b""),
        ],
    ),
    (
        "stream16",
        "22",
        [StartStream16(), Stop()],
        b"1S" + REC16 * 2 + b"\x03\x00",
        [
            Reply(StartStream16(), b""),
            rec(V16, 0, timecode=TC),
            rec(V16, 1, timecode=TC),
            Reply(Stop(), b""),
        ],
    ),
]

# Resynchronisation cases: (id, setup, commands, bytes, expected).
JUNK = b"\xff\xfe\x47\x10"  # contains a 'G' head byte, no NUL
RESYNC = [
    ("junk_before_poll", "22", [Poll()], JUNK + REC_G, [("dropped", 4, None), rec(V22)]),
    (
        "junk_inside_stream",
        "22",
        [StartStream()],
        REC_S[:10] + b"\x99" * 20 + REC_S[10:] + REC_S,
        # 44 bytes discarded = round(44/24) = 2 records' worth: the damaged one shows as a gap
        [("dropped", 44, None), rec(V22, 2)],
    ),
    (
        "truncated_glued",
        "22",
        [StartStream()],
        REC_S + REC_S[:15] + REC_S + REC_S,
        [rec(V22, 0), ("dropped", 15, None), rec(V22, 2), rec(V22, 3)],
    ),
    (
        "truncated_with_nul",
        "22",
        [StartStream()],
        REC_S[:15] + b"\x00" + REC_S,
        [("dropped", 16, None), rec(V22, 1)],
    ),
    (
        "zero_value",
        "22",
        [Poll(), Poll()],
        b"G" + bytes((5, 0)) + bytes(V22[2:]) + b"\x00" + REC_G,
        [("dropped", 24, Poll()), rec(V22, 1)],
    ),
    (
        "stray_nul",
        "22",
        [Query("S"), Poll()],
        b"?S\x16\x00\x00" + REC_G,
        [
            Reply(Query("S"), b"\x16"),
            ("dropped", 1, None),
            rec(V22),
        ],
    ),
    (
        "stream16_junk",
        "22",
        [StartStream16()],
        b"1S" + b"12:3" + REC16 + REC16[:40] + REC16,
        [
            Reply(StartStream16(), b""),
            ("dropped", 4, None),
            rec(V16, 0, timecode=TC),
            ("dropped", 40, None),
            rec(V16, 2, timecode=TC),
        ],
    ),
    (
        "stream16_value_too_big",
        "22",
        [StartStream16()],
        b"1S" + REC16[:14] + b"\x10\x00" + REC16[16:] + REC16,
        [Reply(StartStream16(), b""), ("dropped", 61, None), rec(V16, 1, timecode=TC)],
    ),
    (
        "stop_after_in_flight",
        "22",
        [StartStream(), Stop(), Query("S")],
        REC_S + REC_S[:5] + b"\x03\x00?S\x16\x00",
        [rec(V22, 0), ("dropped", 5, None), Reply(Stop(), b""), Reply(Query("S"), b"\x16")],
    ),
]


def _chunkings(data: bytes):
    yield "whole", [data]
    for i in range(1, len(data)):
        yield f"split{i}", [data[:i], data[i:]]
    yield "bytes", [data[i : i + 1] for i in range(len(data))]


def _run(setup, commands, chunks) -> tuple[HostCodec, list]:
    codec = make(setup)
    for cmd in commands:
        codec.send(cmd)
    events = []
    for t, chunk in enumerate(chunks):
        codec.receive_data(chunk, 1000 + t)
        events += drain(codec)
    return codec, events


@pytest.mark.parametrize(
    ("setup", "commands", "data", "expected"),
    [v[1:] for v in VECTORS + RESYNC],
    ids=[v[0] for v in VECTORS + RESYNC],
)
def test_vectors_every_chunking(setup, commands, data, expected):
    for name, chunks in _chunkings(data):
        _, events = _run(setup, commands, chunks)
        assert norm(events) == expected, name


@pytest.mark.parametrize(
    ("setup", "commands", "data", "expected"), [v[1:] for v in VECTORS], ids=[v[0] for v in VECTORS]
)
def test_vectors_with_leading_and_trailing_junk(setup, commands, data, expected):
    _, events = _run(setup, commands, [b"\xfe\xfd" + data])
    assert norm(events) == [("dropped", 2, None), *expected]
    codec, events = _run(setup, commands, [data + b"\xfe\xfd\xfc"])
    got = norm(events)
    assert got[: len(expected)] == expected
    # the junk is reported (unsolicited) or, inside a running stream, still held
    assert all(e[0] == "dropped" for e in got[len(expected) :])
    assert sum(e[1] for e in got[len(expected) :]) + codec.buffered == 3


def test_t_ns_is_the_chunk_that_completed_the_record():
    codec = HostCodec()
    codec.send(StartStream())
    codec.receive_data(REC_S + REC_S[:10], 111)
    codec.receive_data(REC_S[10:], 222)
    a, b = drain(codec)
    assert (a.t_ns, b.t_ns) == (111, 222)


def test_counters_and_lost_poll_counts_in_seq():
    codec = HostCodec()
    codec.send(Poll())
    codec.send(Poll())
    codec.send(Poll())
    codec.receive_data(REC_G, 1)
    assert drain(codec)[0].seq == 0
    assert codec.abandon_oldest() == Poll()  # the second reply never came
    codec.receive_data(b"\x01\x02" + REC_G, 2)
    events = drain(codec)
    assert norm(events) == [("dropped", 2, None), rec(V22, 2)]
    assert (codec.records, codec.dropped_bytes, codec.resyncs) == (2, 2, 1)


def test_settings_shape_record_length():
    codec = HostCodec(22)
    codec.send(SetMask(0x7BBB3F))  # the 18-sensor mask on a 22-sensor glove
    codec.send(SetCount(10))
    codec.send(Poll())
    codec.receive_data(b"M\x00N\x00G" + bytes(range(1, 11)) + b"\x00", 1)
    assert norm(drain(codec))[-1] == rec(range(1, 11))
    codec.send(Query("N"))
    codec.send(Poll())
    codec.receive_data(b"?N\x05\x00G" + bytes(range(1, 6)) + b"\x00", 1)
    assert norm(drain(codec))[-1] == rec(range(1, 6), seq=1)
    codec.send(Restart())  # restores power-up defaults: all 22 sensors
    codec.send(Poll())
    codec.receive_data(b"\x12\r\n\x00" + REC_G, 1)
    assert norm(drain(codec))[-1] == rec(V22, seq=2)
    codec.send(Ascii("u 1"))
    codec.send(Poll())
    codec.receive_data(b"u 1\r\n\x00G" + bytes(V22) + b"\x87\x00", 1)
    assert norm(drain(codec))[-1] == rec(V22, seq=3, status=0x87)


def test_stop_stream16_ends_the_stream_at_the_first_non_record():
    codec = HostCodec()
    codec.send(StartStream16())
    codec.send(StopStream16())
    codec.send(Query("S"))
    codec.receive_data(b"1S" + REC16 + b"?S\x16\x00", 1)
    assert norm(drain(codec)) == [
        Reply(StartStream16(), b""),
        rec(V16, timecode=TC),
        Reply(StopStream16(), b""),
        Reply(Query("S"), b"\x16"),
    ]


def test_already_streaming_glove():
    codec = HostCodec(high_res=True, streaming=True)
    codec.receive_data(REC16[30:] + REC16, 5)
    assert norm(drain(codec)) == [("dropped", 31, None), rec(V16, 1, timecode=TC)]


def test_local_misuse_raises():
    codec = HostCodec()
    codec.send(StartStream())
    with pytest.raises(ProtocolUsageError):
        codec.send(Query("S"))  # the glove ignores commands while it streams
    with pytest.raises(ProtocolUsageError):
        codec.send(StopStream16())
    codec.send(Stop())
    codec.send(Query("S"))
    with pytest.raises(ProtocolUsageError):
        HostCodec(20)


def test_record16_builder_matches_literal():
    assert encode_record16(TC, V16) == REC16


# --- the codec owns seq ---------------------------------------------------------------------------


def _timestamped_stream(codec: HostCodec, period_ticks: int) -> None:
    """Acknowledge D 1 and a T period, then start the 8-bit stream."""
    codec.send(SetFlag("D", True))
    codec.send(SetPeriod(period_ticks, 1))
    codec.send(StartStream())
    codec.receive_data(b"D\x00T\x00", 1)
    assert [type(e) for e in drain(codec)] == [Reply, Reply]


def test_stream_seq_follows_the_device_clock_across_line_loss():
    codec = HostCodec(22)
    _timestamped_stream(codec, 1152)
    ticks = [0, 1152, 2304, 5 * 1152, 6 * 1152]  # records 3 and 4 never arrive
    for k, t in enumerate(ticks):
        codec.receive_data(encode_record8("S", V22, ticks=t), 10 + k)
    records = [e for e in drain(codec) if isinstance(e, RawRecord)]
    assert [r.seq for r in records] == [0, 1, 2, 5, 6]
    assert codec.lost_records == 2


def test_stream_seq_from_ticks_ignores_the_damage_estimate():
    codec = HostCodec(22)
    _timestamped_stream(codec, 1152)
    codec.receive_data(encode_record8("S", V22, ticks=0), 1)
    # a record's worth of junk, then the record right after it on the glove's clock
    codec.receive_data(b"\xff" * 29 + encode_record8("S", V22, ticks=1152), 2)
    events = drain(codec)
    assert [e.seq for e in events if isinstance(e, RawRecord)] == [0, 1]
    assert codec.lost_records == 0 and codec.resyncs == 1


def test_tick_counter_wrap_is_one_period():
    codec = HostCodec(22)
    _timestamped_stream(codec, 1152)
    codec.receive_data(encode_record8("S", V22, ticks=(1 << 32) - 1000), 1)
    codec.receive_data(encode_record8("S", V22, ticks=152), 2)
    assert [e.seq for e in drain(codec) if isinstance(e, RawRecord)] == [0, 1]


def test_stream16_seq_follows_timecodes_and_a_repeat_is_no_loss():
    codec = HostCodec(22, high_res=True)
    codec.send(StreamSettings("3010111"))  # ×3 multiplier, USB divider 1: 90 Hz
    codec.send(StartStream16())
    codec.receive_data(b"1E3010111\x00" + b"1S", 1)
    frames = ["10:03:21:18:0S", "10:03:21:18:1S", "10:03:21:18:1S", "10:03:21:19:1S"]
    for k, tc in enumerate(frames):
        codec.receive_data(encode_record16(tc, V16), 2 + k)
    records = [e for e in drain(codec) if isinstance(e, RawRecord)]
    # the repeat takes the next seq; 18:1 -> 19:1 is three samples, two of them lost
    assert [r.seq for r in records] == [0, 1, 2, 5]
    assert codec.lost_records == 2


def test_stream16_without_known_rates_counts_one_per_record():
    codec = HostCodec(22, high_res=True, streaming=True)
    for k, tc in enumerate(["10:03:21:18:0S", "10:03:22:00:0S"]):
        codec.receive_data(encode_record16(tc, V16), k)
    assert [e.seq for e in drain(codec) if isinstance(e, RawRecord)] == [0, 1]


def test_reset_keeps_seq_and_numbers_the_first_record_from_elapsed_time():
    codec = HostCodec(22)
    codec.period_ns = 10_000_000  # 100 Hz polls
    codec.send(Poll())
    codec.receive_data(REC_G, 1_000_000_000)
    assert drain(codec)[0].seq == 0
    codec.send(Poll())  # in flight when the port goes away
    codec.receive_data(REC_G[:5], 1_005_000_000)
    codec.reset()
    assert codec.pending == () and codec.buffered == 0
    codec.send(Poll())
    codec.receive_data(REC_G, 1_500_000_000)  # 0.5 s later: 50 periods
    assert drain(codec)[0].seq == 50
    assert codec.lost_records == 49 and codec.records == 2
    # and the next one follows it by counting again
    codec.send(Poll())
    codec.receive_data(REC_G, 1_510_000_000)
    assert drain(codec)[0].seq == 51


def test_reset_forgets_settings_learnt_from_the_glove():
    codec = HostCodec(22)
    codec.send(SetCount(5))
    codec.receive_data(b"N\x00", 1)
    drain(codec)
    codec.reset()
    codec.send(Poll())
    codec.receive_data(REC_G, 2)  # a reopened glove sends all 22 again
    assert norm(drain(codec)) == [rec(V22)]


def test_stale_input_after_reset_is_not_counted_as_damage():
    codec = HostCodec(22)
    codec.reset(stale_input=True)
    codec.send(Stop())
    # the tail of a stream an earlier host left running, then the stop's echo
    codec.receive_data(REC_S[7:] + REC_S + b"\x03\x00", 1)
    events = drain(codec)
    assert isinstance(events[-1], Reply) and events[-1].command == Stop()
    assert codec.resyncs == 0 and codec.dropped_bytes == 0 and codec.stale_bytes > 0
    codec.send(Poll())
    codec.receive_data(b"\xff" + REC_G, 2)  # after the first reply, junk counts again
    drain(codec)
    assert codec.resyncs == 1 and codec.dropped_bytes == 1


def test_the_resync_scan_learns_nothing_from_a_reply_it_discards():
    """Scanning junk for a frame start may try a reply; what that reply would teach the codec
    (here: N = 5 values per record) must not stick when the bytes are discarded."""
    codec = HostCodec(22)
    codec.send(Query("N"))
    codec.receive_data(b"?X" + b"?N\x05\x00", 1)
    drain(codec)
    assert codec.layout.n_values == 22
    codec.send(Poll())
    codec.receive_data(REC_G, 2)
    assert norm(drain(codec)) == [rec(V22)]


def test_an_implausible_jump_of_the_device_clock_is_not_a_million_lost_records():
    codec = HostCodec(22)
    codec.period_ns = 10_000_000
    _timestamped_stream(codec, 1152)
    seqs = []
    for k in range(8):
        ticks = 1000 + k * 1152
        if k == 3:
            ticks ^= 1 << 30  # a flipped bit: 8-bit records carry no checksum
        codec.receive_data(encode_record8("S", V22, ticks=ticks), 1 + k * 10_000_000)
        seqs += [e.seq for e in drain(codec) if isinstance(e, RawRecord)]
    assert seqs == list(range(8)) and codec.lost_records == 0
