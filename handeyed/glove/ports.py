"""Ports: where a glove is connected. One small interface, three backends.

A :class:`Port` is opened once per connection and gives a :class:`Link` that moves bytes and
nothing else: ``write`` sends command bytes, the ``on_data(data, t_ns)`` callback given to
:meth:`Port.open` receives the glove's bytes stamped with the clock's wall time, and ``lost``
resolves when the connection ends. The driver (:mod:`handeyed.glove.driver`) supervises a port;
the protocol lives in the codec. The backends (the composition root picks one by
``[glove] interface``):

* :class:`~handeyed.glove.serial_port.SerialPort`: a serial device or pty, read and written on
  its descriptor;
* :class:`~handeyed.glove.virtual_port.VirtualPort`: an in-process null modem to an emulated
  glove on the event loop (:class:`handeyed.emulator.virtual.VirtualGlove`; on a virtual-time
  loop, exact and independent of machine load);
* :class:`~handeyed.glove.replay.ReplayPort`: a recording's raw records served as a glove, at
  recorded timing.
"""

from __future__ import annotations

import abc
import asyncio
from collections.abc import Callable
from typing import Protocol

from handeyed.clock import Clock

#: The glove's bytes, and the host wall clock (ns) when they were read.
DataCallback = Callable[[bytes, int], None]


class Link(Protocol):
    """One open connection to a glove."""

    @property
    def lost(self) -> asyncio.Future[None]:
        """Resolves when the connection ends (closed, or the port disappeared)."""

    def write(self, data: bytes) -> None:
        """Send bytes to the glove (``DeviceIOError`` when the link is gone)."""

    def close(self) -> None:
        """End the connection (idempotent); ``lost`` resolves soon after."""


class Port(abc.ABC):
    """Where a glove is connected; ``name`` is for messages (a path, ``virtual:cg2-22`` …)."""

    name: str

    @abc.abstractmethod
    async def open(self, on_data: DataCallback, clock: Clock) -> Link:
        """Open a connection; ``DeviceInitError`` when the port cannot be opened."""

    def close(self) -> None:  # noqa: B027 - most ports hold nothing between connections
        """Release what the port holds between connections (default: nothing)."""
