"""``handeyed watch``: a live table of joint angles (or raw sensors) from the Zenoh stream."""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
import time

from handeyed.commands._daemon_client import add_daemon_arguments, connect


def register(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "watch",
        help="show live angles from a running daemon",
        description=(
            "Subscribe to <namespace>/<glove>/joints (or /raw with --raw) and show the latest "
            "values as a table refreshed in place (degrees for angles, counts for raw). Connects "
            "as a Zenoh client to the daemon's endpoint."
        ),
    )
    add_daemon_arguments(p)
    p.add_argument("--raw", action="store_true", help="show raw sensor counts instead of angles")
    p.add_argument("--count", type=int, default=0, metavar="N", help="exit after N samples")
    p.add_argument(
        "--timeout",
        type=float,
        default=0.0,
        metavar="S",
        help="exit with an error if nothing arrives for S seconds (0: wait forever)",
    )
    p.add_argument(
        "--plain",
        action="store_true",
        help="print one JSON line per sample instead of the refreshed table",
    )
    return p


def _table(msg: dict, raw: bool, rate_hz: float) -> str:
    head = f"seq {msg.get('seq')}  glove {msg.get('glove')}  {rate_hz:6.1f} Hz" + (
        "" if raw else f"  calibration {msg.get('calibration')}  filtered {msg.get('filtered')}"
    )
    lines = [head, ""]
    if raw:
        from handeyed.hand import SENSORS_18, SENSORS_22

        sensors = msg.get("sensors", [])
        names = SENSORS_22 if len(sensors) == 22 else SENSORS_18 if len(sensors) == 18 else ()
        for i, v in enumerate(sensors):
            name = names[i] if i < len(names) else f"sensor {i}"
            lines.append(f"  {name:18} {v:6d}")
    else:
        for name, rad in msg.get("angles", {}).items():
            deg = math.degrees(rad) if isinstance(rad, int | float) else float("nan")
            bar = "#" * max(0, min(30, int(abs(deg) / 4)))
            lines.append(f"  {name:14} {deg:8.1f}°  {bar}")
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    import queue

    from handeyed.errors import DeviceTimeout
    from handeyed.transport.payloads import decode
    from handeyed.transport.session import subscribe

    if args.timeout:
        args.wait = args.timeout  # nothing for that long, daemon or samples, is an error
    inbox: queue.Queue[bytes] = queue.Queue(maxsize=64)

    def on_payload(payload: bytes) -> None:  # zenoh's thread: hand over
        with contextlib.suppress(queue.Full):
            inbox.put_nowait(payload)

    tty = sys.stdout.isatty() and not args.plain
    seen = 0
    stamps: list[float] = []
    with connect(args) as daemon:
        key = daemon.keys.raw if args.raw else daemon.keys.joints
        subscribe(daemon.session, key, on_payload)
        print(f"watching {key} (Ctrl-C to stop)", file=sys.stderr)
        while not args.count or seen < args.count:
            try:
                payload = inbox.get(timeout=args.timeout or None)
            except queue.Empty:
                raise DeviceTimeout(f"nothing on {key} for {args.timeout} s") from None
            msg = decode(payload, key)
            seen += 1
            now = time.monotonic()
            stamps = [t for t in stamps if now - t < 1.0] + [now]
            if tty:
                sys.stdout.write("\x1b[H\x1b[J" + _table(msg, args.raw, len(stamps)) + "\n")
                sys.stdout.flush()
            else:
                print(json.dumps(msg), flush=True)
    return 0
