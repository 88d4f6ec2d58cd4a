"""The emulated glove answers the §10 checklist as the public host drivers expect.

Everything here talks to the emulator over its real pty with a plain blocking ``serial.Serial``
(pyserial), the way those drivers do: write bytes, read the exact reply.
"""

from __future__ import annotations

import contextlib
import os
import re
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import serial
from serial import Serial

from handeyed.emulator.glove import EmulatedGlove
from handeyed.emulator.motion import MotionGenerator
from handeyed.emulator.subject import Subject
from handeyed.hand import JOINT_NAMES
from handeyed.protocol.frames import RECORD16_LENGTH, TIMECODE_RE, decode_timestamp
from handeyed.protocol.host import scan_stream16


@pytest.fixture(scope="module")
def subject() -> Subject:
    return Subject.default()


def open_glove(model: str, subject: Subject, **kw: Any) -> EmulatedGlove:
    return EmulatedGlove(model, subject, motion=MotionGenerator(subject, 1), **kw)


@contextlib.contextmanager
def session(model: str, subject: Subject, **kw: Any) -> Iterator[tuple[EmulatedGlove, Serial]]:
    """An emulated glove and a blocking pyserial port open on its pty."""
    with open_glove(model, subject, **kw) as glove, Serial(glove.path, 115200, timeout=2) as ser:
        yield glove, ser


@pytest.fixture
def cg2_22(subject: Subject):
    with session("cg2-22", subject) as (glove, ser):
        yield glove, ser


def ask(ser: serial.Serial, data: bytes, n: int) -> bytes:
    ser.write(data)
    return ser.read(n)


def read_to_nul(ser: serial.Serial) -> bytes:
    return ser.read_until(b"\x00", 512)


# (bytes sent, exact reply) for a fresh cg2-22 (protocol notes §3, §10.1–10.4).
CG2_22_TABLE = [
    (b"?G", b"?G\x03\x00"),
    (b"?S", b"?S\x16\x00"),
    (b"?N", b"?N\x16\x00"),
    (b"?K", b"?K\x7f\xff\x7f\x00"),
    (b"?M", b"?M\x7f\xff\x7f\x00"),
    (b"?R", b"?R\x01\x00"),
    (b"?F", b"?F\x01\x00"),
    (b"?J", b"?J\x01\x00"),
    (b"?L", b"?L\x01\x00"),
    (b"?U", b"?U\x00\x00"),
    (b"?D", b"?D\x00\x00"),
    (b"?W", b"?W\x00\x00"),
    # 1280 × 1: 90 Hz, big-endian (100 Hz is more than 22 filtered sensors allow, §5)
    (b"?T", b"?T\x05\x00\x00\x01\x00"),
    (b"?V", b"?V\x02\x0a\x01\x01\x00"),
    # status byte (bit 7, glove in, light), then filter|J|right|valid, then nothing.
    (b"?P", b"?P\x85\xd8\x00\x00"),
    (b"F\x00", b"F\x00"),
    (b"J\x01", b"J\x00"),
    (b"T\x04\x80\x00\x01", b"T\x00"),
    (b"M\x3f\xbb\x7b", b"M\x00"),
    (b"N\x12", b"N\x00"),
    (b"\x03", b"\x03\x00"),
    (b"\x09", b"\x09\x00"),
    (b"\x12", b"\x12\r\n\x00"),  # VTI / YARP expect exactly 18, 13, 10, 0
    (b"X", b" e?\r\n\x00"),  # unknown command
    (b"\r\n", b""),  # CR and LF: "explicitly do nothing"
    (b"^c", b"\x03\x00"),  # Shadow's / ASR's literal stop
]


@pytest.mark.parametrize(("sent", "reply"), CG2_22_TABLE, ids=[repr(s) for s, _ in CG2_22_TABLE])
def test_cg2_22_reply_table(cg2_22, sent: bytes, reply: bytes) -> None:
    _, ser = cg2_22
    ser.timeout = 0.3
    assert ask(ser, sent, len(reply) + 1) == reply  # +1: nothing more follows


