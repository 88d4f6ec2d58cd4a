"""``handeyed evaluate``: the closed calibration loop on a synthetic subject, scored."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from handeyed.gloves import MODEL_NAMES

if TYPE_CHECKING:
    from handeyed.evaluate import Evaluation


def register(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "evaluate",
        help="run the closed calibration loop on a synthetic subject and score it",
        description=(
            "Calibrate a synthetic subject end to end, then map held-out random poses with each "
            "model (generic, paper, ridge, poly, best, oracle) and print the RMSE against the "
            "true angles, by group (flexion, abduction, thumb, dip) in degrees. By default the "
            "calibration is the video session: the subject mirrors the guided motion (curls, "
            "spreads, thumb circles, cupping, wrist) with a reaction lag, on an emulated glove "
            "read by the real driver through the virtual port on virtual time, while a 30 fps "
            "synthetic camera (exposure, motion blur, a latency it does not tell, dropped "
            "frames) films it; every frame goes through the vision pipeline, the latency is "
            "estimated from the data, the guidance plays again the parts of the motion that "
            "label what the fit is least sure of within 60 s, "
            "and the same seed gives the same result. Then the subject re-dons the glove and the "
            "quick re-don is scored too. --stills runs the still-prompt session instead (a pty "
            "glove in real time). --rescore DIR scores a session kept by --session DIR again "
            "with this version's fitter, without running it (seconds, not minutes: for changes "
            "to the fit). The JSON written by --json is described in docs/evaluation.md."
        ),
    )
    p.add_argument(
        "--subject",
        metavar="FILE",
        help="subject TOML (default: the average subject; see 'handeyed subject new')",
    )
    p.add_argument(
        "--model",
        default=None,
        choices=MODEL_NAMES,
        help="emulated glove (default cg2-22)",
    )
    p.add_argument(
        "--poses",
        type=int,
        default=None,
        metavar="N",
        help="number of still prompts with --stills (default: the full pose set)",
    )
    p.add_argument(
        "--held-out",
        type=int,
        default=None,
        metavar="N",
        help="held-out random poses to score (default 500; with --rescore, the run's)",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=None,
        help="seed of the user's imperfection, camera, held-out poses (default 0)",
    )
    p.add_argument(
        "--stills",
        action="store_true",
        help="the still-prompt session (55 poses formed and held) instead of the video one",
    )
    p.add_argument(
        "--no-redo",
        action="store_true",
        help="skip the re-don after the video calibration",
    )
    p.add_argument(
        "--segments",
        type=int,
        default=None,
        metavar="N",
        help="play only the first N segments of the guided motion (quick runs; default all)",
    )
    p.add_argument(
        "--fps",
        type=float,
        default=None,
        help="the synthetic video camera's frame rate (default 30; lower is quicker to render)",
    )
    p.add_argument(
        "--session",
        metavar="DIR",
        help="keep the calibration session in DIR (new), with what --rescore needs",
    )
    p.add_argument(
        "--rescore",
        metavar="DIR",
        help="fit and score the session kept in DIR again; nothing is recorded (the subject, "
        "seed, glove and frame rate are the run's)",
    )
    p.add_argument("--json", metavar="OUT", help="write the scores as JSON")
    return p


def main(args: argparse.Namespace) -> int:
    from handeyed.errors import ConfigError
    from handeyed.vision import require_vision

    require_vision()
    from handeyed.evaluate import evaluate, rescore

    if args.held_out is not None and args.held_out < 10:
        raise ConfigError(f"must be at least 10, got {args.held_out}", key="--held-out")
    progress = lambda text: print(text, file=sys.stderr, flush=True)  # noqa: E731
    if args.rescore:
        given = {"--subject": args.subject, "--model": args.model, "--seed": args.seed,
                 "--poses": args.poses, "--session": args.session,
                 "--segments": args.segments, "--fps": args.fps}  # fmt: skip
        given |= {"--stills": args.stills or None, "--no-redo": args.no_redo or None}
        for option, value in given.items():
            if value is not None:
                raise ConfigError("not with --rescore: the kept session's run decides it",
                                  key=option)  # fmt: skip
        ev = rescore(args.rescore, held_out=args.held_out, progress=progress)
        return _report(ev, args.json)
    if args.poses is not None and not args.stills:
        raise ConfigError("only with --stills (the video session has no prompts to count)",
                          key="--poses")  # fmt: skip
    if args.poses is not None and args.poses < 4:
        raise ConfigError(f"must be at least 4, got {args.poses}", key="--poses")
    from handeyed.calibration.motion import default_script

    n_segments = len(default_script())
    if args.segments is not None and not 1 <= args.segments <= n_segments:
        raise ConfigError(f"must be 1..{n_segments} (the script's segments), got "
                          f"{args.segments}", key="--segments")  # fmt: skip
    if args.fps is not None and not 1.0 <= args.fps <= 60.0:
        raise ConfigError(f"must be 1..60 frames a second, got {args.fps:g}", key="--fps")
    # the options not given (None: --rescore must tell them apart) take evaluate()'s defaults
    given = {"model": args.model, "held_out": args.held_out, "seed": args.seed, "fps": args.fps}
    ev = evaluate(
        args.subject,
        poses=args.poses,
        session_dir=args.session,
        stills=args.stills,
        redo=not args.no_redo,
        segments=args.segments,
        progress=progress,
        **{k: v for k, v in given.items() if v is not None},
    )
    return _report(ev, args.json)


def _report(ev: Evaluation, json_out: str | None) -> int:
    """Print the table of ``ev`` and write its JSON to ``json_out`` (if given)."""
    from handeyed.evaluate import format_table, write_json

    print(format_table(ev))
    if json_out:
        write_json(ev, json_out)
        print(f"\nwrote {json_out}", file=sys.stderr)
    return 0
