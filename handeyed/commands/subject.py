"""``handeyed subject new --seed S`` and ``handeyed subject show FILE``: synthetic subject files."""

from __future__ import annotations

import argparse
import sys


def register(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "subject",
        help="make or check a synthetic subject file",
        description=(
            "Synthetic subjects: a hand with known true angles and a per-user sensor response "
            "(offsets, gains, curvature, cross-coupling, noise, DIP/PIP ratio), used by the "
            "emulated glove and 'handeyed evaluate'. Keys are documented in docs/subject.md."
        ),
    )
    verbs = p.add_subparsers(dest="verb", metavar="VERB", required=True)
    new = verbs.add_parser(
        "new",
        help="print a random, realistic subject file (TOML) to stdout",
        description="Print a random subject drawn from spreads measured on real gloves.",
    )
    new.add_argument("--seed", type=int, required=True, help="random seed (same seed, same file)")
    new.add_argument("--name", help="subject name (default subject-SEED)")
    new.add_argument("--hand", choices=["right", "left"], default="right")
    show = verbs.add_parser(
        "show",
        help="validate a subject file and print a summary",
        description="Validate a subject file; print a summary, or the error (exit 2).",
    )
    show.add_argument("file", metavar="FILE", help="subject file (TOML)")
    return p


def main(args: argparse.Namespace) -> int:
    from handeyed.emulator.subject import Subject
    from handeyed.errors import SubjectError

    if args.verb == "new":
        if args.seed < 0:
            raise SubjectError("must be a non-negative integer", source="command line",
                               key="--seed")  # fmt: skip
        sys.stdout.write(Subject.random(args.seed, name=args.name, hand=args.hand).to_toml())
        return 0
    subject = Subject.load(args.file)
    print(f"{args.file}: ok")
    print(subject.summary())
    return 0
