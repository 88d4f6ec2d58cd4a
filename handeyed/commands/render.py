"""``handeyed render prompt|capture``: draw a pose prompt or a synthetic capture to a PNG file.

``prompt`` draws the target posture as the skeleton renderer's linked cylinders;
``capture`` renders what the synthetic camera would see of a user holding that pose (glove,
markers, lighting, noise, an imperfect hold) and, with ``--measure``, runs the vision pipeline
on it and prints the measured angles beside the truth (degrees).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from handeyed.errors import ConfigError

if TYPE_CHECKING:
    import numpy as np


def register(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "render",
        help="render a pose prompt or a synthetic camera capture to PNG",
        description=(
            "Render a named pose as the calibration prompt (skeleton of linked cylinders) or as "
            "a synthetic camera capture (gloved hand with coloured markers), to a PNG file."
        ),
    )
    kinds = p.add_subparsers(dest="kind", metavar="KIND", required=True)
    kinds_help = (
        ("prompt", "the target posture a user should form"),
        ("capture", "what the synthetic camera sees of a user holding it"),
    )
    for kind, text in kinds_help:
        k = kinds.add_parser(kind, help=text, description=f"Render {text}.")
        k.add_argument("--pose", required=True, help="named pose (flat, fist, spread, …)")
        k.add_argument("--view", required=True,
                       help="camera view: back, side_radial, side_ulnar, thumb, thumb_bent, "
                            "side_wrist, back_wrist")  # fmt: skip
        k.add_argument("--hand", choices=("right", "left"), default="right")
        k.add_argument("--size", default="640x480", metavar="WxH", help="image size (640x480)")
        k.add_argument("-o", "--output", type=Path, required=True, metavar="FILE.png")
        if kind == "capture":
            k.add_argument("--seed", type=int, default=0, help="random seed of the capture")
            k.add_argument("--hand-length", type=float, default=185.0, metavar="MM")
            k.add_argument(
                "--measure",
                action="store_true",
                help="run the vision pipeline and print measured vs true angles",
            )
            k.add_argument("--json", action="store_true", help="with --measure: print JSON")
    return p


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise ConfigError(f"expected WIDTHxHEIGHT, got {text!r}", key="--size") from None
    if not (64 <= w <= 4096 and 64 <= h <= 4096):
        raise ConfigError(f"image size {w}x{h} out of range 64..4096", key="--size")
    return w, h


def _pose(name: str) -> np.ndarray:
    from handeyed.poses import named_pose

    try:
        return named_pose(name)
    except KeyError as err:
        raise ConfigError(str(err.args[0]), key="--pose") from None


def main(args: argparse.Namespace) -> int:
    import numpy as np

    from handeyed import hand
    from handeyed.vision import require_vision

    require_vision()
    from handeyed.vision.render import render_prompt, save_png
    from handeyed.vision.views import VIEWS

    if args.view not in VIEWS:
        raise ConfigError(f"unknown view {args.view!r} (known: {', '.join(VIEWS)})", key="--view")
    width, height = _size(args.size)
    angles = _pose(args.pose)
    if args.kind == "prompt":
        image = render_prompt(angles, args.view, hand=args.hand, width=width, height=height)
        save_png(args.output, image)
        print(f"prompt {args.pose} ({args.view}) written to {args.output}")
        return 0

    from handeyed.vision.synthetic import SyntheticCamera

    camera = SyntheticCamera(args.seed, width, height)
    frame = camera.capture(angles, args.view, hand=args.hand, hand_length_mm=args.hand_length)
    save_png(args.output, frame.image)
    # With --json, stdout is the JSON document alone.
    out = sys.stderr if args.measure and args.json else sys.stdout
    print(f"capture {args.pose} ({args.view}, seed {args.seed}) written to {args.output}", file=out)
    if not args.measure:
        return 0
    result = camera.measure(frame)
    truth = frame.truth if frame.truth is not None else np.zeros(len(hand.JOINT_NAMES))
    if args.json:
        data = json.loads(result.to_json())
        data["truth"] = {j: float(truth[hand.JOINT_INDEX[j]]) for j in VIEWS[args.view].measures}
        print(json.dumps(data, indent=2, sort_keys=True))
        return 0
    print(f"{'joint':16} {'measured°':>10} {'true°':>8} {'error°':>8} {'conf':>5}")
    for joint in VIEWS[args.view].measures:
        true_deg = float(np.degrees(truth[hand.JOINT_INDEX[joint]]))
        if joint in result.angles:
            got = float(np.degrees(result.angles[joint]))
            print(f"{joint:16} {got:10.2f} {true_deg:8.2f} {got - true_deg:8.2f} "
                  f"{result.confidence[joint]:5.2f}")  # fmt: skip
        else:
            print(f"{joint:16} {'-':>10} {true_deg:8.2f} {'':8} {'':5}  {result.unmeasured[joint]}")
    for note in result.notes:
        print(f"note: {note}", file=sys.stderr)
    return 0
