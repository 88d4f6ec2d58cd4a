"""Real CyberGlove III bytes: every 16-bit capture in ltaquet-cg3/serial_stream decodes record
for record (README.txt there: the file starts with the "1S" echo, 61-byte records)."""

from __future__ import annotations

import re

import pytest

from handeyed.protocol import RECORD16_LENGTH, decode_stream16, scan_stream16

pytestmark = pytest.mark.dataset
TIMECODE = re.compile(r"[0-2][0-9]:[0-5][0-9]:[0-5][0-9]:[0-2][0-9]:[0-2]S")


def _captures(datasets):
    files = sorted(
        p
        for p in (datasets / "ltaquet-cg3" / "serial_stream").glob("*/*")
        if not p.name.endswith("_Log")
    )
    assert len(files) == 60
    return files


def test_every_capture_decodes(datasets):
    damaged = []
    for path in _captures(datasets):
        data = path.read_bytes()
        records, dropped = scan_stream16(data)
        # [NUL left from the record before] "1S" echo, whole records, the last without its NUL
        assert len(records) == (len(data) - 2 + 1) // RECORD16_LENGTH, path.name
        assert 368 <= len(records) <= 370, path.name
        assert [r.seq for r in records] == list(range(len(records)))
        for r in records:
            assert TIMECODE.fullmatch(r.timecode), (path.name, r.timecode)
            assert len(r.sensors) == 22 and min(r.sensors) >= 0 and max(r.sensors) <= 4095
        if dropped:
            damaged.append((path.name, [(d.nbytes, d.reason) for d in dropped]))
        assert decode_stream16(data) == records
    # One capture is cut 7 bytes short inside its last record; nothing else is damaged.
    assert damaged == [
        (
            "Leon_TL_2022_06_23___09_35_54_829558",
            [(54, "truncated record at the end of the capture")],
        )
    ]


def test_static_capture_channels(datasets):
    """Leon_T holds a still hand: word 0 is a dead channel (always 0), the rest are live and
    move by at most a few counts."""
    path = next(p for p in _captures(datasets) if p.parent.name == "Leon_T")
    records = decode_stream16(path.read_bytes())
    assert all(r.sensors[0] == 0 for r in records)
    spans = [max(col) - min(col) for col in zip(*(r.sensors for r in records), strict=True)]
    assert max(spans[1:]) < 50
    assert min(min(r.sensors[1:]) for r in records) > 0
