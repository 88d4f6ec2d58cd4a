"""Injecting a :class:`~handeyed.soak.schedule.Fault`: each kind acts on the emulated glove,
the profile file, the control queryables, the subscriber or the router, never inside the
daemon. :meth:`Injector.inject` blocks for the fault's duration and returns what happened as an
:class:`~handeyed.soak.accounting.Injected`.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from handeyed.emulator.glove import EmulatedGlove
from handeyed.gloves import BAUD, BITS_PER_BYTE
from handeyed.soak.accounting import Injected
from handeyed.soak.rig import ProfileWriter, RouterProcess, Subscriber
from handeyed.soak.schedule import Fault
from handeyed.transport.keys import Keys

#: Bad requests of the ``control`` fault, each answered with an error reply by a healthy
#: daemon: (verb, payload). None of them may change what is streamed.
BAD_CONTROL: tuple[tuple[str, bytes], ...] = (
    ("gain", b"\xff\xfe\x00 not json"),
    ("gain", b'{"joint": "no_such_joint", "gain": 1.0}'),
    ("gain", b'{"joint": "index_mcp", "gain": "NaN"}'),
    ("gain", b'{"joint": "index_mcp", "gain": 1e308}'),
    ("gain", b'{"joint": "index_mcp", "gain": 1.0, "extra": [1, 2]}'),
    ("profile", b'{"name": "../../etc/passwd"}'),
    ("profile", b'{"name": 42}'),
    ("profile", b"[]"),
    ("profile/delete", b'{"name": "/"}'),
    ("reload", b'{"unexpected": true}'),
    ("calibrate/capture", b'{"pose": 3.5}'),
    ("gain", b"{" * 20000),
)

#: How long a control request may take to be refused, s.
CONTROL_TIMEOUT_S = 5.0


class Injector:
    """Injects faults into the soak's parts. ``query(key, payload)`` asks the daemon (a Zenoh
    get: ``[(ok, body)]``); ``stop`` cuts a fault's wait short when the soak is interrupted."""

    def __init__(
        self,
        *,
        glove: EmulatedGlove,
        keys: Keys,
        writer: ProfileWriter,
        subscriber: Subscriber,
        router: RouterProcess | None,
        query: Callable[[str, bytes], list[tuple[bool, bytes]]],
        stop: threading.Event,
        seed: int = 0,
    ) -> None:
        self.glove = glove
        self.keys = keys
        self.writer = writer
        self.subscriber = subscriber
        self.router = router
        self.query = query
        self.stop = stop
        self._rng = np.random.default_rng(seed)
        self._control_round = 0

    def inject(self, fault: Fault) -> Injected:
        start = time.time_ns()
        injected = Injected(fault, start, start)
        act: Callable[[Fault, Injected], None] = getattr(self, "_" + fault.kind)
        act(fault, injected)
        if injected.end_ns == start:
            injected.end_ns = time.time_ns()
        return injected

    def _hold(self, fault: Fault) -> None:
        self.stop.wait(fault.duration_s)

    # -- the glove's line ----------------------------------------------------------------------

    def _garbage(self, fault: Fault, injected: Injected) -> None:
        n = fault.param("bytes")
        self.glove.inject(self._rng.integers(0, 256, n, dtype=np.uint8).tobytes())
        # The burst occupies the line for its length at 115200 baud.
        injected.end_ns = injected.start_ns + round(n * BITS_PER_BYTE * 1e9 / BAUD)

    def _drop(self, fault: Fault, injected: Injected) -> None:
        self.glove.drop_next_bytes(fault.param("bytes"))

    def _stall(self, fault: Fault, injected: Injected) -> None:
        self.glove.stall(fault.duration_s)
        self._hold(fault)

    def _unplug(self, fault: Fault, injected: Injected) -> None:
        self.glove.unplug()
        self._hold(fault)
        self.glove.replug()

    def _disconnect(self, fault: Fault, injected: Injected) -> None:
        self.glove.disconnect()
        self._hold(fault)
        self.glove.reconnect()

    # -- files and requests --------------------------------------------------------------------

    def _profile(self, fault: Fault, injected: Injected) -> None:
        injected.profile_id = self.writer.write_good()

    def _broken_profile(self, fault: Fault, injected: Injected) -> None:
        self.writer.write_broken()

    def _control(self, fault: Fault, injected: Injected) -> None:
        for verb, payload in BAD_CONTROL:
            key = self.keys.control(verb)
            replies = self.query(key, payload)
            problem = _refusal_problem(replies)
            if problem is not None:
                injected.problems.append(f"control/{verb} {payload[:40]!r}: {problem}")
        self._control_round += 1

    # -- the transport -------------------------------------------------------------------------

    def _subscriber(self, fault: Fault, injected: Injected) -> None:
        self.subscriber.leave()
        injected.cut_after_ns = self.subscriber.recorder.last_t_ns()
        self._hold(fault)
        self.subscriber.join()

    def _router(self, fault: Fault, injected: Injected) -> None:
        if self.router is None:
            injected.problems.append("no router: the daemon is not in client mode")
            return
        self.router.kill()
        injected.cut_after_ns = self.subscriber.recorder.last_t_ns()
        self._hold(fault)
        self.router.start()


def _refusal_problem(replies: list[tuple[bool, bytes]]) -> str | None:
    """Why ``replies`` are not one clean refusal (an error reply with a reason), or None."""
    if len(replies) != 1:
        return f"{len(replies)} replies (expected one refusal)"
    ok, body = replies[0]
    if ok:
        return f"accepted: {body[:80]!r}"
    try:
        reason: Any = json.loads(body).get("error")
    except (ValueError, AttributeError):
        return f"an error reply that is not JSON: {body[:80]!r}"
    if not isinstance(reason, str) or not reason:
        return "an error reply without a reason"
    if reason.startswith("internal error"):
        return f"the daemon failed: {reason}"
    return None
