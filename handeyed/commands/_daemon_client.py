"""What the commands that talk to a running daemon share: where it is, and which glove."""

from __future__ import annotations

import argparse

from handeyed.transport.keys import DEFAULT_ENDPOINT, DEFAULT_NAMESPACE, Keys


def add_daemon_arguments(p: argparse.ArgumentParser) -> None:
    """``--glove``, ``--namespace`` and ``--connect`` (repeatable)."""
    p.add_argument("--glove", default="right", help="glove key segment (default right)")
    p.add_argument(
        "--namespace",
        default=DEFAULT_NAMESPACE,
        help=f"key namespace (default {DEFAULT_NAMESPACE})",
    )
    p.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help=f"Zenoh endpoint of the daemon (default {DEFAULT_ENDPOINT}; repeatable)",
    )


def endpoints(args: argparse.Namespace) -> list[str]:
    return list(args.connect or [DEFAULT_ENDPOINT])


def keys(args: argparse.Namespace) -> Keys:
    """The keys of the glove the command talks to (``<namespace>/<glove>/…``)."""
    return Keys(args.namespace, args.glove)
