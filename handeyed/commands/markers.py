"""``handeyed markers -o sheet.pdf|sheet.svg``: the printable marker sheet for one hand.

Page 1 carries the coloured discs to cut out, at the size the vision pipeline expects for the
given hand length, and a 50 mm bar to check the print's scale; page 2 shows where each one goes
(:mod:`handeyed.vision.sheet`; the whole procedure is in docs/markers.md).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from handeyed.errors import ConfigError

MEASURE_HINT = (
    "Measure the hand length with the hand flat, palm up: from the wrist crease (the fold "
    "nearest the palm) straight to the tip of the middle finger."
)


def register(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "markers",
        help="write the printable marker sheet (PDF or SVG)",
        description=(
            "Write the marker sheet: the 24 coloured discs of one hand plus spares, at true "
            "size for your hand, and a diagram of where each goes on the glove. "
            f"{MEASURE_HINT} Print at 100 % (no fit-to-page) and check the 50 mm bar."
        ),
    )
    p.add_argument(
        "-o",
        "--output",
        type=Path,
        required=True,
        metavar="FILE",
        help="sheet.pdf (two A4 pages) or sheet.svg (both pages in one drawing)",
    )
    p.add_argument(
        "--hand-length",
        type=float,
        default=185.0,
        metavar="MM",
        help="wrist crease to middle fingertip, 120..260 mm (default 185)",
    )
    p.add_argument(
        "--hand",
        choices=("right", "left"),
        default="right",
        help="the gloved hand the diagram shows (default right)",
    )
    return p


def main(args: argparse.Namespace) -> int:
    from handeyed.files import write_atomic
    from handeyed.vision.sheet import HAND_LENGTH_RANGE_MM, disc_diameter_mm, sheet_pdf, sheet_svg

    suffix = args.output.suffix.lower()
    if suffix not in (".pdf", ".svg"):
        kind = f"suffix {args.output.suffix!r}" if suffix else "no suffix"
        raise ConfigError(
            f"{args.output}: cannot write a sheet with {kind}; name the file .pdf or .svg",
            key="-o",
        )
    lo, hi = HAND_LENGTH_RANGE_MM
    if not lo <= args.hand_length <= hi:
        raise ConfigError(
            f"{args.hand_length:g} mm is outside {lo:g}..{hi:g} mm. {MEASURE_HINT}",
            key="--hand-length",
        )
    if suffix == ".pdf":
        data = sheet_pdf(args.hand_length, args.hand)
    else:
        data = sheet_svg(args.hand_length, args.hand).encode()
    try:
        write_atomic(args.output, data)
    except OSError as err:
        raise ConfigError(f"cannot write {args.output}: {err.strerror or err}", key="-o") from err
    print(
        f"marker sheet ({args.hand} hand, {args.hand_length:g} mm) written to {args.output}: "
        f"discs {disc_diameter_mm(args.hand_length):.1f} mm across; "
        "print at 100 % (check the 50 mm bar)"
    )
    return 0