def test_info_text_satisfies_bci2000_and_vista(cg2_22) -> None:
    _, ser = cg2_22
    ser.write(b"?i")
    reply = read_to_nul(ser)
    assert reply.startswith(b"?i \r\nCG")  # BCI2000
    assert b"CyberGlove" in reply  # Vista
    assert reply.endswith(b"\x00")


def test_poll_record_and_set_commands_change_later_records(cg2_22) -> None:
    glove, ser = cg2_22
    g = ask(ser, b"G", 24)
    assert len(g) == 24 and g[0:1] == b"G" and g[-1] == 0 and 0 not in g[1:23]
    assert ask(ser, b"U\x01", 2) == b"U\x00"
    g = ask(ser, b"G", 25)
    assert g[-1] == 0 and g[-2] == 0x85  # status: bit 7, glove in, light (Shadow needs it)
    assert ask(ser, b"D\x01", 2) == b"D\x00"
    g = ask(ser, b"G", 30)
    assert len(g) == 30 and g[-1] == 0 and 0 not in g[:-1]
    assert g[23] & 0x80  # timestamp flag byte has bit 7 set
    assert ask(ser, b"W\x01", 2) == b"W\x00"
    assert ask(ser, b"G", 30)[-2] == 0x87  # wrist switch bit
    assert ask(ser, b"U\x00D\x00N\x0a", 6) == b"U\x00D\x00N\x00"
    g = ask(ser, b"G", 12)
    assert len(g) == 12 and g[-1] == 0
    assert ask(ser, b"N\x16M\x3f\xbb\x7b", 4) == b"N\x00M\x00"  # the 18-sensor mask
    assert len(ask(ser, b"G", 20)) == 20
    assert ask(ser, b"?N", 4) == b"?N\x12\x00"
    # The values sent are the ones the emulator recorded with their truth.
    record = ask(ser, b"G", 20)
    assert glove.emitted()[-1].sensors == tuple(record[1:19])


def test_records_carry_the_truth(subject: Subject) -> None:
    with session("cg2-22", subject, paced=False) as (glove, ser):
        record = ask(ser, b"G", 24)
        emitted = glove.emitted()[-1]
        assert tuple(record[1:23]) == emitted.sensors
        assert emitted.angles.shape == (len(JOINT_NAMES),)
        truth = glove.truth_at(emitted.sample_ns)
        assert truth is not None and np.array_equal(truth, emitted.angles)
        assert glove.truth_at(emitted.sample_ns - 1) is None
        assert emitted.sent_ns >= emitted.sample_ns


def test_stream_honours_the_period_on_absolute_deadlines(cg2_22) -> None:
    _, ser = cg2_22
    # 45 Hz (w1 = 2560), filter off, timestamps on: records 2560 ticks apart exactly.
    assert ask(ser, b"F\x00D\x01T\x0a\x00\x00\x01", 6) == b"F\x00D\x00T\x00"
    ser.write(b"S")
    records = [read_to_nul(ser) for _ in range(5)]
    ser.write(b"\x03")
    tail = ser.read_until(b"\x03\x00", 4096)
    assert tail.endswith(b"\x03\x00")
    assert all(len(r) == 29 and r[:1] == b"S" for r in records)
    ticks = [decode_timestamp(r[23:28]) for r in records]
    assert {b - a for a, b in zip(ticks, ticks[1:], strict=False)} == {2560}
    assert all(not r.endswith(b"es\x00") for r in records)


def test_too_short_a_period_appends_es(cg2_22) -> None:
    _, ser = cg2_22
    # 100 Hz with the filter on is more than 22 sensors allow (§5: ~98 Hz): records say "e s".
    assert ask(ser, b"T\x04\x80\x00\x01", 2) == b"T\x00"
    ser.write(b"S")
    records = [read_to_nul(ser) for _ in range(3)]
    ser.write(b"\x03")
    ser.read_until(b"\x03\x00", 4096)
    assert all(len(r) == 26 and r.endswith(b"es\x00") for r in records)


