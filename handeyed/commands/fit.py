"""``handeyed fit SESSION_DIR -o PROFILE.json``: refit a profile offline from a stored session."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

#: The models ``--model`` offers: the fitter's (a test keeps the two the same; importing the
#: fitter here would load NumPy for ``--help``).
FIT_MODELS = ("linear", "linear2", "coupled", "ridge", "poly")


def register(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "fit",
        help="fit a calibration profile from a stored session",
        description=(
            "Fit the sensor-to-angle map of every joint from a calibration session directory "
            "(the paper's linear and linear2 models, plus coupled, ridge and poly; each joint "
            "keeps the model with the lowest cross-validated error), print the fit report, and "
            "write the profile atomically. Reads only SESSION_DIR. See docs/fitting.md."
        ),
    )
    p.add_argument("session", metavar="SESSION_DIR")
    p.add_argument("-o", "--output", required=True, metavar="PROFILE.json", help="profile to write")
    p.add_argument(
        "--model",
        action="append",
        choices=FIT_MODELS,
        help=f"models to consider (repeatable; default all {len(FIT_MODELS)})",
    )
    p.add_argument("--id", help="profile id (default: subject and time)")
    p.add_argument("--plot", metavar="PNG", help="also write the fit plot (needs opencv)")
    p.add_argument(
        "--oracle",
        action="store_true",
        help="fit on the synthetic truth stored with synthetic captures, not the vision labels",
    )
    return p


def main(args: argparse.Namespace) -> int:
    from handeyed.calibration.refit import fit_session, write_profile
    from handeyed.calibration.report import format_report, plot_report
    from handeyed.calibration.session import Session

    session = Session.open(args.session)
    models: tuple[str, ...] | None = None  # the session kind's default
    if args.model:
        models = tuple(args.model)
        if "linear" not in models:
            models = ("linear", *models)  # single-sensor joints need it

    def progress(done: int, total: int, joint: str) -> None:
        print(f"\rfitting {done}/{total} {joint:16}", end="", file=sys.stderr, flush=True)

    fit = fit_session(
        session,
        models=models,
        profile_id=args.id,
        use_truth=args.oracle,
        progress=progress if sys.stderr.isatty() else None,
    )
    if sys.stderr.isatty():
        print(file=sys.stderr)
    print(format_report(fit.result, fit.profile))
    if fit.relabelled is not None and fit.relabelled.count:
        step = fit.relabelled
        print(f"\nthumb TM labels inverted again at the glove's reading of the other TM angle: "
              f"{step.count} (moved {math.degrees(step.moved_rad):.1f}° RMS), then fitted again")
    out = write_profile(fit, args.output)
    print(f"\nwrote {out} (id {fit.profile.id})")
    if args.plot:
        plot_report(fit.result, fit.data, Path(args.plot))
        print(f"wrote {args.plot}")
    return 0
