"""The driver on the virtual port and a virtual-time loop: deadlines, timeouts, faults, seq.

The emulated glove runs in-process (:class:`~handeyed.emulator.virtual.VirtualGlove`) and the
loop's clock only moves when every task waits, jumping to the next timer. So every assertion here
is exact (no sleeps, no tolerance), and the same on an idle machine and on a loaded one. Expected
values are derived in the comments from the documented rules and the line's timing:

* 22 sensors at 100 Hz: the driver turns the glove's filter off (filtered it tops out near
  97 Hz), so a ``G`` is answered 22 × 0.25 ms of sampling plus 24 bytes at 115200 baud after it
  is received: 7.583 ms; a poll leaves ``TIMER_LEAD_S`` (0.5 ms) before its deadline.

``HANDEYED_VIRTUAL_REPEAT=N`` runs every test N times (the load test uses it).
"""

from __future__ import annotations

import asyncio
import math
import os
import random
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Any

import pytest

from handeyed.clock import VIRTUAL_EPOCH_NS, run_virtual
from handeyed.emulator.motion import MotionGenerator
from handeyed.emulator.subject import Subject
from handeyed.emulator.virtual import VirtualGlove
from handeyed.errors import DeviceTimeout, DeviceUnsupported
from handeyed.glove import Backoff, GloveDriver
from handeyed.glove.driver import QUEUE_LIMIT
from handeyed.glove.poll_schedule import TIMER_LEAD_S
from handeyed.glove.virtual_port import VirtualPort
from handeyed.gloves import BAUD, SAMPLE_NS_PER_SENSOR
from handeyed.records import LinkState, RawRecord

SUBJECT = Subject.default()
REPEAT = int(os.environ.get("HANDEYED_VIRTUAL_REPEAT", "1"))
#: One byte on the line, s.
BYTE_S = 10 / BAUD
#: A 22-sensor ``G`` reply (24 bytes), unfiltered: sampling, then the bytes.
REPLY_S = 22 * SAMPLE_NS_PER_SENSOR * 1e-9 + 24 * BYTE_S



def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    """Every test that takes ``_round`` runs REPEAT times."""
    if "_round" in metafunc.fixturenames:
        metafunc.parametrize("_round", range(REPEAT))


class Watch:
    """Link states with the loop time each began."""

    def __init__(self) -> None:
        self.changes: list[tuple[LinkState, float]] = []
        self._changed = asyncio.Event()

    def __call__(self, state: LinkState) -> None:
        self.changes.append((state, asyncio.get_running_loop().time()))
        self._changed.set()

    @property
    def states(self) -> list[LinkState]:
        return [s for s, _ in self.changes]

    async def until(self, state: LinkState) -> float:
        """Wait for ``state``; returns the loop time it began."""
        while not self.changes or self.changes[-1][0] is not state:
            self._changed.clear()
            await self._changed.wait()
        return self.changes[-1][1]


class Rig:
    """A virtual glove, a driver on it, and the driver's record stream."""

    def __init__(self, glove: VirtualGlove, driver: GloveDriver, watch: Watch) -> None:
        self.glove, self.driver, self.watch = glove, driver, watch
        self.records: AsyncIterator[RawRecord] = driver.records()

    async def take(self, n: int) -> list[RawRecord]:
        return [await anext(self.records) for _ in range(n)]


def virtual(
    test: Callable[[Rig], Awaitable[None]], glove: str = "cg2-22", *, start: bool = True,
    **driver_kw: Any,
) -> None:  # fmt: skip
    """Run ``test`` on a fresh virtual-time loop with a glove and a (started) driver."""
    glove_model = glove

    async def main() -> None:
        loop = asyncio.get_running_loop()
        glove = VirtualGlove(glove_model, SUBJECT, motion=MotionGenerator(SUBJECT, 3), seed=3)
        watch = Watch()
        driver = GloveDriver(VirtualPort(glove), clock=loop.clock, on_state=watch, **driver_kw)
        rig = Rig(glove, driver, watch)
        try:
            if start:
                await driver.start()
            await test(rig)
        finally:
            await driver.close()
            glove.close()

    run_virtual(main())


