"""Sinks that exist only for the tests: named in a config table, never in the daemon's code."""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any

from handeyed.sinks import Sink

#: Every CountingSink made, so a test can look at what it received.
MADE: list[CountingSink] = []


@dataclass(frozen=True, slots=True)
class CountingOptions:
    label: str = ""


class CountingSink(Sink):
    """Keeps the seq of every sample and record it gets (a blocking sink: its own thread)."""

    Options = CountingOptions

    def __init__(self, name: str, options: Any = None, **kw: Any) -> None:
        super().__init__(name, options, **kw)
        self.samples: list[int] = []
        self.raws: list[int] = []
        self.links: list[str] = []
        self.opened_with: Any = None
        self.closed = False
        MADE.append(self)

    def open(self, context: Any) -> None:
        self.opened_with = context

    def on_sample(self, sample: Any) -> None:
        self.samples.append(sample.seq)

    def on_raw(self, record: Any) -> None:
        self.raws.append(record.seq)

    def on_link(self, state: Any) -> None:
        self.links.append(state.value)

    def status(self) -> dict[str, Any]:
        return {"label": self.options.label, "samples": len(self.samples)}

    def close(self) -> None:
        self.closed = True


class RaisingSink(Sink):
    """Raises on every sample, inline on the loop."""

    blocking = False

    def on_sample(self, sample: Any) -> None:
        raise RuntimeError(f"broken sink at seq {sample.seq}")


@dataclass(frozen=True, slots=True)
class BlockingOptions:
    block_s: float = 60.0


class BlockingSink(Sink):
    """Blocks in its first sample for ``block_s`` seconds (or until closed)."""

    Options = BlockingOptions

    def __init__(self, name: str, options: Any = None, **kw: Any) -> None:
        super().__init__(name, options, **kw)
        self._release = threading.Event()

    def on_sample(self, sample: Any) -> None:
        self._release.wait(self.options.block_s)

    def close(self) -> None:
        self._release.set()


class FailingToOpenSink(Sink):
    blocking = False

    def open(self, context: Any) -> None:
        raise OSError("no such device")
