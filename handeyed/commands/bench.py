"""``handeyed bench [SECTION ...] [--json OUT]``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from handeyed.errors import ConfigError


def register(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    from handeyed.bench import SECTIONS

    p = sub.add_parser(
        "bench",
        help="measure the performance figures on this machine",
        description=(
            "Measure the performance figures of DESIGN §7 on this machine. Every figure is "
            "printed beside a baseline measured in the same run, with the ratio. Sections: "
            + ", ".join(SECTIONS)
            + " (all when none given)."
        ),
    )
    p.add_argument("sections", nargs="*", metavar="SECTION", help="sections to run")
    p.add_argument("--json", type=Path, metavar="OUT", help="also write the figures as JSON")
    return p


def _fmt(x: float | None) -> str:
    if x is None:
        return "-"
    if x != 0 and (abs(x) >= 1e5 or abs(x) < 1e-2):
        return f"{x:.3g}"
    return f"{x:.3f}" if abs(x) < 10 else f"{x:.1f}"


def main(args: argparse.Namespace) -> int:
    from handeyed.bench import run_sections

    def report(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    try:
        results = run_sections(args.sections, report)
    except KeyError as err:
        raise ConfigError(str(err.args[0]), key="SECTION") from None
    for section, figures in results.items():
        print(f"\n== {section}")
        print(f"{'figure':44} {'value':>12} {'unit':8} {'baseline':>12} {'ratio':>8}  target")
        for name, fig in figures.items():
            print(
                f"{name:44} {_fmt(fig.value):>12} {fig.unit:8} {_fmt(fig.baseline):>12} "
                f"{_fmt(fig.ratio):>8}  {fig.target or ''}"
            )
            if fig.note:
                print(f"{'':44}   ({fig.note})")
    if args.json:
        data = {s: {n: f.as_json() for n, f in figs.items()} for s, figs in results.items()}
        args.json.write_text(json.dumps(data, indent=2) + "\n")
    return 0
