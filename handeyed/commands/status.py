"""``handeyed status``: what a running daemon is doing, readable (or ``--json``)."""

from __future__ import annotations

import argparse
import json
from typing import Any

from handeyed.commands._daemon_client import add_daemon_arguments, connect


def register(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "status",
        help="show what a running daemon is doing",
        description=(
            "Ask a running daemon for its status (the status queryable): the glove and its link, "
            "the record rate and losses, the active calibration profile and where it came from, "
            "every output, calibration mode. --json prints the whole reply."
        ),
    )
    add_daemon_arguments(p)
    p.add_argument("--json", action="store_true", help="print the daemon's reply as JSON")
    return p


def main(args: argparse.Namespace) -> int:
    with connect(args) as daemon:
        status = daemon.request("status", timeout=5.0)
    if args.json:
        print(json.dumps(status, indent=2))
    else:
        print(summary(status, daemon.keys.prefix))
    return 0


def summary(s: dict[str, Any], prefix: str) -> str:
    """The status reply as a few readable lines."""
    glove = s.get("glove") or {}
    cal = s.get("calibration") or {}
    lines = [
        f"{prefix}: {s.get('state')}, link {s.get('link')}"
        + (", streaming" if s.get("alive") else ", no records flowing"),
        f"  glove     {glove.get('model', '?')} ({glove.get('n_sensors', '?')} sensors, "
        f"{glove.get('hand', '?')} hand) on {glove.get('port', '?')}",
        f"  records   {s.get('rate_hz', 0):.1f}/s, {s.get('frames', 0)} so far, "
        f"{s.get('dropped', 0)} missed, {s.get('resyncs', 0)} resyncs, "
        f"{s.get('reconnects', 0)} reconnects",
        f"  profile   {cal.get('name', '?')} ({cal.get('id', '?')}) from {cal.get('path', '?')}"
        + (f", chosen by {cal['source']}" if cal.get("source") else ""),
    ]
    for sensor, why in (cal.get("faulty_sensors") or {}).items():
        lines.append(f"  faulty    sensor {sensor}: {why} (its joint is mapped without it)")
    if cal.get("last_error"):
        lines.append(f"  refused   {cal['last_error']}")
    for name, out in (s.get("outputs") or {}).items():
        state = f"failed: {out['failed']}" if out.get("failed") else (
            f"{out.get('delivered', 0)} delivered, {out.get('dropped', 0)} dropped, "
            f"{out.get('errors', 0)} errors")  # fmt: skip
        if out.get("send_errors"):  # an output that sends somewhere says how that goes
            state += f", {out['send_errors']} send errors (last: {out.get('last_send_error')})"
        lines.append(f"  output    {name}: {state}")
    mode = s.get("calibration_mode")
    if mode and mode.get("state") != "idle":
        lines.append(f"  calibrate {mode.get('subject')}: {mode.get('state')}, "
                     f"{len(mode.get('captured', []))}/{mode.get('total')} captured")  # fmt: skip
    return "\n".join(lines)
