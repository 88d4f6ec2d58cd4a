"""The ``serial`` port: a serial device, USB-serial adapter or pty.

pyserial opens and configures the device (termios: 8N1, raw, the baud rate) in a worker thread,
since opening some USB adapters blocks. Then a device with a file descriptor is read and written
on that descriptor directly (:class:`_FdLink`): the loop's reader calls ``os.read`` once per
wake-up and a command is one ``os.write``. This is the daemon's hot path at 100 Hz: a poll and
its reply pass through no transport, protocol object or pyserial ``select`` (pyserial polls the
descriptor again before each read and after each write, a syscall each). A pyserial URL without a
descriptor (``loop://``, ``socket://``, ``rfc2217://``) cannot be watched by the loop and is
refused, naming ``glove.port``.

Stale bytes waiting in the input buffer from before the open (a glove still streaming to a host
that went away) are discarded once at open: only ``reset_input_buffer`` after open, never after
a write (on a pty that would also discard the command just written, protocol notes §10.8a).
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import logging
import os
import time
from typing import Any

from handeyed.clock import Clock
from handeyed.errors import DeviceInitError, DeviceIOError, DeviceUnsupported
from handeyed.glove.ports import DataCallback, Port
from handeyed.gloves import BAUD

log = logging.getLogger(__name__)

#: Bytes one wake-up of the reader takes from the device at most (a 16-bit record is 48).
READ_CHUNK = 4096
#: Command bytes the link holds while the device does not take them (a full output buffer on an
#: unplugged adapter); beyond it the link is lost. A command is a few bytes: never near it.
WRITE_BUFFER_LIMIT = 64 * 1024


class _FdLink:
    """One open serial device, read and written through its file descriptor on the loop."""

    def __init__(self, device: Any, on_data: DataCallback, clock: Clock, name: str) -> None:
        self._device = device
        self._fd: int = device.fileno()
        self._on_data = on_data
        self._time_ns = clock.time_ns
        self._name = name
        self._loop = asyncio.get_running_loop()
        self._pending = bytearray()  # what a write could not hand to the device yet
        self.lost: asyncio.Future[None] = self._loop.create_future()
        os.set_blocking(self._fd, False)
        self._loop.add_reader(self._fd, self._readable)

    def _readable(self) -> None:
        try:
            data = os.read(self._fd, READ_CHUNK)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as err:  # EIO: the pty's other end closed, the adapter was unplugged
            self._lose(err)
            return
        if not data:  # readable and empty: the device went away
            self._lose(None)
            return
        self._on_data(data, self._time_ns())

    def write(self, data: bytes) -> None:
        if self.lost.done():
            raise DeviceIOError(f"{self._name}: port is not open")
        if self._pending:
            self._queue(data)
            return
        try:
            n = os.write(self._fd, data)
        except (BlockingIOError, InterruptedError):
            n = 0
        except OSError as err:
            self._lose(err)
            raise DeviceIOError(f"{self._name}: write failed: {err}") from err
        if n < len(data):
            self._queue(data[n:])
            self._loop.add_writer(self._fd, self._writable)

    def _queue(self, data: bytes) -> None:
        if len(self._pending) + len(data) > WRITE_BUFFER_LIMIT:
            self._lose(None)
            raise DeviceIOError(
                f"{self._name}: the device has not taken {len(self._pending)} bytes of "
                "commands: treated as lost"
            )
        self._pending += data

    def _writable(self) -> None:
        try:
            n = os.write(self._fd, self._pending)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as err:
            self._lose(err)
            return
        del self._pending[:n]
        if not self._pending:
            self._loop.remove_writer(self._fd)

    def _lose(self, err: OSError | None) -> None:
        if self.lost.done():
            return
        if err is not None:
            log.info("%s: port lost: %s", self._name, err)
        self._loop.remove_reader(self._fd)
        self._loop.remove_writer(self._fd)
        self._pending.clear()
        with contextlib.suppress(Exception):
            self._device.close()
        self.lost.set_result(None)

    def close(self) -> None:
        self._lose(None)


def open_device(path: str, baud: int) -> Any:
    """The pyserial object of ``path`` (a device or pty; pyserial also takes a URL), open, 8N1 at
    ``baud``, reads not waiting (the call itself may block: run it off the loop). Raises what
    pyserial raises."""
    import serial

    return serial.serial_for_url(path, baudrate=baud, timeout=0, write_timeout=0)


def _has_fd(device: Any) -> bool:
    try:
        return isinstance(device.fileno(), int)
    except Exception:  # pyserial's URL handlers without one raise from fileno()
        return False


class SerialPort(Port):
    """A serial device (or pty) at ``path``, 8N1 at ``baud``."""

    def __init__(self, path: str, baud: int = BAUD) -> None:
        self.name = path
        self.path = path
        self.baud = baud

    async def open(self, on_data: DataCallback, clock: Clock) -> _FdLink:
        import serial

        loop = asyncio.get_running_loop()
        try:
            device = await loop.run_in_executor(None, open_device, self.path, self.baud)
        except (serial.SerialException, OSError, ValueError) as err:
            raise self._refusal(err) from err
        if not _has_fd(device):
            with contextlib.suppress(Exception):
                device.close()
            raise DeviceUnsupported(
                f"{self.name}: glove.port: this pyserial URL has no file descriptor to read "
                "on the event loop; give the device's path (e.g. /dev/ttyUSB0)",
                key="glove.port",
            )
        with contextlib.suppress(Exception):
            device.reset_input_buffer()
        return _FdLink(device, on_data, clock, self.name)

    def _refusal(self, err: BaseException) -> DeviceInitError:
        """What the driver is told when opening failed with ``err``: final (DeviceUnsupported)
        for a port the user may not open, else retryable."""
        if _denied(err) and not _just_appeared(self.path):
            return DeviceUnsupported(
                f"{self.name}: glove.port: permission denied: the user running handeyed "
                "must be in the port's group (usually dialout: sudo usermod -aG dialout "
                "$USER, then log in again)",
                key="glove.port",
            )
        return DeviceInitError(f"{self.name}: cannot open the serial port: {err}")


#: A device node younger than this (s) may still be getting its group and mode from udev: being
#: refused it is retried like an absent port, not final.
UDEV_GRACE_S = 5.0


def _just_appeared(path: str, now: float | None = None) -> bool:
    """Whether the node at ``path`` changed (was made, or had its owner or mode set) within
    :data:`UDEV_GRACE_S`."""
    try:
        changed = os.stat(path).st_ctime
    except OSError:
        return False
    return (time.time() if now is None else now) - changed < UDEV_GRACE_S


def _denied(err: BaseException) -> bool:
    """Whether opening failed for want of permission (pyserial wraps the OSError)."""
    seen: BaseException | None = err
    while seen is not None:
        if isinstance(seen, PermissionError) or getattr(seen, "errno", None) == errno.EACCES:
            return True
        seen = seen.__cause__ or seen.__context__
    return "Permission denied" in str(err)
