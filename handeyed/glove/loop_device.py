"""Devices served by timers on the running event loop, behind an in-process line.

A :class:`LoopDevice` is a device (an emulated glove, a recording played back as a glove) that
lives on the asyncio loop: a host opens a :class:`VirtualLine` to it, writes command bytes and
gets the device's bytes back when the device says they are due. No pty, no thread: on a
:class:`~handeyed.clock.VirtualTimeLoop` the whole link runs on virtual time. The ``virtual``
and ``replay`` ports (:mod:`handeyed.glove.ports`) are its two uses.

Everything runs on the loop's thread; :meth:`LoopDevice.close`, :meth:`~LoopDevice.disconnect`,
:meth:`~LoopDevice.reconnect` and the devices' test hooks may also be called from another
thread (they are then handed to the loop).
"""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Callable

from handeyed.clock import SYSTEM_CLOCK, Clock
from handeyed.errors import DeviceInitError, DeviceIOError

__all__ = ["LoopDevice", "VirtualLine", "loop_clock"]


def loop_clock(loop: asyncio.AbstractEventLoop, clock: Clock | None = None) -> Clock:
    """``clock`` if given, else the loop's own (a virtual-time loop has one), else the system's."""
    if clock is not None:
        return clock
    own: Clock = getattr(loop, "clock", SYSTEM_CLOCK)
    return own


class VirtualLine:
    """The host's end of the null modem to a :class:`LoopDevice`.

    ``write`` sends command bytes to the device; the device's bytes go to the ``on_data`` given
    at :meth:`LoopDevice.open_line`. ``lost`` resolves when the line is closed or the port
    disappears (:meth:`LoopDevice.disconnect`).
    """

    def __init__(self, glove: LoopDevice, on_data: Callable[[bytes], None]) -> None:
        self._glove = glove
        self._on_data = on_data
        self.lost: asyncio.Future[None] = glove.loop.create_future()

    @property
    def closed(self) -> bool:
        return self.lost.done()

    def write(self, data: bytes) -> None:
        if self.closed:
            raise DeviceIOError("virtual glove: the line is closed")
        self._glove._from_host(data)

    def close(self) -> None:
        self._glove._detach(self)

    def _deliver(self, data: bytes) -> None:
        if not self.closed:
            self._on_data(data)

    def _end(self) -> None:
        if not self.lost.done():
            self.lost.set_result(None)


class LoopDevice:
    """A device served by timers on the running loop, behind one :class:`VirtualLine`.

    A subclass supplies the device: ``receive(data)`` (host bytes, now), ``service()`` (do what
    is due now), ``next_wakeup_ns()`` (when :meth:`service` next has work, on ``clock``'s
    monotonic ns) and ``_line_lost()`` (the port vanished); it sends with :meth:`_write`.
    Create it inside a coroutine (it binds the running loop).
    """

    loop: asyncio.AbstractEventLoop
    clock: Clock

    def _init_line(self) -> None:
        self._present = True
        self._closed = False
        self._line: VirtualLine | None = None
        self._timer: asyncio.TimerHandle | None = None
        self._loop_thread = threading.get_ident()

    def _elsewhere(self, method: Callable[[], None]) -> bool:
        """True (and ``method`` handed to the loop) when called off the loop's thread."""
        if threading.get_ident() == self._loop_thread:
            return False
        self.loop.call_soon_threadsafe(method)
        return True

    @property
    def port(self) -> str:
        """A name for messages (there is no device path)."""
        raise NotImplementedError

    # What the device supplies (annotations only, so they never shadow the device's own).
    receive: Callable[[bytes], None]
    service: Callable[[], None]
    next_wakeup_ns: Callable[[], int | None]
    _line_lost: Callable[[], None]

    def open_line(self, on_data: Callable[[bytes], None]) -> VirtualLine:
        """Open the host's end (one host at a time); ``DeviceInitError`` while disconnected."""
        if self._closed or not self._present:
            raise DeviceInitError(f"{self.port}: no such port (the glove is disconnected)")
        if self._line is not None and not self._line.closed:
            raise DeviceInitError(f"{self.port}: the port is already open")
        self._line = VirtualLine(self, on_data)
        return self._line

    def close(self) -> None:
        """Stop serving; an open line is lost. Idempotent."""
        if self._elsewhere(self.close):
            return
        self._closed = True
        self._present = False
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        if self._line is not None:
            self._line._end()
            self._line = None

    def __enter__(self) -> LoopDevice:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def disconnect(self) -> None:
        """The port disappears (the line is lost, streams stop) until :meth:`reconnect`."""
        if self._elsewhere(self.disconnect):
            return
        self._present = False
        self._line_lost()
        if self._line is not None:
            self._line._end()
            self._line = None

    def reconnect(self) -> None:
        """The port is back; a host may open it again."""
        if not self._closed:
            self._present = True
            self._wake()

    # -- the line ---------------------------------------------------------------------------------

    def _from_host(self, data: bytes) -> None:
        self.receive(data)
        self._reschedule()

    def _detach(self, line: VirtualLine) -> None:
        line._end()
        if self._line is line:
            self._line = None

    def _write(self, data: bytes) -> int:
        """Send ``data`` to the host now; returns the bytes taken (0 with no host attached)."""
        if self._line is None:
            return 0
        self._line._deliver(data)
        return len(data)

    def _link_up(self) -> bool:
        return self._present

    def _wake(self) -> None:
        self.loop.call_soon_threadsafe(self._reschedule)

    def _reschedule(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        if self._closed:
            return
        due_ns = self.next_wakeup_ns()
        if due_ns is not None:  # on the device's clock, which need not be the loop's
            delay_s = max(0.0, (due_ns - self.clock.monotonic_ns()) / 1e9)
            self._timer = self.loop.call_later(delay_s, self._on_timer)

    def _on_timer(self) -> None:
        self._timer = None
        try:
            self.service()
        finally:  # a device that raised must not go silent for good
            self._reschedule()