def seqs(records: list[RawRecord]) -> list[int]:
    return [r.seq for r in records]


def steps(values: list[int]) -> list[int]:
    return [b - a for a, b in zip(values, values[1:], strict=False)]


# --- the schedule ----------------------------------------------------------------------------------


@pytest.mark.parametrize("rate_hz", [100.0, 50.0])
def test_polls_leave_on_absolute_deadlines(_round: int, rate_hz: float) -> None:
    async def test(rig: Rig) -> None:
        got = await rig.take(200)
        period_ns = 1e9 / rate_hz
        # Every poll left exactly TIMER_LEAD_S before its slot, and every reply took as long:
        # records are exactly one period apart (to the ns of rounding), never late, none missed.
        assert all(abs(x + TIMER_LEAD_S) < 1e-9 for x in rig.driver.poll_lateness_s)
        assert all(abs(d - period_ns) <= 1 for d in steps([r.t_ns for r in got]))
        assert seqs(got) == list(range(200))
        stats = rig.driver.stats
        assert (stats.missed_slots, stats.dropped, stats.timeouts, stats.resyncs) == (0, 0, 0, 0)
        assert rig.watch.states == [LinkState.CONNECTING, LinkState.PROBING, LinkState.STREAMING]

    virtual(test, rate_hz=rate_hz)


def test_stream_records_follow_the_period_on_the_device_clock(_round: int) -> None:
    async def test(rig: Rig) -> None:
        got = await rig.take(100)
        # 50 Hz: w1 = 2304 ticks; the glove streams on absolute deadlines of its own.
        assert set(steps([r.device_ticks or 0 for r in got])) == {2304}
        assert all(abs(d - 20e6) <= 1 for d in steps([r.t_ns for r in got]))
        assert seqs(got) == list(range(100)) and rig.driver.stats.dropped == 0

    virtual(test, mode="stream", rate_hz=50.0)


def test_a_glove_slower_than_the_poll_rate_misses_slots_but_loses_nothing(_round: int) -> None:
    async def test(rig: Rig) -> None:
        got = await rig.take(300)
        stats = rig.driver.stats
        late = rig.driver.poll_lateness_s
        period = 1 / 200.0
        # 200 Hz asks for a poll every 5 ms; each answer takes 7.58 ms, so slots pass before
        # the glove can serve them: skipped and counted, never a seq gap, never made up.
        assert seqs(got) == list(range(300)) and stats.dropped == 0
        # Each poll left inside its own slot's window, never a period late ...
        assert all(-TIMER_LEAD_S - 1e-9 <= x < period for x in late)
        # ... and the slots spanned are exactly the polls sent plus the slots missed (a reply
        # arrives REPLY_S after its poll left, which was `lateness` after its deadline).
        first = got[0].t_ns / 1e9 - REPLY_S - late[0]
        last = got[-1].t_ns / 1e9 - REPLY_S - late[-1]
        assert stats.missed_slots == round((last - first) / period) + 1 - 300
        assert stats.missed_slots > 100
        assert min(steps([r.t_ns for r in got])) >= REPLY_S * 1e9 - 1

    virtual(test, rate_hz=200.0)


# --- faults ----------------------------------------------------------------------------------------


def test_line_loss_in_a_stream_is_an_exact_seq_gap(_round: int) -> None:
    async def test(rig: Rig) -> None:
        before = await rig.take(10)
        rig.glove.drop_next_bytes(29 * 2)  # two whole timestamped records lost on the line
        after = await rig.take(10)
        # The device clock says two records are missing: exactly one jump of three.
        assert steps(seqs(before[-1:] + after)) == [3] + [1] * 9
        assert rig.driver.stats.dropped == 2 and rig.driver.stats.resyncs == 0

    virtual(test, mode="stream", rate_hz=50.0)


@pytest.mark.parametrize("mode", ["poll", "stream"])
def test_junk_between_records_is_discarded_byte_for_byte(_round: int, mode: str) -> None:
    junk, truncated = b"\x00junk\xffS\x01\x02", b"G\x05\x05"

    async def test(rig: Rig) -> None:
        before = await rig.take(5)
        rig.glove.inject(junk)
        rig.glove.inject(truncated)
        after = await rig.take(10)
        stats = rig.driver.stats
        # Every injected byte, and only those, was discarded; no record was lost or made up.
        assert stats.dropped_bytes == len(junk) + len(truncated)
        assert stats.resyncs >= 1 and stats.dropped == 0
        assert seqs(before + after) == list(range(15))
        assert rig.driver.state is LinkState.STREAMING

    virtual(test, mode=mode)