@pytest.mark.parametrize("model", ["cg2-18", "cg2-22", "cg3"])
def test_plain_s_on_a_fresh_glove_streams_without_errors(subject: Subject, model: str) -> None:
    """A host that sends S without setting T gets the power-up period, which the glove keeps
    with its power-up filter on: no record says "e s" (protocol notes §5, §7)."""
    with session(model, subject) as (_, ser):
        ser.write(b"S")
        records = [read_to_nul(ser) for _ in range(5)]
        ser.write(b"\x03")
        ser.read_until(b"\x03\x00", 4096)
    n = 18 if model == "cg2-18" else 22
    assert all(len(r) == n + 2 and r[:1] == b"S" for r in records), records
    assert not any(r.endswith(b"es\x00") for r in records)


def test_stream_ignores_commands_until_stopped(cg2_22) -> None:
    _, ser = cg2_22
    assert ask(ser, b"F\x00T\x0a\x00\x00\x01", 4) == b"F\x00T\x00"
    ser.write(b"S")
    first = read_to_nul(ser)
    ser.write(b"?S?G")  # ignored while streaming (§10.4)
    ser.write(b"\x03")
    tail = ser.read_until(b"\x03\x00", 4096)
    assert first[:1] == b"S"
    assert b"?S" not in tail and tail.endswith(b"\x03\x00")
    assert ask(ser, b"?S", 4) == b"?S\x16\x00"


def test_unplugged_glove_reports_and_marks_records(cg2_22) -> None:
    glove, ser = cg2_22
    glove.unplug()
    assert ask(ser, b"?G", 4) == b"?G\x01\x00"
    g = ask(ser, b"G", 26)
    assert g.endswith(b"eg\x00") and len(g) == 26
    glove.replug()
    assert ask(ser, b"?G", 4) == b"?G\x03\x00"
    assert len(ask(ser, b"G", 24)) == 24


def test_ascii_mode_toon_sequence(subject: Subject) -> None:
    """toon: l ?, f 0, t 1152 1, u 0, l 1 (each echoed within 20 ms), then S, 20-byte records."""
    with session("cg2-18", subject) as (glove, ser):
        for cmd, reply in [
            (b"l ?\r", b"l ? 1\r\n\x00"),
            (b"f 0\r", b"f 0\r\n\x00"),
            (b"t 1152 1\r", b"t 1152 1\r\n\x00"),
            (b"u 0\r", b"u 0\r\n\x00"),
            (b"l 1\r", b"l 1\r\n\x00"),
            (b"t ?\r", b"t ? 1152 1\r\n\x00"),
            (b"x 1\r", b"x 1 e?\r\n\x00"),
        ]:
            assert ask(ser, cmd, len(reply)) == reply
        ser.write(b"S")
        data = ser.read(60)
        start = data.index(b"S")
        records = [data[start + 20 * i : start + 20 * (i + 1)] for i in range(2)]
        assert all(r[:1] == b"S" and r[-1] == 0 and 0 not in r[1:19] for r in records)
        ser.write(b"\x03")
        assert ser.read_until(b"\x03\x00", 4096).endswith(b"\x03\x00")
        assert ask(ser, b"l 0\r", 7) == b"l 0\r\n\x00"


def test_ascii_poll_record(cg2_22) -> None:
    _, ser = cg2_22
    reply = ask(ser, b"g", 1 + 4 * 22 + 3)
    assert re.fullmatch(rb"g( [ 0-9]{3}){22}\r\n\x00", reply)
    values = [int(reply[1 + 4 * i : 5 + 4 * i]) for i in range(22)]
    assert all(1 <= v <= 255 for v in values)


