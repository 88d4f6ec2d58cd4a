"""The ``virtual`` port: a null modem to an emulated glove on the event loop (no pty)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from handeyed.clock import Clock
from handeyed.glove.ports import DataCallback, Link, Port

if TYPE_CHECKING:
    from handeyed.emulator.virtual import VirtualGlove


class VirtualPort(Port):
    """The host end of ``glove``'s line; t_ns stamps come from the driver's clock."""

    def __init__(self, glove: VirtualGlove) -> None:
        self.glove = glove
        self.name = glove.port

    async def open(self, on_data: DataCallback, clock: Clock) -> Link:
        time_ns = clock.time_ns
        return self.glove.open_line(lambda data: on_data(data, time_ns()))