@pytest.mark.parametrize(("model", "mode"), [("cg2-22", "stream"), ("cg3", "stream16"),
                                             ("cg2-18", "poll")])  # fmt: skip
def test_random_junk_and_line_loss_never_stop_the_flow(_round: int, model: str, mode: str) -> None:
    rng = random.Random(5)

    async def test(rig: Rig) -> None:
        got = await rig.take(3)
        for _ in range(8):
            rig.glove.inject(bytes(rng.choice(b"\x00\r\nSG:0123456789e\xff") for _ in range(20)))
            rig.glove.drop_next_bytes(rng.randrange(1, 30))
            got += await rig.take(2)
        got += await rig.take(10)
        stats = rig.driver.stats
        assert stats.resyncs >= 1 and rig.driver.state is LinkState.STREAMING
        # seq only goes forward, and every gap in it is a record the codec counted as lost
        gaps = steps(seqs(got))
        assert min(gaps) >= 1 and sum(g - 1 for g in gaps) == stats.dropped

    virtual(test, model, mode=mode)


def test_a_reply_that_loses_its_head_is_given_up_after_the_timeout(_round: int) -> None:
    async def test(rig: Rig) -> None:
        before = await rig.take(5)
        rig.glove.drop_next_bytes(5)  # the head and four values of the next reply
        after = await rig.take(5)
        stats = rig.driver.stats
        # Without its head the rest cannot be told from junk: the poll is given up after
        # reply_timeout_s (0.5 s), one record is lost, and the 49 slots of the wait but the
        # current one are missed (the timeout ends 0.4995 s after the deadline).
        assert steps(seqs(before[-1:] + after)) == [2, 1, 1, 1, 1]
        assert (stats.dropped, stats.timeouts, stats.dropped_bytes) == (1, 1, 24 - 5)
        assert stats.missed_slots == 48

    virtual(test)


def test_stream16_line_loss_is_counted_from_the_timecodes(_round: int) -> None:
    async def test(rig: Rig) -> None:
        before = await rig.take(5)
        rig.glove.drop_next_bytes(61)  # one whole 16-bit record
        after = await rig.take(5)
        assert steps(seqs(before[-1:] + after)) == [2, 1, 1, 1, 1]
        assert rig.driver.stats.dropped == 1

    virtual(test, "cg3", mode="stream16", rate_hz=90.0)


def test_a_stalled_glove_times_out_each_poll_then_recovers(_round: int) -> None:
    stall_s, timeout_s = 0.6, 0.2

    async def test(rig: Rig) -> None:
        await rig.take(3)
        rig.glove.stall(stall_s)
        stalled_at = await rig.watch.until(LinkState.STALLED)
        back_at = await rig.watch.until(LinkState.STREAMING)
        after = await rig.take(5)
        stats = rig.driver.stats
        # The poll after the stall began goes unanswered; each timeout is followed at once by
        # the poll of the current slot, until one lands after the stall: ceil(0.6 / 0.2) = 3
        # timeouts, each an abandoned poll, each a lost record.
        assert stats.timeouts == math.ceil(stall_s / timeout_s) == 3
        assert stats.dropped == 3 and stats.reconnects == 0
        assert back_at - stalled_at == pytest.approx(2 * timeout_s + REPLY_S, abs=0.011)
        assert steps(seqs(after)) == [1] * 4

    virtual(test, reply_timeout_s=timeout_s)


def test_a_stalled_stream_is_restarted(_round: int) -> None:
    async def test(rig: Rig) -> None:
        before = await rig.take(3)
        rig.glove.stall(0.6)
        await rig.watch.until(LinkState.STALLED)
        await rig.watch.until(LinkState.STREAMING)
        after = await rig.take(5)
        stats = rig.driver.stats
        assert stats.timeouts >= 1 and stats.reconnects == 0
        # the silence shows as one seq gap, and the gaps are exactly what the codec counted
        all_seqs = seqs(before + after)
        assert all(s > 0 for s in steps(all_seqs))
        assert sum(s - 1 for s in steps(all_seqs)) == stats.dropped > 0

    virtual(test, mode="stream", reply_timeout_s=0.2)


