"""``handeyed profile NAME``: switch a running daemon to another calibration profile."""

from __future__ import annotations

import argparse

from handeyed.commands._daemon_client import add_daemon_arguments, connect


def register(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "profile",
        help="switch the daemon to another calibration profile (live, no record lost)",
        description=(
            "Make <profile_dir>/NAME.json the active calibration profile of a running daemon. "
            "The file is validated first; a bad one is refused with its reason and the active "
            "profile stays. The choice is kept across restarts of the daemon."
        ),
    )
    p.add_argument("name", metavar="NAME", help="the profile's name (its file stem, not a path)")
    add_daemon_arguments(p)
    return p


def main(args: argparse.Namespace) -> int:
    with connect(args) as daemon:
        reply = daemon.request("profile", {"name": args.name})
    active = reply["active"]
    print(f"active calibration: {active['name']} ({active['id']}) from {active['path']}")
    return 0
