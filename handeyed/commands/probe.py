"""``handeyed probe``: ask a glove who it is and print JSON."""

from __future__ import annotations

import argparse
import json


def register(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "probe",
        help="ask a glove who it is (sensors, hand, version, status) and print JSON",
        description=(
            "Open the serial port at 115200 8N1, send ?G ?S ?R ?i ?V and print what the glove "
            "says as JSON. Exit 1 with one error line when the port is absent or silent."
        ),
    )
    p.add_argument("--port", required=True, metavar="PATH", help="serial port, e.g. /dev/ttyUSB0")
    p.add_argument(
        "--timeout", type=float, default=1.0, metavar="S", help="reply timeout in s (default 1)"
    )
    return p


def main(args: argparse.Namespace) -> int:
    import asyncio

    from handeyed.errors import ConfigError
    from handeyed.glove import probe

    if not args.timeout > 0:
        raise ConfigError(
            f"must be positive, got {args.timeout}", source="command line", key="--timeout"
        )
    info = asyncio.run(probe(args.port, timeout_s=args.timeout))
    print(json.dumps(info.as_json(), indent=2))
    return 0