def test_an_unplugged_glove_is_stalled_and_its_records_withheld(_round: int) -> None:
    async def test(rig: Rig) -> None:
        before = await rig.take(3)
        rig.glove.unplug()
        await asyncio.sleep(0.5)
        assert rig.driver.state is LinkState.STALLED and not rig.driver.stats.glove_connected
        rig.glove.replug()
        await rig.watch.until(LinkState.STREAMING)
        after = await rig.take(5)
        stats = rig.driver.stats
        # The 0.5 s unplugged began right after a record: the next 50 polls of 100 Hz were
        # answered with "e g", made (they take seq numbers) but not delivered.
        assert stats.unplugged_records == 50 and stats.glove_connected
        assert stats.dropped == 0
        assert steps(seqs(before[-1:] + after)) == [51, 1, 1, 1, 1]
        assert all("g" not in r.errors for r in after)
        assert rig.watch.states[-3:] == [LinkState.STREAMING, LinkState.STALLED,
                                         LinkState.STREAMING]  # fmt: skip

    virtual(test)


@pytest.mark.parametrize(("model", "mode"), [("cg2-22", "poll"), ("cg2-18", "stream"),
                                             ("cg3", "stream16")])  # fmt: skip
def test_disconnect_reconnects_on_the_backoff_schedule(_round: int, model: str, mode: str) -> None:
    async def test(rig: Rig) -> None:
        before = await rig.take(5)
        rig.glove.disconnect()
        gone = await rig.watch.until(LinkState.DISCONNECTED)
        await asyncio.sleep(0.3)
        rig.glove.reconnect()
        await rig.watch.until(LinkState.STREAMING)
        after = await rig.take(5)
        stats = rig.driver.stats
        # Attempts at 0, 50, 150 and 350 ms after the loss (50 ms doubling); the port is back
        # at 300 ms, so the fourth attempt succeeds.
        attempts = [t - gone for s, t in rig.watch.changes if s is LinkState.CONNECTING][1:]
        assert [round(a, 9) for a in attempts] == [0.0, 0.05, 0.15, 0.35]
        assert stats.reconnects == 1
        # The outage is one seq gap of the records its time would have held.
        period = rig.driver.period_s
        gap = after[0].seq - before[-1].seq - 1
        assert gap == round((after[0].t_ns - before[-1].t_ns) / 1e9 / period) - 1
        assert gap > 30 and stats.dropped == gap
        assert steps(seqs(after)) == [1] * 4

    virtual(test, model, mode=mode)


def test_a_slow_consumer_loses_the_oldest_records_and_they_are_counted(_round: int) -> None:
    async def test(rig: Rig) -> None:
        await asyncio.sleep(12.0)  # 1200 records at 100 Hz, nobody reading
        stats = rig.driver.stats
        assert stats.overflow == stats.frames - QUEUE_LIMIT > 0
        first = await anext(rig.records)
        assert first.seq == stats.overflow

    virtual(test)


# --- start-up --------------------------------------------------------------------------------------


def test_a_silent_glove_fails_start_after_exactly_the_reply_timeouts(_round: int) -> None:
    async def test(rig: Rig) -> None:
        loop = asyncio.get_running_loop()
        rig.glove.stall(100.0)
        t0 = loop.time()
        with pytest.raises(DeviceTimeout):
            await rig.driver.start()
        # The Ctrl-C settle waits min(reply timeout, 0.3 s), then ?G times out.
        assert loop.time() - t0 == pytest.approx(0.2 + 0.2, abs=1e-9)
        assert rig.watch.states[-1] is LinkState.CLOSED

    virtual(test, start=False, reply_timeout_s=0.2)


