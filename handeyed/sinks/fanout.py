"""Fan the stream out to every sink, so that no sink can stall the stream or another sink.

:class:`SinkSet` calls each non-blocking sink inline (an exception is caught, counted and
logged, never raised into the stream) and hands each blocking sink's records to its own worker
thread through a bounded queue (what does not fit is dropped, counted and shown in ``status``).
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Sequence
from typing import Any

from handeyed.records import JointSample, LinkState, RawRecord
from handeyed.sinks.base import Sink, SinkContext

log = logging.getLogger(__name__)

#: Records a blocking sink may fall behind before the newest are dropped (10 s at 100 Hz).
QUEUE_LIMIT = 1000
#: Log a sink's errors the first time and then every this many.
ERROR_LOG_EVERY = 1000


class _Entry:
    """One sink and its counters."""

    def __init__(self, sink: Sink) -> None:
        self.sink = sink
        self.delivered = 0
        self.errors = 0
        self.dropped = 0
        self.last_error: str | None = None
        self.opened = False
        self.failed: str | None = None  # open failed: the sink gets nothing

    def error(self, err: BaseException, where: str) -> None:
        self.errors += 1
        self.last_error = f"{where}: {type(err).__name__}: {err}"
        if self.errors == 1 or self.errors % ERROR_LOG_EVERY == 0:
            log.error("output %s failed in %s (%d so far): %s", self.sink.name, where,
                      self.errors, err, exc_info=self.errors == 1)  # fmt: skip

    def deliver(self, item: tuple[JointSample, RawRecord] | LinkState) -> None:
        sink = self.sink
        try:
            if isinstance(item, LinkState):
                sink.on_link(item)
                return
            sample, raw = item
            sink.on_sample(sample)
            sink.on_raw(raw)
            self.delivered += 1
        except Exception as err:  # a broken sink must not break the stream
            self.error(err, "on_link" if isinstance(item, LinkState) else "on_sample/on_raw")


class _Worker:
    """A blocking sink's thread and its bounded queue (the newest records are dropped when
    it is full; a link change always gets in)."""

    def __init__(self, entry: _Entry, limit: int) -> None:
        self.entry = entry
        self.limit = limit
        self._items: deque[Any] = deque()
        self._cond = threading.Condition()
        self._stopping = False
        self.thread = threading.Thread(target=self._run, name=f"handeyed-sink-{entry.sink.name}",
                                       daemon=True)  # fmt: skip

    def put(self, item: Any, *, force: bool = False) -> None:
        with self._cond:
            if len(self._items) >= self.limit and not force:
                self.entry.dropped += 1
                return
            self._items.append(item)
            self._cond.notify()

    def stop(self) -> None:
        """Ask the worker to drain what is queued and end."""
        with self._cond:
            self._stopping = True
            self._cond.notify()

    def join(self, timeout_s: float) -> bool:
        """Wait for the worker to end; True if it did. If not, what is still queued is
        dropped (and counted), so that it ends once the sink returns."""
        self.thread.join(timeout_s)
        if not self.thread.is_alive():
            return True
        with self._cond:
            self.entry.dropped += sum(1 for item in self._items if not isinstance(item, LinkState))
            self._items.clear()
        return False

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._items and not self._stopping:
                    self._cond.wait()
                if not self._items:
                    return
                item = self._items.popleft()
            self.entry.deliver(item)


def _queue_limit(sink: Sink) -> int:
    """How many records a blocking ``sink`` may fall behind: its own limit, or QUEUE_LIMIT."""
    return sink.queue_limit or QUEUE_LIMIT


class SinkSet:
    """Every configured sink, fed from the stream (see the module docstring)."""

    def __init__(self, sinks: Sequence[Sink]) -> None:
        names = [s.name for s in sinks]
        if len(set(names)) != len(names):
            raise ValueError(f"sink names repeat: {names}")
        self._entries = [_Entry(s) for s in sinks]
        self._inline: list[_Entry] = []
        self._workers: list[_Worker] = []

    @property
    def sinks(self) -> tuple[Sink, ...]:
        return tuple(e.sink for e in self._entries)

    def open(self, context: SinkContext) -> None:
        """Open every sink; one that fails to open is reported in status and gets nothing."""
        for entry in self._entries:
            try:
                entry.sink.open(context)
            except Exception as err:
                entry.failed = f"{type(err).__name__}: {err}"
                log.error("output %s could not be opened, skipped: %s", entry.sink.name, err)
                continue
            entry.opened = True
            if entry.sink.blocking:
                worker = _Worker(entry, _queue_limit(entry.sink))
                worker.thread.start()
                self._workers.append(worker)
            else:
                self._inline.append(entry)

    def on_record(self, sample: JointSample, raw: RawRecord) -> None:
        """One record of the stream (the hot path: inline sinks, then a queue put each)."""
        item = (sample, raw)
        for entry in self._inline:
            entry.deliver(item)
        for worker in self._workers:
            worker.put(item)

    def on_link(self, state: LinkState) -> None:
        for entry in self._inline:
            entry.deliver(state)
        for worker in self._workers:
            worker.put(state, force=True)

    def status(self) -> dict[str, dict[str, Any]]:
        """Per sink: delivered, dropped, errors, the last error, and the sink's own status."""
        out: dict[str, dict[str, Any]] = {}
        for e in self._entries:
            try:
                own = e.sink.status()
            except Exception as err:
                own = {"status_error": str(err)}
            out[e.sink.name] = {
                "blocking": e.sink.blocking,
                "queue": _queue_limit(e.sink) if e.sink.blocking else None,
                "delivered": e.delivered,
                "dropped": e.dropped,
                "errors": e.errors,
                "last_error": e.last_error,
                "failed": e.failed,
                **own,
            }
        return out

    def close(self, timeout_s: float = 1.5) -> None:
        """Drain the blocking sinks (each within ``timeout_s``), then close every sink that was
        opened (idempotent)."""
        deadline = time.monotonic() + timeout_s
        for worker in self._workers:
            worker.stop()
        for worker in self._workers:
            if not worker.join(max(0.0, deadline - time.monotonic())):
                # Its close() below runs while the sink is still inside a call: for a sink
                # blocked on something, that is the way to let it go.
                log.warning("output %s did not drain within %.1f s; closing it anyway",
                            worker.entry.sink.name, timeout_s)  # fmt: skip
        for entry in self._entries:
            if not entry.opened:
                continue
            entry.opened = False
            try:
                entry.sink.close()
            except Exception as err:
                log.warning("output %s failed to close: %s", entry.sink.name, err)
        self._inline, self._workers = [], []
