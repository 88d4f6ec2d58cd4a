"""The poll schedule: ``G`` on absolute deadlines, driven by the event loop's timers.

Slot ``k`` is due at ``t0 + k × period`` (loop time, s): no drift, however late one poll was.
One poll is outstanding at a time (the glove answers in order). When it is answered (a record,
or a damaged frame the codec reports at once) or left unanswered for ``reply_timeout_s``, the
next slot is the one whose window ``[deadline, deadline + period)`` the loop is in or before: a
poll that is a little late still serves its slot; a slot whose whole window has passed is
skipped and counted in :attr:`PollSchedule.missed_slots`, never made up with a burst.

Nothing here is a task, a future or an ``asyncio.wait``: each slot is one ``call_at`` timer and
each poll one reply-timeout timer, both plain callbacks, so a record costs the loop two timer
handles and no task switch. The schedule survives reconnects: :meth:`resume` on a new link
continues at the next slot of the same grid.
"""

from __future__ import annotations

import asyncio
import math
from collections import deque
from collections.abc import Callable

#: How early the poll timer is set before each deadline (half the selector's 1 ms granularity).
TIMER_LEAD_S = 0.0005
#: Poll send times kept for :attr:`PollSchedule.lateness_s`.
LATENESS_KEPT = 4096


class PollSchedule:
    """One poll per slot of a fixed grid (``period_s``, loop time); see the module docstring.

    :meth:`resume` starts it on a link with that link's ``send`` and ``on_silence``;
    :meth:`answered` is called when the outstanding poll's reply came; :meth:`stop` when the
    link is gone.
    """

    def __init__(
        self, loop: asyncio.AbstractEventLoop, period_s: float, reply_timeout_s: float
    ) -> None:
        self._loop = loop
        self.period_s = period_s
        self.reply_timeout_s = reply_timeout_s
        self._send: Callable[[], bool] = lambda: False
        self._on_silence: Callable[[], None] = lambda: None
        self._t0: float | None = None
        self._k = 0  # the slot being waited for, or whose poll is outstanding
        self._last_slot: int | None = None
        self._deadline = 0.0
        self._outstanding = False
        self._timer: asyncio.TimerHandle | None = None
        self.missed_slots = 0
        #: How late each recent poll left after its deadline, s (negative: just before it).
        self.lateness_s: deque[float] = deque(maxlen=LATENESS_KEPT)

    def resume(self, send: Callable[[], bool], on_silence: Callable[[], None]) -> None:
        """Start polling on a link: at once the first time, else at the grid's next slot.

        ``send()`` sends one poll and returns False when it could not (the port is gone: the
        schedule stops until the next resume); ``on_silence()`` is called when a poll was left
        unanswered for ``reply_timeout_s``, before the next slot is scheduled.
        """
        self.stop()
        self._send, self._on_silence = send, on_silence
        now = self._loop.time()
        if self._t0 is None:  # the first slot is now: its poll leaves on time too
            self._t0 = now + TIMER_LEAD_S
        if self._last_slot is None:
            self._k = 0
        else:
            self._k = math.floor((now - self._t0) / self.period_s) + 1
        self._arm_slot()

    def stop(self) -> None:
        """No more polls until :meth:`resume` (the link is lost, or the driver closes)."""
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        self._outstanding = False

    def answered(self) -> bool:
        """The outstanding poll was answered (or reported damaged): schedule the next slot.
        False when no poll was outstanding (a reply that came after its timeout)."""
        if not self._outstanding:
            return False
        self._outstanding = False
        if self._timer is not None:
            self._timer.cancel()
        self._next_slot()
        return True

    # -- timers ----------------------------------------------------------------------------------

    def _arm_slot(self) -> None:
        assert self._t0 is not None
        self._deadline = self._t0 + self._k * self.period_s
        # The selector rounds its timeout up to whole ms, so a timer fires 0..1 ms late; aiming
        # half a ms early centres the send on the deadline (±0.5 ms).
        self._timer = self._loop.call_at(self._deadline - TIMER_LEAD_S, self._slot)

    def _slot(self) -> None:
        self._timer = None
        self._last_slot = self._k
        if not self._send():
            return  # the port is gone: stopped until the next resume
        loop = self._loop
        now = loop.time()
        self.lateness_s.append(now - self._deadline)
        self._outstanding = True
        self._timer = loop.call_at(now + self.reply_timeout_s, self._silence)

    def _silence(self) -> None:
        self._timer = None
        if not self._outstanding:
            return
        self._outstanding = False
        self._on_silence()
        self._next_slot()

    def _next_slot(self) -> None:
        assert self._t0 is not None
        current = math.floor((self._loop.time() - self._t0) / self.period_s)
        nxt = max(self._k + 1, current)
        self.missed_slots += nxt - self._k - 1
        self._k = nxt
        self._arm_slot()
