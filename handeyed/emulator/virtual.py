"""The emulated glove on an in-process line: a null modem on the event loop, no pty, no thread.

:class:`VirtualGlove` is a :class:`~handeyed.emulator.device.GloveDevice` served by timers on
the running asyncio loop (a :class:`~handeyed.glove.loop_device.LoopDevice`). A host opens a
:class:`VirtualLine` to it (the ``virtual`` port of :mod:`handeyed.glove.ports` does), writes
command bytes and gets the glove's bytes back when the paced line would deliver them. On a
:class:`~handeyed.clock.VirtualTimeLoop` the whole link runs on virtual time: a test of stalls,
timeouts and reconnects is exact and independent of how busy the machine is.
"""

from __future__ import annotations

import asyncio

from handeyed.clock import Clock
from handeyed.emulator.device import TRUTH_CAPACITY, GloveDevice
from handeyed.emulator.motion import MotionGenerator
from handeyed.emulator.subject import Subject
from handeyed.glove.loop_device import LoopDevice, VirtualLine, loop_clock

__all__ = ["VirtualGlove", "VirtualLine"]


class VirtualGlove(LoopDevice, GloveDevice):
    """An emulated glove served on the running event loop (create it inside a coroutine).

    ``clock`` defaults to the loop's own (a :class:`~handeyed.clock.VirtualTimeLoop` has one),
    else the system clock. The other arguments are
    :class:`~handeyed.emulator.device.GloveDevice`'s. Use as a context manager or call
    :meth:`close`.
    """

    def __init__(
        self,
        model: str = "cg2-22",
        subject: Subject | None = None,
        *,
        motion: MotionGenerator | None = None,
        paced: bool = True,
        seed: int = 0,
        truth_capacity: int = TRUTH_CAPACITY,
        clock: Clock | None = None,
    ) -> None:
        self.loop = asyncio.get_running_loop()
        GloveDevice.__init__(
            self, model, subject, motion=motion, paced=paced, seed=seed,
            truth_capacity=truth_capacity, clock=loop_clock(self.loop, clock),
        )  # fmt: skip
        self._init_line()

    @property
    def port(self) -> str:
        return f"virtual:{self.model.name}"

    def disconnect(self) -> None:
        with self._lock:
            super().disconnect()
