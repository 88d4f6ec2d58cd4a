"""The Zenoh side of handeyed: key expressions, payload codecs, sessions.

:mod:`.keys` names every key (DESIGN §4.2) and :mod:`.payloads` encodes and decodes every
payload; neither imports Zenoh, so any part may use them. :mod:`.session` is the only module
of handeyed that imports ``zenoh``: session configs, the daemon's session (publishers,
liveliness, the control queryables as an adapter of :class:`handeyed.control.ControlService`)
and the client helpers the commands, the bench and the tests use.
"""

from handeyed.transport.keys import Keys

__all__ = ["Keys"]
