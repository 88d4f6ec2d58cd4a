"""A pseudo-terminal that stands in for the glove's serial port, and a line pacer.

:class:`PtyPort` owns both ends of an ``os.openpty()`` pair: the host opens the slave by name
(``.path``, or the optional ``link`` symlink), the emulator reads and writes the master. The
emulator keeps its own slave fd open on purpose: when the host closes its side, a master with no
open slave fails every read with ``EIO`` (protocol notes §10.8b), and keeping one open avoids it.

Host-side ``tcflush(TCIFLUSH/TCIOFLUSH)`` (pyserial's ``reset_input_buffer`` /
``reset_output_buffer``) discards bytes that are still in the pty buffer: bytes the emulator
has written but the host has not read yet, and, right after a host ``write()``, command bytes
the emulator has not read yet (§10.8a). A host that flushes right after writing a command loses
it here; that is the host's problem (pyserial's ``flush()`` is only ``tcdrain`` and is safe).

:class:`LinePacer` models the wire: at ``baud`` with 10 bits per byte (8N1), a byte takes
``10 / baud`` s. Each queued message is delivered to the master when its last byte would have
arrived at the host, in chunks of at most ``chunk`` bytes, so a long record arrives in pieces
as it would from a UART.
"""

from __future__ import annotations

import contextlib
import errno
import os
import termios
import tty
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from handeyed.errors import DeviceIOError
from handeyed.gloves import BITS_PER_BYTE


class PtyPort:
    """Both ends of a pty in raw mode; ``path`` is the slave's device name.

    ``link``, when given, is a symlink created (or replaced) to point at the slave, so a host
    can be configured with a stable name across :meth:`reopen`.
    """

    def __init__(self, link: str | os.PathLike[str] | None = None) -> None:
        self.link = Path(link) if link is not None else None
        self.master = -1
        self.slave = -1
        self.path = ""
        self._open()

    def _open(self) -> None:
        master, slave = os.openpty()
        try:
            # Raw mode on the slave: no echo, no CR/LF translation, no signals from 0x03.
            tty.setraw(slave, termios.TCSANOW)
            os.set_blocking(master, False)
            path = os.ttyname(slave)
            if self.link is not None:
                self._make_link(path)
        except BaseException:
            os.close(master)
            os.close(slave)
            raise
        self.master, self.slave, self.path = master, slave, path

    def _make_link(self, target: str) -> None:
        assert self.link is not None
        tmp = self.link.with_name(self.link.name + ".tmp")
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        try:
            os.symlink(target, tmp)
            os.replace(tmp, self.link)  # atomic: a host never sees the link missing
        except OSError as err:
            raise DeviceIOError(f"cannot create link {self.link} -> {target}: {err}") from err

    @property
    def is_open(self) -> bool:
        return self.master >= 0

    def close(self) -> None:
        """Close both fds and remove the link (the port disappears). Idempotent."""
        for fd in (self.master, self.slave):
            if fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self.master = self.slave = -1
        if self.link is not None and self.link.is_symlink():
            with contextlib.suppress(OSError):
                self.link.unlink()

    def reopen(self) -> None:
        """Open a new pty (a new ``path``) and point ``link`` at it."""
        self.close()
        self._open()

    def read(self, n: int = 4096) -> bytes:
        """Bytes the host wrote, ``b""`` when none are pending (non-blocking)."""
        try:
            return os.read(self.master, n)
        except BlockingIOError:
            return b""
        except OSError as err:
            if err.errno == errno.EIO:  # no slave open: nothing to read, not fatal
                return b""
            raise

    def write(self, data: bytes) -> int:
        """Write what fits into the pty buffer; returns the count written (non-blocking)."""
        try:
            return os.write(self.master, data)
        except BlockingIOError:
            return 0
        except OSError as err:
            if err.errno == errno.EIO:
                return 0
            raise


@dataclass(slots=True)
class _Chunk:
    data: bytes
    due_ns: int  # monotonic time at which the chunk's last byte reaches the host
    on_sent: Callable[[int], None] | None = None  # run with the wall ns once written


class LinePacer:
    """Queues output and releases it at the line rate (monotonic ns clock).

    ``send(data, ready_ns)`` schedules ``data`` to start no earlier than ``ready_ns`` (when the
    glove has finished sampling) and no earlier than the end of the previous message; it returns
    the time its last byte arrives. With ``paced=False`` everything is due immediately.
    """

    def __init__(self, baud: int = 115200, *, paced: bool = True, chunk: int = 32) -> None:
        self.byte_ns = BITS_PER_BYTE * 1_000_000_000 / baud
        self.paced = paced
        self.chunk = chunk
        self.line_free_ns = 0
        self._queue: deque[_Chunk] = deque()

    def send(self, data: bytes, ready_ns: int, on_sent: Callable[[int], None] | None = None) -> int:
        """Queue ``data``; ``on_sent(wall_ns)`` runs once its last byte is written."""
        if not data:
            return ready_ns
        if not self.paced:
            self._queue.append(_Chunk(bytes(data), 0, on_sent))
            return ready_ns
        start = max(ready_ns, self.line_free_ns)
        for i in range(0, len(data), self.chunk):
            piece = data[i : i + self.chunk]
            end = start + round((i + len(piece)) * self.byte_ns)
            last = i + self.chunk >= len(data)
            self._queue.append(_Chunk(piece, end, on_sent if last else None))
        self.line_free_ns = start + round(len(data) * self.byte_ns)
        return self.line_free_ns

    def busy_until(self, now_ns: int) -> int:
        """When the line (and so the glove, which samples then sends) is next free."""
        return max(now_ns, self.line_free_ns)

    def next_due(self) -> int | None:
        """Monotonic ns of the next chunk to write, or ``None`` when idle."""
        return self._queue[0].due_ns if self._queue else None

    def pending(self) -> int:
        return sum(len(c.data) for c in self._queue)

    def pop_due(self, now_ns: int) -> list[_Chunk]:
        """Chunks whose time has come, in order."""
        out = []
        while self._queue and self._queue[0].due_ns <= now_ns:
            out.append(self._queue.popleft())
        return out

    def clear(self) -> None:
        """Drop everything queued (Ctrl-C, restart, disconnect)."""
        self._queue.clear()
