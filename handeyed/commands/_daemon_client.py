"""What the commands that talk to a running daemon share: where it is, and which glove."""

from __future__ import annotations

import argparse

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


def add_daemon_arguments(p: argparse.ArgumentParser) -> None:
    """``--glove``, ``--namespace`` and ``--connect`` (repeatable)."""
    p.add_argument("--glove", default="right", help="glove key segment (default right)")
    p.add_argument("--namespace", default="handeyed", help="key namespace (default handeyed)")
    p.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help=f"Zenoh endpoint of the daemon (default {DEFAULT_ENDPOINT}; repeatable)",
    )


def endpoints(args: argparse.Namespace) -> list[str]:
    return list(args.connect or [DEFAULT_ENDPOINT])


def prefix(args: argparse.Namespace) -> str:
    """``<namespace>/<glove>``, the start of every key of that glove."""
    return f"{args.namespace}/{args.glove}"