def test_start_with_retry_waits_for_the_glove_on_the_backoff_policy(_round: int) -> None:
    async def test(rig: Rig) -> None:
        loop = asyncio.get_running_loop()
        rig.glove.disconnect()
        loop.call_later(1.0, rig.glove.reconnect)
        await rig.driver.start(retry=True)
        # 0.1 s first wait, doubling to at most 0.4 s: tries at 0, .1, .3, .7, 1.1
        attempts = [round(t, 9) for s, t in rig.watch.changes if s is LinkState.CONNECTING]
        assert attempts == [0.0, 0.1, 0.3, 0.7, 1.1]
        assert rig.driver.info.model == "cg2-22"
        assert seqs(await rig.take(3)) == [0, 1, 2]

    virtual(test, start=False, backoff=Backoff(first_s=0.1, factor=2.0, max_s=0.4))


def test_a_mismatched_glove_is_refused_at_once_even_with_retry(_round: int) -> None:
    async def test(rig: Rig) -> None:
        loop = asyncio.get_running_loop()
        with pytest.raises(DeviceUnsupported, match="configured model cg2-18 has 18 sensors"):
            await rig.driver.start(retry=True)
        assert loop.time() < 0.1  # one probe, no backoff

    virtual(test, start=False, model="cg2-18")


def test_stream16_on_a_cyberglove_ii_is_refused_at_once(_round: int) -> None:
    async def test(rig: Rig) -> None:
        with pytest.raises(DeviceUnsupported, match="CyberGlove III"):
            await rig.driver.start(retry=True)

    virtual(test, start=False, mode="stream16")


def test_records_are_stamped_with_the_drivers_clock(_round: int) -> None:
    async def test(rig: Rig) -> None:
        first = (await rig.take(1))[0]
        loop_s = asyncio.get_running_loop().time()
        assert first.t_ns == VIRTUAL_EPOCH_NS + round(loop_s * 1e9)

    virtual(test)


def test_a_driver_given_no_clock_stamps_on_the_loops(_round: int) -> None:
    async def main() -> None:
        loop = asyncio.get_running_loop()
        glove = VirtualGlove("cg2-22", SUBJECT, motion=MotionGenerator(SUBJECT, 3), seed=3)
        driver = GloveDriver(VirtualPort(glove))
        try:
            await driver.start()
            first = await anext(driver.records())
            assert first.t_ns == VIRTUAL_EPOCH_NS + round(loop.time() * 1e9)
        finally:
            await driver.close()
            glove.close()

    run_virtual(main())


def test_work_on_a_thread_takes_no_virtual_time(_round: int) -> None:
    """Rendering, vision, disk: while the loop's executor works, virtual time stands still (a
    timer due meanwhile fires after it), however long the work takes for real."""
    import time

    async def main() -> None:
        loop = asyncio.get_running_loop()
        fired: list[float] = []
        loop.call_later(0.01, lambda: fired.append(loop.time()))
        start = loop.time()
        await asyncio.to_thread(time.sleep, 0.05)  # the work: longer than the timer's delay
        assert loop.time() == start and not fired
        await asyncio.sleep(0.02)
        assert fired == [pytest.approx(start + 0.01)]

    run_virtual(main())


@pytest.mark.slow
def test_this_module_passes_twenty_times_beside_two_cpu_hogs() -> None:
    """The virtual tests do not depend on how busy the machine is: run them all 20 times in a
    row with two processes spinning on the two cores, and every run passes."""
    import subprocess
    import sys

    hog = "while True: pass"
    hogs = [subprocess.Popen([sys.executable, "-c", hog]) for _ in range(2)]
    try:
        out = subprocess.run(
            [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-m", "not slow",
             __file__],
            capture_output=True, text=True, timeout=600,
            env={**os.environ, "HANDEYED_VIRTUAL_REPEAT": "20"},
        )  # fmt: skip
    finally:
        for p in hogs:
            p.kill()
            p.wait()
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-2000:]
    assert " failed" not in out.stdout and " passed" in out.stdout


# --- gloves that answer wrongly ---------------------------------------------------------------------


