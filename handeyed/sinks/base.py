"""The sink interface: what consumes the stream of records and joint samples.

A sink receives every :class:`~handeyed.records.JointSample` (``on_sample``) and the
:class:`~handeyed.records.RawRecord` it was mapped from (``on_raw``), in that order, plus every
change of the glove link (``on_link``). ``open`` gets a :class:`SinkContext` once the glove has
answered; ``status`` says what the sink has done (it shows in the daemon's status); ``close`` ends
it. :class:`Sink` is the base class: override what you need, the rest does nothing.

A sink is *blocking* unless it says otherwise (``blocking = False``): it then runs on a thread of
its own behind a bounded queue, so however slow it is, it never stalls the stream or another
sink; what does not fit in its queue is dropped and counted. A non-blocking sink runs on the
event loop, inline, and must return at once (a Zenoh ``put`` with congestion control DROP does).

A sink class is built from its config table ``[outputs.NAME]``: its ``Options`` (a frozen
dataclass) lists the keys it takes, each checked like the rest of the config.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

from handeyed.clock import SYSTEM_CLOCK, Clock
from handeyed.records import JointSample, LinkState, RawRecord
from handeyed.transport.keys import Keys

if TYPE_CHECKING:
    from handeyed.glove import GloveInfo
    from handeyed.transport.session import ZenohSession


@dataclass(frozen=True, slots=True)
class SinkContext:
    """What a sink may need to open: the glove that answered, its keys, whether angles are
    filtered, the daemon's Zenoh session (``None`` when there is none) and the clock."""

    glove: GloveInfo
    keys: Keys
    filtered: bool
    zenoh: ZenohSession | None = None
    clock: Clock = SYSTEM_CLOCK


@dataclass(frozen=True, slots=True)
class NoOptions:
    """A sink that takes no keys besides ``enabled``."""


class Sink:
    """Base class of sinks. ``name`` is its ``[outputs.NAME]``; ``options`` its parsed table;
    ``queue_limit`` the records a blocking sink may fall behind (0: the fan-out's default)."""

    Options: ClassVar[type] = NoOptions
    #: True: run on a thread of its own behind a bounded queue (see the module docstring).
    blocking: ClassVar[bool] = True

    def __init__(self, name: str, options: Any = None, *, queue_limit: int = 0) -> None:
        self.name = name
        self.options = options if options is not None else self.Options()
        self.queue_limit = queue_limit

    def open(self, context: SinkContext) -> None:
        """Called once, on the loop, after the glove answered and before the first record."""

    def on_sample(self, sample: JointSample) -> None:
        """A record mapped to joint angles (called before :meth:`on_raw` of its record)."""

    def on_raw(self, record: RawRecord) -> None:
        """The raw record of the sample just given."""

    def on_link(self, state: LinkState) -> None:
        """The glove link changed state (stalled, disconnected, streaming again …)."""

    def status(self) -> dict[str, Any]:
        """What the sink reports in the daemon's status (JSON-able)."""
        return {}

    def close(self) -> None:
        """Called once at shutdown, after the last record."""
