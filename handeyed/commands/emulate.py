"""``handeyed emulate``: an emulated CyberGlove on a pseudo-terminal, standalone."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path

from handeyed.gloves import MODEL_NAMES

MODELS = MODEL_NAMES


def register(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "emulate",
        help="serve an emulated CyberGlove on a pty",
        description=(
            "Serve an emulated CyberGlove on a pseudo-terminal, driven by a synthetic subject. "
            "Prints the pty path (one line on stdout) and serves until SIGINT or SIGTERM. Any "
            "CyberGlove host driver can open the path at 115200 8N1."
        ),
    )
    p.add_argument("--model", choices=MODELS, default="cg2-22", help="glove model (default cg2-22)")
    p.add_argument("--subject", type=Path, metavar="FILE", help="synthetic subject TOML file")
    p.add_argument("--link", type=Path, metavar="PATH", help="also make a symlink PATH to the pty")
    p.add_argument("--seed", type=int, default=0, help="motion and noise seed (default 0)")
    p.add_argument(
        "--no-pacing",
        action="store_true",
        help="stress mode: no 115200-baud pacing and no sampling time",
    )
    return p


def main(args: argparse.Namespace) -> int:
    from handeyed.emulator.glove import EmulatedGlove
    from handeyed.emulator.motion import MotionGenerator
    from handeyed.emulator.subject import Subject

    subject = Subject.load(args.subject) if args.subject else Subject.default()
    stop = threading.Event()

    def on_signal(signum: int, frame: object) -> None:
        stop.set()  # only a flag: the main thread does the shutdown

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with EmulatedGlove(
            args.model,
            subject,
            motion=MotionGenerator(subject, args.seed),
            link=args.link,
            paced=not args.no_pacing,
            seed=args.seed,
        ) as glove:
            print(glove.path, flush=True)
            link = f" (link {glove.link})" if glove.link else ""
            print(
                f"emulated {args.model} ({subject.hand} hand, subject {subject.name}) on "
                f"{glove.path}{link}; Ctrl-C to stop",
                file=sys.stderr,
                flush=True,
            )
            while not stop.wait(0.5):
                pass
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    return 0
