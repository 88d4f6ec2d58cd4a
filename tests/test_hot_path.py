"""The per-record path stays lean: no future, task or ``asyncio.wait`` per polled record, records
pushed to the daemon's consumer without a queue, and no stream encoded that nobody subscribes
to. Exact: the driver runs on a virtual-time loop, the sinks on a real daemon with real Zenoh
sessions on loopback."""

from __future__ import annotations

import asyncio
from typing import Any

import pytest
from running_daemon import running, until

from handeyed.clock import run_virtual
from handeyed.emulator.motion import MotionGenerator
from handeyed.emulator.subject import Subject
from handeyed.emulator.virtual import VirtualGlove
from handeyed.glove import GloveDriver
from handeyed.glove.poll_schedule import PollSchedule
from handeyed.glove.virtual_port import VirtualPort
from handeyed.records import RawRecord
from handeyed.transport.session import open_client, subscribe

SUBJECT = Subject.default()


def on_virtual_glove(test: Any, **driver_kw: Any) -> None:
    async def main() -> None:
        loop = asyncio.get_running_loop()
        glove = VirtualGlove("cg2-22", SUBJECT, motion=MotionGenerator(SUBJECT, 3), seed=3)
        driver = GloveDriver(VirtualPort(glove), clock=loop.clock, **driver_kw)
        try:
            await driver.start()
            await test(driver)
        finally:
            await driver.close()
            glove.close()

    run_virtual(main())


class Counting:
    """Counts what a loop makes: futures, tasks, and the driver's timer handles (the virtual
    glove's own timers are the device's, not the host's)."""

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        self.futures = self.tasks = self.timers = 0
        make_future, make_task, call_at = loop.create_future, loop.create_task, loop.call_at

        def create_future() -> asyncio.Future[Any]:
            self.futures += 1
            return make_future()

        def create_task(coro: Any, **kw: Any) -> asyncio.Task[Any]:
            self.tasks += 1
            return make_task(coro, **kw)

        def timer(when: float, callback: Any, *args: Any, **kw: Any) -> asyncio.TimerHandle:
            if isinstance(getattr(callback, "__self__", None), PollSchedule):
                self.timers += 1
            return call_at(when, callback, *args, **kw)

        loop.create_future = create_future  # type: ignore[method-assign]
        loop.create_task = create_task  # type: ignore[method-assign]
        loop.call_at = timer  # type: ignore[method-assign]

    def snapshot(self) -> tuple[int, int, int]:
        return self.futures, self.tasks, self.timers


def test_a_polled_record_costs_no_future_no_task_and_two_timers() -> None:
    async def test(driver: GloveDriver) -> None:
        counting = Counting(asyncio.get_running_loop())
        marks: dict[int, tuple[int, int, int]] = {}
        got: list[RawRecord] = []

        def consumer(record: RawRecord) -> None:
            got.append(record)
            if len(got) in (10, 210):
                marks[len(got)] = counting.snapshot()
            if len(got) == 210:
                asyncio.get_running_loop().create_task(driver.close())

        await driver.deliver(consumer)
        futures, tasks, timers = (b - a for a, b in zip(marks[10], marks[210], strict=True))
        # 200 records: not one future or task for them; a slot timer and a reply timer each.
        assert (futures, tasks) == (0, 0)
        assert timers == 2 * 200
        assert [r.seq for r in got] == list(range(got[0].seq, got[0].seq + 210))

    on_virtual_glove(test, rate_hz=100.0)


def test_deliver_hands_over_what_came_first_then_raises_the_consumers_error() -> None:
    async def test(driver: GloveDriver) -> None:
        await asyncio.sleep(0.1)  # records arrive with nobody consuming: they wait in the queue
        waiting = driver.stats.frames
        assert waiting >= 5
        got: list[int] = []

        def consumer(record: RawRecord) -> None:
            got.append(record.seq)
            if len(got) == waiting + 20:
                raise ValueError("a bug in the consumer")

        with pytest.raises(ValueError, match="a bug in the consumer"):
            await driver.deliver(consumer)
        assert got == list(range(got[0], got[0] + waiting + 20))
        # Delivery stopped with the error; the records go to the queue again, nothing lost.
        later = [r.seq async for r in _take(driver, 5)]
        assert later[0] == got[-1] + 1
        with pytest.raises(RuntimeError, match="already"):
            await asyncio.gather(driver.deliver(lambda r: None), driver.deliver(lambda r: None))

    on_virtual_glove(test, rate_hz=100.0)


async def _take(driver: GloveDriver, n: int):  # -> AsyncIterator[RawRecord]
    records = driver.records()
    for _ in range(n):
        yield await anext(records)


async def test_a_stream_nobody_subscribes_to_costs_nothing_and_one_subscriber_gets_it(tmp_path):
    async with running(tmp_path, "") as (daemon, endpoint):

        def outputs() -> dict[str, Any]:
            return daemon.status()["outputs"]

        await until(lambda: daemon.counters.frames >= 20)
        assert outputs()["pose"]["sent"] == 0 and outputs()["zenoh"]["published"] == 0
        assert outputs()["zenoh"]["subscribed"] == {"joints": False, "raw": False}
        with open_client([endpoint], wait_s=10) as session:
            poses: list[bytes] = []
            sub = subscribe(session, "handeyed/right/pose", poses.append)
            await until(lambda: len(poses) >= 30)
            status = outputs()
            assert status["pose"]["subscribed"] and status["pose"]["sent"] >= 30
            # the joints and raw streams still have nobody: still not encoded
            assert status["zenoh"]["published"] == 0
            assert all(len(p) == 856 for p in poses)
            sub.undeclare()
            await until(lambda: not outputs()["pose"]["subscribed"])
            sent = outputs()["pose"]["sent"]
            frames = daemon.counters.frames
            await until(lambda: daemon.counters.frames >= frames + 20)
            assert outputs()["pose"]["sent"] == sent
