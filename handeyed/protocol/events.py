"""What :class:`~handeyed.protocol.host.HostCodec` hands back: events named after protocol nouns.

Data records are :class:`handeyed.records.RawRecord`; everything else is one of the small frozen
dataclasses here, or the :data:`NEED_DATA` sentinel (feed more bytes).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final, TypeAlias

from handeyed.protocol.commands import Command
from handeyed.records import RawRecord


class _NeedData:
    """The type of :data:`NEED_DATA` (a single instance, compared with ``is``)."""

    _instance: _NeedData | None = None

    def __new__(cls) -> _NeedData:
        if cls._instance is None:
            cls._instance = super().__new__(cls)
        return cls._instance

    def __repr__(self) -> str:
        return "NEED_DATA"

    def __reduce__(self) -> str:
        return "NEED_DATA"


#: Returned by ``next_event()`` when the buffered bytes hold no complete event.
NEED_DATA: Final = _NeedData()


@dataclass(frozen=True, slots=True)
class Reply:
    """The glove answered ``command``.

    ``payload`` is the value bytes of a query (``?S`` → ``b"\\x16"``), ``b""`` for a set
    acknowledgement or a control echo, the raw text between the echo and the NUL for text
    queries (``?i`` → ``b" \\r\\nCG..."``) and level-one commands, and the whole reply text up to
    the NUL for ASCII commands (which echo themselves).
    """

    command: Command
    payload: bytes


@dataclass(frozen=True, slots=True)
class ErrorReply:
    """The glove answered ``command`` with an error: ``code`` is the letter after ``e``
    (``"?"`` unknown command, ``"n"`` too many numbers, ``"y"`` sync too fast, ``"s"``, ``"g"``)."""

    command: Command
    code: str


@dataclass(frozen=True, slots=True)
class FrameDropped:
    """``nbytes`` received bytes were discarded while resynchronising (one event per run).

    ``command`` is set when the discarded run was the (damaged) reply to that command, which is
    then no longer awaited: a poll or query whose answer is lost. ``None`` for junk between
    frames or inside a stream.
    """

    nbytes: int
    reason: str
    command: Command | None = None


Event: TypeAlias = Reply | ErrorReply | FrameDropped | RawRecord
