"""``handeyed reload``: a running daemon re-reads its active calibration profile."""

from __future__ import annotations

import argparse

from handeyed.commands._daemon_client import add_daemon_arguments, connect


def register(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "reload",
        help="re-read the active calibration profile (like SIGHUP)",
        description=(
            "Ask a running daemon to load its active profile file again, validate it and swap "
            "it in without losing a record (the same as SIGHUP or systemctl reload). A bad file "
            "is refused with its reason and the old profile stays."
        ),
    )
    add_daemon_arguments(p)
    return p


def main(args: argparse.Namespace) -> int:
    with connect(args) as daemon:
        reply = daemon.request("reload")
    active = reply["active"]
    print(f"active calibration: {active['name']} ({active['id']}) from {active['path']}")
    return 0
