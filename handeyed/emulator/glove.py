"""An emulated CyberGlove served on a real pseudo-terminal.

:class:`EmulatedGlove` is a :class:`~handeyed.emulator.device.GloveDevice` whose line is a pty:
one background thread runs a ``select`` loop over the pty master and a wake pipe, feeds what
the host writes to the device and writes what the device sends, when the line would deliver
it. A host opens :attr:`EmulatedGlove.path` (or the ``link`` symlink) like any serial port,
which is how third-party CyberGlove drivers can be run against it.

:meth:`~EmulatedGlove.disconnect` and :meth:`~EmulatedGlove.reconnect` make the port vanish and
come back (a pulled USB adapter); the other test hooks are the device's.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import os
import select
import threading

from handeyed.emulator.device import TRUTH_CAPACITY, EmittedRecord, GloveDevice
from handeyed.emulator.motion import MotionGenerator
from handeyed.emulator.pty import PtyPort
from handeyed.emulator.subject import Subject
from handeyed.errors import ProtocolUsageError

log = logging.getLogger(__name__)

__all__ = ["EmittedRecord", "EmulatedGlove"]


class EmulatedGlove(GloveDevice):
    """A CyberGlove on a pty; use as a context manager (or call :meth:`close`).

    ``link`` is an optional symlink path to the pty; the other arguments are
    :class:`~handeyed.emulator.device.GloveDevice`'s (the clock is the system's).
    """

    def __init__(
        self,
        model: str = "cg2-22",
        subject: Subject | None = None,
        *,
        motion: MotionGenerator | None = None,
        link: str | os.PathLike[str] | None = None,
        paced: bool = True,
        seed: int = 0,
        truth_capacity: int = TRUTH_CAPACITY,
    ) -> None:
        super().__init__(model, subject, motion=motion, paced=paced, seed=seed,
                         truth_capacity=truth_capacity)  # fmt: skip
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        self._closing = False
        try:
            self._port = PtyPort(link)
        except BaseException:
            os.close(self._wake_r)
            os.close(self._wake_w)
            raise
        self._thread = threading.Thread(target=self._serve, name=f"emulated-{model}", daemon=True)

    @property
    def path(self) -> str:
        """The pty slave device name (changes across :meth:`disconnect`/:meth:`reconnect`)."""
        return self._port.path

    @property
    def link(self) -> str | None:
        return str(self._port.link) if self._port.link is not None else None

    @property
    def port(self) -> str:
        """What a host should open: the link when there is one, else the pty path."""
        return self.link or self.path

    def start(self) -> EmulatedGlove:
        """Start serving (the pty exists from construction; the glove answers from now on)."""
        with self._lock:
            if self._closing:
                raise ProtocolUsageError("EmulatedGlove: start() after close()")
            if not self._thread.is_alive() and self._thread.ident is None:
                self._thread.start()
        return self

    def __enter__(self) -> EmulatedGlove:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Stop the thread and close every fd and the link. Idempotent."""
        with self._lock:
            if self._closing:
                return
            self._closing = True
        self._wake()
        if self._thread.ident is not None:
            self._thread.join(timeout=5.0)
        with self._lock:
            self._port.close()
            for fd in (self._wake_r, self._wake_w):
                with contextlib.suppress(OSError):
                    os.close(fd)

    def disconnect(self) -> None:
        """The port disappears: close the pty (and remove the link). Streams stop."""
        with self._lock:
            self._port.close()
            self._line_lost()
        self._wake()

    def reconnect(self) -> None:
        """A new pty appears, at the same ``link`` path (the pty name itself changes)."""
        with self._lock:
            if not self._port.is_open:
                self._port.reopen()
        self._wake()

    # -- the transport ---------------------------------------------------------------------------

    def _wake(self) -> None:
        with contextlib.suppress(OSError):
            os.write(self._wake_w, b"\0")

    def _write(self, data: bytes) -> int:
        return self._port.write(data)

    def _link_up(self) -> bool:
        return self._port.is_open

    def _serve(self) -> None:
        try:
            while True:
                with self._lock:
                    if self._closing:
                        return
                    fds = [self._wake_r]
                    if self._port.is_open:
                        fds.append(self._port.master)
                    timeout = self._timeout(self.clock.monotonic_ns())
                try:
                    readable, _, _ = select.select(fds, [], [], timeout)
                except OSError as err:
                    if err.errno != errno.EBADF:
                        raise
                    continue  # the pty was closed under the select (disconnect): look again
                with self._lock:
                    if self._closing:
                        return
                    if self._wake_r in readable:
                        with contextlib.suppress(OSError):
                            os.read(self._wake_r, 4096)
                    now = self.clock.monotonic_ns()
                    if self._port.is_open and self._port.master in readable:
                        data = self._port.read()
                        if data:
                            self._on_input(data, now)
                    self._tick(self.clock.monotonic_ns())
        except Exception:  # a bug here must be loud, not a silently dead glove
            log.exception("emulated glove loop crashed")
            raise