def test_a_stream_restart_the_glove_refuses_reconnects_instead_of_going_silent(_round: int) -> None:
    """A glove that answers e? to T once it has stalled: the restart fails with that error, and
    the driver starts the link over (reopen, probe) instead of its supervisor dying."""
    from handeyed.protocol import commands as c
    from handeyed.protocol.device import encode_error

    class RefusesTAfterAStall(VirtualGlove):
        periods = 0

        def _handle(self, cmd: object, now: int) -> None:
            if isinstance(cmd, c.SetPeriod):
                self.periods += 1
                if self.periods == 2:  # the restart after the stall
                    self._send(encode_error("?"), now)
                    return
            super()._handle(cmd, now)

    async def main() -> None:
        loop = asyncio.get_running_loop()
        glove = RefusesTAfterAStall("cg2-22", SUBJECT, motion=MotionGenerator(SUBJECT, 3))
        watch = Watch()
        driver = GloveDriver(VirtualPort(glove), mode="stream", clock=loop.clock,
                             on_state=watch, reply_timeout_s=0.2)  # fmt: skip
        await driver.start()
        records = driver.records()
        try:
            await anext(records)
            glove.stall(0.5)
            await watch.until(LinkState.STALLED)
            await watch.until(LinkState.DISCONNECTED)  # the refused restart: start over
            await watch.until(LinkState.STREAMING)
            after = [await anext(records) for _ in range(5)]
            assert steps(seqs(after)) == [1] * 4
            assert driver.stats.reconnects == 1 and glove.periods == 3
        finally:
            await driver.close()
            glove.close()

    run_virtual(main())


def test_a_different_glove_coming_back_is_refused_until_the_first_one_returns(_round: int) -> None:
    """Everything downstream was made for the first glove: another one on the same port is not
    streamed (the driver keeps trying), the first one coming back is."""
    from handeyed.glove.ports import Port

    class SwappablePort(Port):
        def __init__(self, glove: VirtualGlove) -> None:
            self.glove, self.name = glove, "swappable"

        async def open(self, on_data, clock):  # type: ignore[no-untyped-def]
            return await VirtualPort(self.glove).open(on_data, clock)

    async def main() -> None:
        loop = asyncio.get_running_loop()
        right22 = VirtualGlove("cg2-22", SUBJECT, motion=MotionGenerator(SUBJECT, 3))
        other18 = VirtualGlove("cg2-18", SUBJECT, motion=MotionGenerator(SUBJECT, 3))
        port = SwappablePort(right22)
        watch = Watch()
        driver = GloveDriver(port, clock=loop.clock, on_state=watch)
        await driver.start()
        records = driver.records()
        try:
            await anext(records)
            right22.disconnect()
            port.glove = other18
            await watch.until(LinkState.DISCONNECTED)
            await asyncio.sleep(3.0)  # many reconnect attempts, each probing the other glove
            assert driver.state is not LinkState.STREAMING and driver.stats.reconnects == 0
            right22.reconnect()
            port.glove = right22
            await watch.until(LinkState.STREAMING)
            back = await anext(records)
            assert len(back.sensors) == 22 and driver.stats.reconnects == 1
        finally:
            await driver.close()
            right22.close()
            other18.close()

    run_virtual(main())


def test_a_different_glove_found_when_a_stalled_stream_restarts_is_not_streamed(_round: int) -> None:
    """The check that a reconnect makes holds for a stream restart on the same open line too:
    a glove that answers as another hand after a stall is refused, not configured and streamed."""

    async def main() -> None:
        loop = asyncio.get_running_loop()
        glove = VirtualGlove("cg2-22", SUBJECT, motion=MotionGenerator(SUBJECT, 3))
        watch = Watch()
        driver = GloveDriver(VirtualPort(glove), mode="stream", clock=loop.clock,
                             on_state=watch, reply_timeout_s=0.2)  # fmt: skip
        await driver.start()
        records = driver.records()
        try:
            await anext(records)
            glove._settings.right_hand = False  # now another glove answers on this line
            glove.stall(0.5)
            await watch.until(LinkState.STALLED)
            await watch.until(LinkState.DISCONNECTED)  # refused: start over, and keep refusing
            await asyncio.sleep(3.0)
            assert driver.state is not LinkState.STREAMING and driver.stats.reconnects == 0
            assert driver.info.hand == "right"
        finally:
            await driver.close()
            glove.close()

    run_virtual(main())
