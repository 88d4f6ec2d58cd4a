"""``handeyed gain JOINT VALUE [--save]``: trim one joint's gain live (paper §8)."""

from __future__ import annotations

import argparse

from handeyed.commands._daemon_client import add_daemon_arguments, connect
from handeyed.hand import JOINT_NAMES


def register(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "gain",
        help="trim one joint's gain live (paper §8), optionally saving it in the profile",
        description=(
            "Multiply a joint's calibrated angle by VALUE from the next record on (a gain trim, "
            "the Hand-Eye paper's §8). With --save the gain is also written into the active "
            "profile file (atomically), so it survives a reload; without, a reload undoes it."
        ),
    )
    p.add_argument("joint", metavar="JOINT", choices=JOINT_NAMES,
                   help="the joint, e.g. index_mcp (one of the 25 published names)")  # fmt: skip
    p.add_argument("value", metavar="VALUE", type=float, help="the gain, in (0, 10]")
    p.add_argument("--save", action="store_true", help="also write it into the profile file")
    add_daemon_arguments(p)
    return p


def main(args: argparse.Namespace) -> int:
    with connect(args) as daemon:
        reply = daemon.request("gain", {"joint": args.joint, "gain": args.value, "save": args.save})
    print(f"{reply['joint']}: gain {reply['gain']:g}" + (" (saved)" if reply["saved"] else ""))
    return 0
