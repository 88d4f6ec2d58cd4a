"""Codec throughput figures for the ``glove`` bench section (a helper, not a section itself).

:func:`measure_codec` times :class:`~handeyed.protocol.HostCodec` on synthetic 8-bit ``S`` streams
(22 sensors, timestamp and status on) and CG III 16-bit streams, fed in 4 KiB chunks as a serial
read loop would, beside a minimal hand-written decoder over the same buffer (``bytes.split(b"\\0")``
for 8-bit, fixed 61-byte strides for 16-bit). The
baseline does no validation, no resynchronisation and no ``seq``/``t_ns`` bookkeeping, so the ratio
is the price of those.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Callable

import numpy as np

from handeyed.bench import Figure, Report
from handeyed.protocol import (
    NEED_DATA,
    HostCodec,
    Reply,
    SetFlag,
    StartStream,
    encode_record8,
    encode_record16,
    timecode_for,
)
from handeyed.records import RawRecord

_RECORDS = 20_000
_CHUNK = 4096
_REPEATS = 3


def _stream8(rng: np.random.Generator) -> bytes:
    values = rng.integers(1, 256, size=(_RECORDS, 22))
    return b"".join(
        encode_record8("S", row.tolist(), ticks=(1152 * i) & 0xFFFFFFFF, status=0x07)
        for i, row in enumerate(values)
    )


def _stream16(rng: np.random.Generator) -> bytes:
    values = rng.integers(0, 4096, size=(_RECORDS, 22))
    return b"".join(
        encode_record16(timecode_for(i / 90.0, i % 3), row.tolist()) for i, row in enumerate(values)
    )


def _codec8() -> HostCodec:
    codec = HostCodec(22)
    codec.send(SetFlag("D", True))
    codec.send(SetFlag("U", True))
    codec.receive_data(b"D\x00U\x00", 0)
    while isinstance(codec.next_event(), Reply):
        pass
    codec.send(StartStream())
    return codec


def _decode_with_codec(codec: HostCodec, data: bytes) -> int:
    n = 0
    for i in range(0, len(data), _CHUNK):
        codec.receive_data(data[i : i + _CHUNK], i)
        while (ev := codec.next_event()) is not NEED_DATA:
            if isinstance(ev, RawRecord):
                n += 1
    return n


def _baseline8(data: bytes) -> int:
    """Minimal hand-written 8-bit decoder: split on NUL, keep pieces of the right shape."""
    n = 0
    for piece in data.split(b"\x00"):
        if len(piece) == 29 and piece[0] == 0x53:
            _values = tuple(piece[1:23])
            _ticks = int.from_bytes(piece[24:28], "little")
            _status = piece[28]
            n += 1
    return n


_RECORD16 = struct.Struct(">14s22H3s")


def _baseline16(data: bytes) -> int:
    """Minimal hand-written 16-bit decoder: fixed 61-byte strides (OpenAI's driver's way).

    ``split(b"\\r\\n\\0")`` is no baseline here: 12-bit values can contain those bytes.
    """
    n = 0
    for _fields in _RECORD16.iter_unpack(data):
        n += 1
    return n


def _best_rate(run: Callable[[], int]) -> float:
    best = float("inf")
    for _ in range(_REPEATS):
        t0 = time.perf_counter()
        n = run()
        dt = time.perf_counter() - t0
        if n != _RECORDS:
            raise RuntimeError(f"codec bench decoded {n} of {_RECORDS} records")
        best = min(best, dt)
    return _RECORDS / best


def measure_codec(report: Report) -> dict[str, Figure]:
    """Records per second parsed by HostCodec, 8-bit and 16-bit, with the split-loop baseline."""
    rng = np.random.default_rng(1)
    data8 = _stream8(rng)
    data16 = _stream16(rng)
    report(f"codec: {_RECORDS} records per stream, {_CHUNK}-byte chunks, best of {_REPEATS}")
    codec8 = _best_rate(lambda: _decode_with_codec(_codec8(), data8))
    base8 = _best_rate(lambda: _baseline8(data8))
    codec16 = _best_rate(
        lambda: _decode_with_codec(HostCodec(22, high_res=True, streaming=True), data16)
    )
    base16 = _best_rate(lambda: _baseline16(data16))
    return {
        "codec_8bit_records_per_s": Figure(
            codec8,
            "records/s",
            baseline=base8,
            note="S stream, 22 sensors, D and U on; baseline: bytes.split(b'\\0') loop",
        ),
        "codec_16bit_records_per_s": Figure(
            codec16,
            "records/s",
            baseline=base16,
            note="CG III 61-byte records; baseline: fixed-stride struct.iter_unpack loop",
        ),
    }