def test_vista_sequence(subject: Subject) -> None:
    """Vista: Ctrl-R, ?i, ?G, ?S, F1, J1, M 3F BB 7B, N 18, U1, D0, T 0 0, then S to NUL."""
    with session("cg2-22", subject) as (glove, ser):
        ser.write(b"\x12")
        assert read_to_nul(ser)[:1] == b"\x12"
        ser.write(b"?i")
        assert b"CyberGlove" in read_to_nul(ser)
        assert ask(ser, b"?G", 4)[2] == 3
        assert ask(ser, b"?S", 4)[2] == 22
        for cmd in (b"F\x01", b"J\x01", b"M\x3f\xbb\x7b", b"N\x12", b"U\x01", b"D\x00",
                    b"T\x00\x00\x00\x00"):  # fmt: skip
            assert ask(ser, cmd, 2) == cmd[:1] + b"\x00"
        ser.write(b"S")
        records = [read_to_nul(ser) for _ in range(3)]
        ser.write(b"\x03")
        ser.read_until(b"\x03\x00", 8192)
        # S, 18 values, status, NUL; "as fast as possible" is never "too fast".
        assert all(len(r) == 21 and r[:1] == b"S" and r[-2] & 0x84 == 0x84 for r in records)


def test_cg3_openai_sequence(subject: Subject) -> None:
    """OpenAI: 1E4010111\\0 then 1S\\0; after the echoes, back-to-back 61-byte records."""
    with session("cg3", subject) as (glove, ser):
        ser.timeout = 1.0
        assert ser.read(1) == b""  # silent until spoken to
        ser.write(b"1E4010111\x00")
        assert ser.read(10) == b"1E4010111\x00"
        ser.write(b"1S\x00")
        assert ser.read(2) == b"1S"
        data = ser.read(RECORD16_LENGTH * 4)
        ser.write(b"\x03")
        ser.read_until(b"\x03\x00", 8192)
        assert glove.settings.multiplier == 4
    for i in range(4):
        rec = data[i * RECORD16_LENGTH : (i + 1) * RECORD16_LENGTH]
        assert re.match(rb"..:..:..:..:.S", rec)  # OpenAI's regex at offset 0
        assert rec.endswith(b"\r\n\x00") and b"\n" not in rec[:14]
        values = np.frombuffer(rec[14:58], dtype=">u2")
        assert values.max() <= 4094
    subframes = [int(chr(data[i * RECORD16_LENGTH + 12])) for i in range(4)]
    assert subframes == [(subframes[0] + i) % 4 for i in range(4)]


def test_cg3_puppet_level_one_echoes(subject: Subject) -> None:
    with session("cg3", subject) as (glove, ser):
        for cmd in (b"1m\x03", b"1dw", b"1eu", b"1u\x01", b"1ds"):
            assert ask(ser, cmd, len(cmd) + 1) == cmd + b"\x00"
        assert glove.settings.multiplier == 3
        assert ask(ser, b"?N", 4) == b"?N\x16\x00"  # CG II commands still accepted (puppet)
        ser.write(b"1S")
        assert ser.read(2) == b"1S"
        ser.read(RECORD16_LENGTH)
        ser.write(b"!!!")  # the 16-bit stream's own stop
        assert ser.read_until(b"\x03\x00", 8192).endswith(b"\x03\x00")


def test_cg2_rejects_level_one(cg2_22) -> None:
    _, ser = cg2_22
    ser.timeout = 0.3
    assert ask(ser, b"1eu", 7) == b" e?\r\n\x00"


def test_link_survives_disconnect_and_reconnect(subject: Subject, tmp_path: Path) -> None:
    link = tmp_path / "glove"
    with open_glove("cg2-22", subject, link=link, paced=False) as glove:
        assert os.path.realpath(link) == glove.path
        with serial.Serial(str(link), 115200, timeout=1) as ser:
            assert ask(ser, b"?S", 4) == b"?S\x16\x00"
            glove.disconnect()
            assert not link.exists()
            with pytest.raises(serial.SerialException):
                ser.write(b"?S")
                ser.read(4)
        glove.reconnect()
        assert os.path.realpath(link) == glove.path
        with serial.Serial(str(link), 115200, timeout=1) as ser:
            assert ask(ser, b"?S", 4) == b"?S\x16\x00"


