"""The serial port's link: bytes read and written on the device's descriptor, on real ptys."""

from __future__ import annotations

import asyncio
import contextlib
import os

import pytest

from handeyed.clock import SYSTEM_CLOCK
from handeyed.errors import DeviceIOError
from handeyed.glove import serial_port
from handeyed.glove.serial_port import WRITE_BUFFER_LIMIT, SerialPort


class _Received:
    """An on_data callback that keeps what arrived and wakes a waiter once ``n`` bytes did."""

    def __init__(self) -> None:
        self.data = bytearray()
        self.stamps: list[int] = []
        self._want = 0
        self._enough = asyncio.Event()

    def __call__(self, data: bytes, t_ns: int) -> None:
        self.data += data
        self.stamps.append(t_ns)
        if len(self.data) >= self._want:
            self._enough.set()

    async def wait_for(self, n: int) -> bytes:
        self._want = n
        if len(self.data) < n:
            self._enough.clear()
            await asyncio.wait_for(self._enough.wait(), 5)
        return bytes(self.data)


def _drain(fd: int) -> bytes:
    """Everything waiting on ``fd`` now (non-blocking)."""
    os.set_blocking(fd, False)
    out = bytearray()
    while True:
        try:
            chunk = os.read(fd, 65536)
        except BlockingIOError:
            return bytes(out)
        if not chunk:
            return bytes(out)
        out += chunk


@pytest.fixture
def pty():
    master, slave = os.openpty()
    path = os.ttyname(slave)
    yield master, path
    for fd in (master, slave):
        with contextlib.suppress(OSError):
            os.close(fd)


async def test_bytes_both_ways_on_the_descriptor(pty) -> None:
    master, path = pty
    got = _Received()
    link = await SerialPort(path).open(got, SYSTEM_CLOCK)
    try:
        assert isinstance(link, serial_port._FdLink)  # the lean link, not a transport
        link.write(b"G")
        os.set_blocking(master, True)
        assert os.read(master, 16) == b"G"
        before = SYSTEM_CLOCK.time_ns()
        os.write(master, b"G\x01\x02\x00")
        assert await got.wait_for(4) == b"G\x01\x02\x00"
        assert got.stamps[0] >= before  # stamped when read, with the clock's wall time
    finally:
        link.close()
    assert link.lost.done()
    with pytest.raises(DeviceIOError, match="port is not open"):
        link.write(b"G")


async def test_bytes_waiting_from_before_the_open_are_discarded(pty) -> None:
    master, path = pty
    os.write(master, b"stale record bytes")
    got = _Received()
    link = await SerialPort(path).open(got, SYSTEM_CLOCK)
    try:
        os.write(master, b"fresh")
        assert await got.wait_for(5) == b"fresh"
    finally:
        link.close()


async def test_a_device_that_takes_nothing_is_buffered_to_a_bound_then_lost(pty) -> None:
    """Nobody reads the other end: the tty's buffer fills, the rest waits in the link; what
    waits is bounded, and past the bound the link is lost (the driver reopens it), loudly."""
    master, path = pty
    link = await SerialPort(path).open(_Received(), SYSTEM_CLOCK)
    try:
        block = b"x" * 4096
        with pytest.raises(DeviceIOError, match="has not taken"):
            for _ in range(1000):  # a pty takes a few KiB; the bound is 64 KiB beyond it
                link.write(block)
        assert link.lost.done()
        assert len(link._pending) == 0  # nothing held once lost
        assert WRITE_BUFFER_LIMIT == 64 * 1024
    finally:
        link.close()


async def test_what_the_device_could_not_take_is_sent_once_it_can(pty) -> None:
    master, path = pty
    link = await SerialPort(path).open(_Received(), SYSTEM_CLOCK)
    try:
        sent = bytearray()
        block = bytes(range(256)) * 16
        while not link._pending:  # fill the tty until a write is held back
            link.write(block)
            sent += block
        link.write(b"END")
        sent += b"END"
        received = bytearray()
        loop = asyncio.get_running_loop()
        deadline = loop.time() + 5
        while len(received) < len(sent) and loop.time() < deadline:
            received += _drain(master)
            await asyncio.sleep(0)  # the loop's writer sends what is held
        assert bytes(received) == bytes(sent)  # every byte, in order, once
        assert not link._pending and not link.lost.done()
    finally:
        link.close()


async def test_the_other_end_closing_is_a_lost_link(pty) -> None:
    master, path = pty
    link = await SerialPort(path).open(_Received(), SYSTEM_CLOCK)
    os.close(master)  # unplugged: the next read fails with EIO
    await asyncio.wait_for(asyncio.shield(link.lost), 5)
    link.close()  # idempotent


async def test_a_pyserial_url_without_a_descriptor_is_refused_naming_the_key() -> None:
    from handeyed.errors import DeviceUnsupported

    with pytest.raises(DeviceUnsupported, match="glove.port: this pyserial URL has no file") as err:
        await SerialPort("loop://").open(_Received(), SYSTEM_CLOCK)
    assert err.value.key == "glove.port"


async def test_a_path_that_is_not_there_is_retryable_and_named() -> None:
    from handeyed.errors import DeviceInitError, DeviceUnsupported

    with pytest.raises(DeviceInitError, match="/dev/ttyNOPE9: cannot open the serial port") as err:
        await SerialPort("/dev/ttyNOPE9").open(_Received(), SYSTEM_CLOCK)
    assert not isinstance(err.value, DeviceUnsupported)  # a glove plugged in later is found
