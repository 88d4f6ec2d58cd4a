"""The soak's bookkeeping, without I/O: every seq the subscriber saw, every fault injected, and
what the gaps between them mean.

:class:`SeqRecorder` is the subscriber's callback: it keeps the ``seq``, ``t_ns`` (the daemon's
wall clock when the record was read) and arrival time (wall ns) of every joints record, and the
first arrival of each calibration id. :func:`account` then finds every gap in ``seq`` and
attributes it to the declared lossy fault whose loss window holds it: the record before the gap was
read no earlier than the window opens, the record after it no later than it closes (every
missing record lies inside). A gap no window holds was lost silently.
"""

from __future__ import annotations

import json
import threading
import time
from array import array
from bisect import bisect_left
from dataclasses import dataclass, field

from handeyed.soak.schedule import BEFORE_S, Fault

NS = 1_000_000_000


class SeqRecorder:
    """Call with each joints payload (on Zenoh's thread: parse, append, nothing else).

    ``seq``, ``t_ns`` and ``rx_ns`` are parallel arrays (8 bytes each per record, so a 30-minute
    run at 100 Hz stays a few MB); ``first_rx_by_calibration`` the arrival of the first record
    of each calibration id; ``out_of_order`` records whose seq did not increase.
    """

    def __init__(self) -> None:
        self.seq = array("q")
        self.t_ns = array("q")
        self.rx_ns = array("q")
        self.first_rx_by_calibration: dict[str, int] = {}
        self.out_of_order = 0
        self.undecodable = 0
        self._lock = threading.Lock()
        self._arrived = threading.Condition(self._lock)

    def __call__(self, payload: bytes) -> None:
        rx = time.time_ns()
        try:
            msg = json.loads(payload)
            seq, t_ns, calibration = int(msg["seq"]), int(msg["t_ns"]), str(msg["calibration"])
        except (ValueError, KeyError, TypeError):
            with self._lock:
                self.undecodable += 1
            return
        with self._arrived:
            if self.seq and seq <= self.seq[-1]:
                self.out_of_order += 1
                return
            self.seq.append(seq)
            self.t_ns.append(t_ns)
            self.rx_ns.append(rx)
            self.first_rx_by_calibration.setdefault(calibration, rx)
            self._arrived.notify_all()

    def count(self) -> int:
        with self._lock:
            return len(self.seq)

    def last_t_ns(self) -> int | None:
        """The read time (``t_ns``) of the last record that arrived, None before any."""
        with self._lock:
            return self.t_ns[-1] if self.t_ns else None

    def wait_count(self, n: int, timeout_s: float) -> bool:
        """Wait until ``n`` records have arrived in all; False after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        with self._arrived:
            while len(self.seq) < n:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._arrived.wait(left)
        return True

    def wait_after(self, wall_ns: int, timeout_s: float) -> bool:
        """Wait for a record that arrives after ``wall_ns``; False after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        with self._arrived:
            while not self.rx_ns or self.rx_ns[-1] <= wall_ns:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._arrived.wait(left)
        return True

    def snapshot(self) -> tuple[array[int], array[int], array[int], dict[str, int]]:
        with self._lock:
            return (array("q", self.seq), array("q", self.t_ns), array("q", self.rx_ns),
                    dict(self.first_rx_by_calibration))  # fmt: skip


@dataclass
class Injected:
    """A fault as it was injected: wall ns it began and ended, ``profile_id`` the id a good
    profile rewrite wrote, ``problems`` what went wrong injecting it (a control payload that was
    not refused, a router that did not come back)."""

    fault: Fault
    start_ns: int
    end_ns: int
    profile_id: str | None = None
    problems: list[str] = field(default_factory=list)
    #: For a fault between the daemon and the subscriber: the read time of the last record
    #: the subscriber had when the link was cut. Everything after it that was still in flight
    #: is that fault's loss, however long it had been under way (a loaded machine).
    cut_after_ns: int | None = None

    def window_ns(self) -> tuple[int, int]:
        """The declared loss window, wall ns (see :mod:`handeyed.soak.schedule`)."""
        after_ns = round(self.fault.allowance_s * NS)
        opens = self.start_ns - round(BEFORE_S * NS)
        if self.cut_after_ns is not None:
            opens = min(opens, self.cut_after_ns)
        return (opens, self.end_ns + after_ns)


@dataclass(frozen=True, slots=True)
class Gap:
    """Records ``after_seq + 1 … before_seq − 1`` never arrived; ``after_t_ns`` and
    ``before_t_ns`` are the read times of the records around them; ``fault`` the index of the
    injected fault that accounts for it, or None (lost silently)."""

    after_seq: int
    before_seq: int
    after_t_ns: int
    before_t_ns: int
    fault: int | None

    @property
    def lost(self) -> int:
        return self.before_seq - self.after_seq - 1


@dataclass
class Accounting:
    """What the gaps mean. ``recovery_s[i]`` is fault i's end → the first record after it at the
    subscriber (for a good profile rewrite: the first record with the new id), s, or None when
    none came."""

    gaps: list[Gap]
    recovery_s: list[float | None]

    @property
    def silent(self) -> list[Gap]:
        return [g for g in self.gaps if g.fault is None]

    def lost_by(self, sides: set[str], injected: list[Injected]) -> int:
        """Records lost in gaps attributed to faults on these sides."""
        return sum(
            g.lost
            for g in self.gaps
            if g.fault is not None and injected[g.fault].fault.spec.side in sides
        )


def find_gaps(seq: array[int], t_ns: array[int]) -> list[tuple[int, int, int, int]]:
    """Every ``(after_seq, before_seq, after_t_ns, before_t_ns)`` where ``seq`` skips."""
    return [(seq[i - 1], seq[i], t_ns[i - 1], t_ns[i])
            for i in range(1, len(seq)) if seq[i] != seq[i - 1] + 1]  # fmt: skip


def account(
    seq: array[int],
    t_ns: array[int],
    rx_ns: array[int],
    first_rx_by_calibration: dict[str, int],
    injected: list[Injected],
) -> Accounting:
    """Attribute every gap to a declared fault's window, and time each fault's recovery."""
    windows = [(i, *inj.window_ns()) for i, inj in enumerate(injected)
               if inj.fault.declared and inj.fault.spec.side != "none"]  # fmt: skip
    gaps = []
    for after, before, t_after, t_before in find_gaps(seq, t_ns):
        owner = next((i for i, lo, hi in windows if lo <= t_after and t_before <= hi), None)
        gaps.append(Gap(after, before, t_after, t_before, owner))
    recovery: list[float | None] = []
    for inj in injected:
        if inj.profile_id is not None:
            seen = first_rx_by_calibration.get(inj.profile_id)
            recovery.append(None if seen is None else max(0, seen - inj.end_ns) / NS)
            continue
        k = bisect_left(rx_ns, inj.end_ns)
        recovery.append(None if k >= len(rx_ns) else (rx_ns[k] - inj.end_ns) / NS)
    return Accounting(gaps, recovery)