def test_a_disconnect_under_the_serving_select_does_not_kill_the_glove(
    subject: Subject, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # disconnect() may close the pty between the glove thread's choice of fds and its select()
    # (EBADF): the glove must look again, not die (a soak hit it after 870 s of faults). The
    # race is made certain: the first select on the pty finds it already closed.
    import handeyed.emulator.glove as emulated

    link = tmp_path / "glove"
    real_select = emulated.select.select
    raced = threading.Event()

    def select_after_a_disconnect(fds, w, x, timeout):  # type: ignore[no-untyped-def]
        if not raced.is_set() and len(fds) == 2:
            raced.set()
            glove.disconnect()  # the port's fd is closed: the select below gets EBADF
        return real_select(fds, w, x, timeout)

    monkeypatch.setattr(emulated.select, "select", select_after_a_disconnect)
    with open_glove("cg2-22", subject, link=link, paced=False) as glove:
        assert raced.wait(5)
        glove.reconnect()
        with serial.Serial(str(link), 115200, timeout=1) as ser:
            assert ask(ser, b"?S", 4) == b"?S\x16\x00"
        assert glove._thread.is_alive()


def test_hooks_inject_drop_and_stall(cg2_22) -> None:
    glove, ser = cg2_22
    glove.inject(b"\xff\xfe")
    assert ser.read(2) == b"\xff\xfe"
    glove.drop_next_bytes(3)
    assert ask(ser, b"?S", 1) == b"\x00"  # "?S\x16" lost on the line
    assert ask(ser, b"?G", 4) == b"?G\x03\x00"
    glove.stall(0.3)
    ser.timeout = 0.15
    assert ask(ser, b"?S", 4) == b""  # a stalled glove hears nothing
    time.sleep(0.2)
    ser.timeout = 1
    assert ask(ser, b"?S", 4) == b"?S\x16\x00"


def test_cg3_stream_looks_like_the_real_captures(subject: Subject, datasets: Path) -> None:
    captures = sorted((datasets / "ltaquet-cg3" / "serial_stream" / "Leon_TL").glob("Leon_TL_*"))
    assert captures
    real = captures[0].read_bytes()
    assert real.startswith(b"1S")
    real_records = scan_stream16(real)[0]
    with session("cg3", subject, paced=False) as (glove, ser):
        ser.write(b"1S")
        ours = ser.read(2 + RECORD16_LENGTH * 40)
        ser.write(b"\x03")
        ser.read_until(b"\x03\x00", 65536)
    assert ours.startswith(b"1S")
    our_records = scan_stream16(ours)[0]
    assert len(our_records) == 40
    # Same framing: 61-byte records back to back right after the echo, same timecode shape.
    for data in (real[2:], ours[2:]):
        assert TIMECODE_RE.match(data[:14]) and data[58:61] == b"\r\n\x00"
        assert TIMECODE_RE.match(data[61:75])
    # Same clock: 30 fps frames 00..29 and sub-frames 0..2 at the default 90 Hz.
    for records in (real_records, our_records):
        codes = [r.timecode or "" for r in records]
        assert {int(tc[9:11]) for tc in codes} <= set(range(30))
        assert {int(tc[12]) for tc in codes} <= {0, 1, 2}
    # Same value scale: 12-bit counts in the same few-hundred-to-a-few-thousand band.
    real_v = np.array([r.sensors for r in real_records])
    our_v = np.array([r.sensors for r in our_records])
    assert our_v.max() <= 4094 and our_v.min() >= 1
    assert 0.5 < np.median(our_v) / np.median(real_v) < 2.0


def test_pacing_never_beats_the_line_or_the_sampler(cg2_22) -> None:
    """A poll's reply leaves no sooner than sampling (§5) plus 24 bytes at 115200 baud allow."""
    glove, ser = cg2_22
    byte_ns = 10 * 1e9 / 115200
    for flag, per_sensor_ns in ((b"\x01", 375_600), (b"\x00", 250_000)):
        assert ask(ser, b"F" + flag, 2) == b"F\x00"
        for _ in range(3):
            assert len(ask(ser, b"G", 24)) == 24
            e = glove.emitted()[-1]
            assert e.sent_ns - e.sample_ns >= 22 * per_sensor_ns + 24 * byte_ns - 1e4
