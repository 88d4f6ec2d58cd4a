"""The glove source layer: one driver over interchangeable ports (serial, virtual, replay).

:class:`GloveDriver` supervises a :class:`Port` (probe, configure, schedule, reconnect); the
codec owns the protocol; the port moves bytes. See :mod:`handeyed.glove.driver` and
:mod:`handeyed.glove.ports`.
"""

from handeyed.glove.driver import (
    Backoff,
    GloveDriver,
    GloveInfo,
    LinkStats,
    period_words,
    probe,
    retryable,
    stream16_settings,
)
from handeyed.glove.ports import DataCallback, Link, Port

__all__ = [
    "Backoff",
    "DataCallback",
    "GloveDriver",
    "GloveInfo",
    "Link",
    "LinkStats",
    "Port",
    "period_words",
    "probe",
    "retryable",
    "stream16_settings",
]
