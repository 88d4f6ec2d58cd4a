"""Bench section ``glove``: codec throughput, pty → driver latency, poll rate and jitter.

All figures run against the emulated glove on a real pty, paced like a 115200-baud line, in this
process (its serving thread shares the GIL with the loop, as under ``handeyed run --emulate``).

* codec records/s: :func:`handeyed.bench.glove_codec.measure_codec` (the codec's own figures);
* latency: the emulator stamps each record with the wall clock right after its last byte is
  written to the pty; the figure is ``RawRecord.t_ns`` minus that stamp, for a 100 Hz ``S``
  stream read by :class:`~handeyed.driver.GloveDriver`, beside a plain blocking pyserial
  ``read_until(NUL)`` loop on the same emulator in the same run (baseline);
* poll rate and jitter: the driver polling at 100 Hz on absolute deadlines (achieved records/s,
  and p99 of how late each ``G`` left after its deadline), beside the naive loop most host drivers
  use (send ``G``, read the reply, ``sleep(period)``) with pyserial (baseline).
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Sequence

from handeyed.bench import Figure, Report, percentile
from handeyed.emulator.glove import EmulatedGlove

RATE_HZ = 100.0
SECONDS = 3.0


def run(report: Report) -> dict[str, Figure]:
    figures: dict[str, Figure] = {}
    try:
        from handeyed.bench.glove_codec import measure_codec
    except ModuleNotFoundError:
        report("glove: codec figures not available in this build")
    else:
        figures.update(measure_codec(report))
    report(f"glove: pty → driver latency, {RATE_HZ:.0f} Hz stream, {SECONDS:.0f} s each")
    driver_lat = asyncio.run(_driver_stream_latency())
    plain_lat = _pyserial_stream_latency()
    figures["pty_to_driver_latency_p50"] = Figure(
        percentile(driver_lat, 50), "us", percentile(plain_lat, 50),
        note=f"{len(driver_lat)} records; baseline: blocking pyserial read_until loop",
    )  # fmt: skip
    figures["pty_to_driver_latency_p99"] = Figure(
        percentile(driver_lat, 99), "us", percentile(plain_lat, 99),
        note="emulator send stamp → RawRecord.t_ns",
    )  # fmt: skip
    report(f"glove: polling at {RATE_HZ:.0f} Hz, {SECONDS:.0f} s each")
    rate, lateness = asyncio.run(_driver_poll())
    naive_rate, naive_jitter = _naive_poll()
    figures["poll_rate_achieved"] = Figure(
        rate, "Hz", naive_rate, target=f"{RATE_HZ:.0f}",
        note="absolute deadlines; baseline: send G, read, sleep(period)",
    )  # fmt: skip
    figures["poll_period_jitter_p99"] = Figure(
        percentile(lateness, 99), "us", naive_jitter, target="<= 1000",
        note="|G send time - its deadline|; baseline: naive loop's |interval - median|",
    )  # fmt: skip
    return figures


def _open_glove(model: str = "cg2-22") -> EmulatedGlove:
    return EmulatedGlove(model, truth_capacity=int(RATE_HZ * SECONDS * 3))


def _latencies_us(
    received: Sequence[tuple[tuple[int, ...], int]], glove: EmulatedGlove
) -> list[float]:
    """Pair received (sensors, t_ns) with the emulator's stream records, in order."""
    sent = [e for e in glove.emitted() if e.kind == "S" and e.sent_ns]
    if not received or not sent:
        return []
    # The first record received is the first one streamed after "S"; match by content from there.
    start = next((i for i, e in enumerate(sent) if e.sensors == received[0][0]), None)
    if start is None:
        return []
    out = []
    for (sensors, t_ns), e in zip(received, sent[start:], strict=False):
        if e.sensors != sensors:
            break  # a record was lost: stop pairing rather than pair wrongly
        out.append((t_ns - e.sent_ns) / 1e3)
    return out


async def _driver_stream_latency() -> list[float]:
    from handeyed.glove import GloveDriver

    with _open_glove() as glove:
        driver = GloveDriver(glove.path, rate_hz=RATE_HZ, mode="stream", digital_filter=False)
        await driver.start()
        received: list[tuple[tuple[int, ...], int]] = []
        records = driver.records()
        try:
            deadline = time.monotonic() + SECONDS
            async for record in records:
                received.append((record.sensors, record.t_ns))
                if time.monotonic() > deadline:
                    break
        finally:
            await driver.close()
            await records.aclose()  # type: ignore[attr-defined]
        return _latencies_us(received, glove)


def _pyserial_stream_latency() -> list[float]:
    import serial

    with _open_glove() as glove, serial.Serial(glove.path, 115200, timeout=1) as ser:
        # Filter off, timestamps on (the driver's stream settings), 100 Hz, then stream.
        w1 = round(115200 / RATE_HZ)
        ser.write(b"F\x00D\x01T" + w1.to_bytes(2, "big") + b"\x00\x01")
        ser.read(6)
        ser.write(b"S")
        received = []
        deadline = time.monotonic() + SECONDS
        while time.monotonic() < deadline:
            record = ser.read_until(b"\x00", 64)
            t_ns = time.time_ns()
            if len(record) == 29:
                received.append((tuple(record[1:23]), t_ns))
        ser.write(b"\x03")
        ser.read_until(b"\x03\x00", 1 << 16)
        return _latencies_us(received, glove)


async def _driver_poll() -> tuple[float, list[float]]:
    from handeyed.glove import GloveDriver

    with _open_glove() as glove:
        driver = GloveDriver(glove.path, rate_hz=RATE_HZ, mode="poll")
        await driver.start()
        records = driver.records()
        n = 0
        try:
            t0 = time.monotonic()
            async for _ in records:
                n += 1
                if time.monotonic() - t0 > SECONDS:
                    break
            elapsed = time.monotonic() - t0
        finally:
            lateness = [abs(x) * 1e6 for x in driver.poll_lateness_s]
            await driver.close()
            await records.aclose()  # type: ignore[attr-defined]
        return n / elapsed, lateness


def _naive_poll() -> tuple[float, float]:
    """The usual host loop: G, read N+2 bytes, sleep one period.

    Returns (records/s, p99 of |interval − median interval| in µs).
    """
    import serial

    period = 1.0 / RATE_HZ
    with _open_glove() as glove, serial.Serial(glove.path, 115200, timeout=1) as ser:
        ser.write(b"F\x00")
        ser.read(2)
        sends: list[float] = []
        t0 = time.monotonic()
        while time.monotonic() - t0 < SECONDS:
            sends.append(time.monotonic())
            ser.write(b"G")
            ser.read(24)
            time.sleep(period)
        elapsed = time.monotonic() - t0
    intervals = [b - a for a, b in zip(sends, sends[1:], strict=False)]
    typical = percentile(intervals, 50)
    # Its jitter around its own (drifted) period: the drift itself shows in the rate.
    return len(sends) / elapsed, percentile([abs(x - typical) * 1e6 for x in intervals], 99)
