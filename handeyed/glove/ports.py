"""Ports: where a glove is connected. One small interface, backends chosen by name.

A :class:`Port` is opened once per connection and gives a :class:`Link` that moves bytes and
nothing else: ``write`` sends command bytes, the ``on_data(data, t_ns)`` callback given to
:meth:`Port.open` receives the glove's bytes stamped with the clock's wall time, and ``lost``
resolves when the connection ends. The driver (:mod:`handeyed.glove.driver`) supervises a port;
the protocol lives in the codec. Backends, imported only when chosen (python-can's habit):

* ``serial``: a serial device or pty through pyserial-asyncio-fast (``channel`` is the path or a
  pyserial URL);
* ``virtual``: an in-process null modem to an emulated glove on the event loop
  (:class:`handeyed.emulator.virtual.VirtualGlove`; on a virtual-time loop, exact and
  independent of machine load);
* ``replay``: a recording's raw records served as a glove, at recorded timing
  (``channel`` is the recording).
"""

from __future__ import annotations

import abc
import asyncio
import importlib
from collections.abc import Callable, Mapping
from types import MappingProxyType
from typing import Any, Protocol

from handeyed.clock import Clock
from handeyed.errors import ConfigError
from handeyed.gloves import INTERFACES as INTERFACE_NAMES

#: The glove's bytes, and the host wall clock (ns) when they were read.
DataCallback = Callable[[bytes, int], None]


class Link(Protocol):
    """One open connection to a glove."""

    @property
    def lost(self) -> asyncio.Future[None]:
        """Resolves when the connection ends (closed, or the port disappeared)."""

    def write(self, data: bytes) -> None:
        """Send bytes to the glove (``DeviceIOError`` when the link is gone)."""

    def close(self) -> None:
        """End the connection (idempotent); ``lost`` resolves soon after."""


class Port(abc.ABC):
    """Where a glove is connected; ``name`` is for messages (a path, ``virtual:cg2-22`` …)."""

    name: str

    @abc.abstractmethod
    async def open(self, on_data: DataCallback, clock: Clock) -> Link:
        """Open a connection; ``DeviceInitError`` when the port cannot be opened."""

    def close(self) -> None:  # noqa: B027 - most ports hold nothing between connections
        """Release what the port holds between connections (default: nothing)."""


_BACKENDS = {
    "serial": "handeyed.glove.serial_port:SerialPort",
    "virtual": "handeyed.glove.virtual_port:VirtualPort",
    "replay": "handeyed.glove.replay:ReplayPort",
}
#: Interface name (:data:`handeyed.gloves.INTERFACES`) → ``module:class`` of its Port,
#: imported when chosen.
INTERFACES: Mapping[str, str] = MappingProxyType({n: _BACKENDS[n] for n in INTERFACE_NAMES})


def port_class(interface: str) -> type[Port]:
    """The Port class of ``interface`` (ConfigError naming ``glove.interface`` if unknown)."""
    try:
        target = INTERFACES[interface]
    except KeyError:
        known = ", ".join(INTERFACES)
        raise ConfigError(
            f"unknown interface {interface!r} (known: {known})", key="glove.interface"
        ) from None
    module, _, name = target.partition(":")
    cls: type[Port] = getattr(importlib.import_module(module), name)
    return cls


def make_port(interface: str, *args: Any, **kwargs: Any) -> Port:
    """A Port of ``interface`` built with ``args``/``kwargs`` (the backend's own)."""
    return port_class(interface)(*args, **kwargs)
