"""Time as a parameter: the wall and monotonic clocks, and an event loop whose time is virtual.

Code that schedules (poll deadlines, reply timeouts, stall detection, reconnect backoff, the
emulated glove's line pacing) reads time through a :class:`Clock` and waits through the asyncio
event loop. In production both are the system's. In tests a :class:`VirtualTimeLoop` replaces
the loop: its clock only moves when every task is waiting, and then jumps straight to the next
timer, so a test of "the glove stalls for 0.6 s" takes microseconds and gives the same answer
on an idle machine and on one with every core busy. :func:`run_virtual` runs a coroutine on one.

Work handed to a thread through the loop (``asyncio.to_thread``, ``run_in_executor``: rendering
a frame, the vision, writing a session) takes no virtual time: while any is under way the clock
stands still and the loop waits for it for real, so what the work sees and what the loop does
meanwhile do not depend on how fast the thread was.
"""

from __future__ import annotations

import asyncio
import selectors
import time
from collections.abc import Coroutine
from typing import Any, Protocol, TypeVar

T = TypeVar("T")


class Clock(Protocol):
    """Where the time comes from: ``monotonic_ns`` for intervals, ``time_ns`` for stamps."""

    def monotonic_ns(self) -> int:
        """A clock that never goes back, ns (the event loop's time, for scheduling)."""

    def time_ns(self) -> int:
        """The wall clock, ns since the epoch (what ``RawRecord.t_ns`` is on)."""


class SystemClock:
    """The machine's clocks (``time.monotonic_ns``, ``time.time_ns``)."""

    monotonic_ns = staticmethod(time.monotonic_ns)
    time_ns = staticmethod(time.time_ns)


SYSTEM_CLOCK = SystemClock()

#: Where a virtual loop's wall clock starts: 2023-11-14T22:13:20Z, an ordinary weekday.
VIRTUAL_EPOCH_NS = 1_700_000_000_000_000_000
#: How long a virtual loop with no timer left waits for a thread to call it before it calls
#: the test a deadlock (real seconds).
IDLE_LIMIT_S = 5.0


class VirtualTimeDeadlock(RuntimeError):
    """A virtual-time loop had nothing scheduled and nothing arrived: the test waits forever."""


class _VirtualClock:
    """The clock of a :class:`VirtualTimeLoop` (monotonic = the loop's time)."""

    def __init__(self, loop: VirtualTimeLoop, epoch_ns: int) -> None:
        self._loop = loop
        self.epoch_ns = epoch_ns

    def monotonic_ns(self) -> int:
        return round(self._loop.time() * 1e9)

    def time_ns(self) -> int:
        return self.epoch_ns + self.monotonic_ns()


class _VirtualSelector(selectors.BaseSelector):
    """A real selector whose blocking waits become jumps of the loop's virtual time.

    Ready file descriptors (a thread's ``call_soon_threadsafe``) are served first, without
    moving time; while the loop's executor runs work (see the module docstring) a wait blocks
    for real until something arrives, without moving time; otherwise a wait with a timeout
    advances the clock by exactly that timeout, and a wait without one (no timer at all) blocks
    for real, briefly, and then raises :class:`VirtualTimeDeadlock`.
    """

    def __init__(self, loop: VirtualTimeLoop) -> None:
        self._real = selectors.DefaultSelector()
        self._loop = loop

    def register(self, fileobj: Any, events: int, data: Any = None) -> selectors.SelectorKey:
        return self._real.register(fileobj, events, data)

    def unregister(self, fileobj: Any) -> selectors.SelectorKey:
        return self._real.unregister(fileobj)

    def modify(self, fileobj: Any, events: int, data: Any = None) -> selectors.SelectorKey:
        return self._real.modify(fileobj, events, data)

    def get_map(self) -> Any:
        return self._real.get_map()

    def close(self) -> None:
        self._real.close()

    def select(self, timeout: float | None = None) -> list[tuple[selectors.SelectorKey, int]]:
        ready = self._real.select(0)
        if ready or timeout == 0:
            return ready
        if self._loop.working:
            return self._real.select(timeout=None)  # the thread's result will wake it
        if timeout is None:
            ready = self._real.select(IDLE_LIMIT_S)
            if not ready:
                raise VirtualTimeDeadlock(
                    f"nothing scheduled and nothing arrived for {IDLE_LIMIT_S} s of real time"
                )
            return ready
        self._loop.advance(timeout)
        return []


class VirtualTimeLoop(asyncio.SelectorEventLoop):
    """An asyncio loop on virtual time (see the module docstring); ``clock`` is its Clock."""

    def __init__(self, epoch_ns: int = VIRTUAL_EPOCH_NS) -> None:
        self._virtual_s = 0.0
        #: Executor calls under way (virtual time stands still while there are any).
        self.working = 0
        super().__init__(_VirtualSelector(self))
        self.clock: Clock = _VirtualClock(self, epoch_ns)

    def time(self) -> float:
        return self._virtual_s

    def run_in_executor(self, executor: Any, func: Any, *args: Any) -> asyncio.Future[Any]:  # type: ignore[override]
        future = super().run_in_executor(executor, func, *args)
        self.working += 1
        future.add_done_callback(self._work_done)
        return future

    def _work_done(self, _: asyncio.Future[Any]) -> None:
        self.working -= 1

    def advance(self, seconds: float) -> None:
        """Move the virtual clock forward (the loop does this itself when it would wait)."""
        if seconds > 0:
            self._virtual_s += seconds


def run_virtual(main: Coroutine[Any, Any, T], *, epoch_ns: int = VIRTUAL_EPOCH_NS) -> T:
    """Run ``main`` to completion on a fresh :class:`VirtualTimeLoop`, then close the loop.

    Inside, ``asyncio.get_running_loop().clock`` is the loop's :class:`Clock`.
    """
    loop = VirtualTimeLoop(epoch_ns)
    try:
        return loop.run_until_complete(main)
    finally:
        try:
            loop.run_until_complete(loop.shutdown_asyncgens())
        finally:
            loop.close()
