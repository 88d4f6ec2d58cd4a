"""Hypothesis: arbitrary bytes never make the host codec raise or emit undocumented events, and a
valid record after arbitrary junk is recovered."""

from __future__ import annotations

import dataclasses

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from handeyed.protocol import (
    NEED_DATA,
    DeviceCodec,
    ErrorReply,
    FrameDropped,
    HostCodec,
    Poll,
    Query,
    Reply,
    SetFlag,
    StartStream,
    StartStream16,
    Stop,
    encode_record8,
    encode_record16,
    timecode_for,
)
from handeyed.records import RawRecord

FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
EVENT_TYPES = (Reply, ErrorReply, FrameDropped, RawRecord)


def codec_in(state: str) -> HostCodec:
    codec = HostCodec(18 if state.endswith("18") else 22)
    if state.startswith("poll"):
        for cmd in (Poll(), Query("S"), SetFlag("U", True), Poll(), Query("K")):
            codec.send(cmd)
    elif state.startswith("stream8"):
        codec.send(StartStream())
    else:
        codec.send(StartStream16())
    return codec


def feed(codec: HostCodec, chunks: list[bytes]) -> list:
    events = []
    for i, chunk in enumerate(chunks):
        codec.receive_data(chunk, i)
        while (ev := codec.next_event()) is not NEED_DATA:
            events.append(ev)
    return events


@FUZZ
@given(
    state=st.sampled_from(["poll22", "poll18", "stream8", "stream8_18", "stream16"]),
    chunks=st.lists(st.binary(max_size=80), max_size=12),
    stop=st.booleans(),
)
def test_arbitrary_bytes_yield_only_documented_events(state, chunks, stop):
    codec = codec_in(state)
    events = feed(codec, chunks[: len(chunks) // 2])
    if stop:
        codec.send(Stop())
    events += feed(codec, chunks[len(chunks) // 2 :])
    assert all(isinstance(ev, EVENT_TYPES) for ev in events)
    assert codec.dropped_bytes == sum(e.nbytes for e in events if isinstance(e, FrameDropped))
    total = sum(map(len, chunks))
    assert codec.dropped_bytes + codec.buffered <= total
    seqs = [e.seq for e in events if isinstance(e, RawRecord)]
    assert seqs == sorted(set(seqs))  # strictly increasing


# 'e' (0x65) is excluded from the values: "... e s NUL" after junk is genuinely ambiguous with a
# record carrying an error pair, which the decoder may prefer (documented in HostCodec).
values8 = st.lists(st.integers(1, 255).filter(lambda v: v != 0x65), min_size=22, max_size=22)


@FUZZ
@given(
    junk=st.binary(max_size=120),
    values=values8,
    ticks=st.integers(0, 2**32 - 1),
    cut=st.integers(0, 200),
)
def test_record_after_junk_is_recovered_8bit(junk, values, ticks, cut):
    codec = HostCodec(22)
    codec.send(SetFlag("D", True))
    codec.receive_data(b"D\x00", 0)
    assert codec.next_event() == Reply(SetFlag("D", True), b"")
    codec.send(StartStream())
    record = encode_record8("S", values, ticks=ticks)
    data = junk + record + record  # the second copy follows a NUL: always aligned
    events = feed(codec, [data[:cut], data[cut:]])
    records = [e for e in events if isinstance(e, RawRecord)]
    assert records, events
    last = records[-1]
    assert (last.sensors, last.device_ticks) == (tuple(values), ticks)
    assert codec.buffered == 0


values16 = st.lists(st.integers(0, 4095), min_size=22, max_size=22)


@FUZZ
@given(
    junk=st.binary(max_size=150),
    values=values16,
    t=st.floats(0, 86399),
    sub=st.integers(0, 3),
    cut=st.integers(0, 300),
)
def test_record_after_junk_is_recovered_16bit(junk, values, t, sub, cut):
    codec = HostCodec(22, high_res=True, streaming=True)
    tc = timecode_for(t, sub)
    data = junk + encode_record16(tc, values)
    events = feed(codec, [data[:cut], data[cut:]])
    records = [e for e in events if isinstance(e, RawRecord)]
    assert records and dataclasses.replace(records[-1], seq=0, t_ns=0) == RawRecord(
        0, 0, tuple(values), timecode=tc
    )


@FUZZ
@given(data=st.binary(max_size=300))
def test_device_codec_never_raises(data):
    dev = DeviceCodec()
    dev.receive_data(data)
    n = 0
    while dev.next_event() is not NEED_DATA:
        n += 1
    assert n <= len(data)
    assert dev.buffered <= 64 + 9  # only an unfinished ASCII line or arguments can wait
