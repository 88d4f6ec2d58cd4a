"""What the commands that talk to a running daemon share: where it is, which glove, requests.

Every client command finds the daemon the way the daemon itself was configured: ``--config``
(the daemon's TOML file) and the ``HANDEYED_*`` environment give its ``[zenoh]`` (endpoints,
namespace, a native Zenoh file with TLS or credentials); ``--connect`` and ``--namespace``
override them. Without ``--glove`` the glove is the one whose ``alive`` token (or ``status``
queryable) answers under the namespace; with several gloves the command asks which.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from handeyed.errors import ConfigError, ControlRefused, TransportError

#: How long a command waits for a daemon (and its glove) before it gives up, s.
DEFAULT_WAIT_S = 10.0


def add_daemon_arguments(p: argparse.ArgumentParser) -> None:
    """``--config``, ``--glove``, ``--namespace``, ``--connect`` (repeatable), ``--wait``."""
    p.add_argument(
        "--config",
        metavar="FILE",
        help="the daemon's TOML configuration ([zenoh] says where it is)",
    )
    p.add_argument(
        "--glove", help="glove key segment (default: the glove the daemon serves, found from it)"
    )
    p.add_argument("--namespace", help="key namespace (default: zenoh.namespace, handeyed)")
    p.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help="Zenoh endpoint of the daemon (default: from the config, tcp/127.0.0.1:7447)",
    )
    p.add_argument(
        "--wait",
        type=float,
        default=DEFAULT_WAIT_S,
        metavar="S",
        help=f"seconds to wait for the daemon and its glove (default {DEFAULT_WAIT_S:g}; "
        "0: wait as long as it takes)",
    )


class Daemon:
    """A client session to one glove of a running daemon (see the module docstring)."""

    def __init__(self, session: Any, keys: Any) -> None:
        self.session = session
        self.keys = keys

    def request(self, name: str, body: dict[str, Any] | None = None, *,
                timeout: float = 10.0) -> dict[str, Any]:  # fmt: skip
        """The daemon's reply to control-service request ``name`` (``status``, ``reload``,
        ``calibrate/start`` …); ControlRefused with the daemon's reason when it refuses."""
        from handeyed.transport.payloads import decode
        from handeyed.transport.session import get

        key = self.keys.query(name)
        payload = None if body is None else json.dumps(body)
        for ok, reply in get(self.session, key, payload, timeout=timeout):
            answer = decode(reply, key)
            if ok:
                return answer
            raise ControlRefused(str(answer.get("error", "refused")))
        raise TransportError(
            f"no answer on {key} (is the daemon running with control enabled, "
            "and do the router's access rules let you call it?)"
        )


@contextmanager
def connect(args: argparse.Namespace) -> Iterator[Daemon]:
    """A :class:`Daemon` for the command's arguments (TransportError when none answers)."""
    from handeyed import config as cfgmod
    from handeyed.transport.keys import DEFAULT_ENDPOINT, Keys
    from handeyed.transport.session import client_config_for, daemon_endpoints, open_client

    zenoh_cfg = cfgmod.load(args.config).zenoh  # file, then the HANDEYED_* environment
    endpoints = list(args.connect or daemon_endpoints(zenoh_cfg) or [DEFAULT_ENDPOINT])
    namespace = args.namespace or zenoh_cfg.namespace
    if args.wait < 0:
        raise ConfigError(f"must be >= 0, got {args.wait}", source="command line",
                          key="--wait")  # fmt: skip
    wait_s = args.wait or None
    conf = client_config_for(zenoh_cfg, endpoints)
    with open_client(endpoints, wait_s=wait_s, conf=conf) as session:
        glove = args.glove or zenoh_cfg.glove or find_glove(session, namespace, wait_s)
        yield Daemon(session, Keys(namespace, glove))


def find_glove(session: Any, namespace: str, wait_s: float | None) -> str:
    """The one glove served under ``namespace``: from the liveliness tokens (held while the
    glove streams), else from who answers ``status``; ConfigError if there are several."""
    from handeyed.transport.keys import Keys
    from handeyed.transport.session import liveliness_keys, query_keys

    deadline = None if wait_s is None else time.monotonic() + wait_s
    while True:
        found = {
            Keys.from_alive(k).glove
            for k in liveliness_keys(session, Keys.alive_pattern(namespace))
        }
        if not found:
            status = query_keys(session, Keys.pattern("status", namespace), timeout=1.0)
            found = {Keys.from_key(k, "status").glove for k in status}
        if len(found) == 1:
            return found.pop()
        if len(found) > 1:
            raise ConfigError(
                f"several gloves answer under {namespace}/: {', '.join(sorted(found))}; "
                "choose one", source="command line", key="--glove",
            )  # fmt: skip
        if deadline is not None and time.monotonic() >= deadline:
            raise TransportError(
                f"no glove answers under {namespace}/ within {wait_s:g} s "
                "(is the daemon running and its glove connected?)"
            )
        time.sleep(0.2)
