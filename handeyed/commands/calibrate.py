"""``handeyed calibrate``: a calibration session on a running daemon, prompt by prompt."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from handeyed.commands._daemon_client import add_daemon_arguments, endpoints, keys
from handeyed.transport.keys import Keys


def register(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "calibrate",
        help="calibrate a user on a running daemon (prompts, captures, fit, activate)",
        description=(
            "Drive a calibration session on a running daemon over Zenoh: for each prompted pose "
            "(flat, fist, finger bends, spreads, thumb positions, grasps) form the pose in front "
            "of the camera and hold still; the daemon captures the camera frame with the glove "
            "samples of the hold, measures the angles, and stores the capture durably. Then the "
            "map is fitted, written to <profile_dir>/<subject>.json and activated live. With an "
            "emulated glove (run --emulate) the synthetic subject follows the prompts itself."
        ),
    )
    p.add_argument("--subject", required=True, help="the user's profile name, e.g. alice")
    p.add_argument("--quick", action="store_true", help="a short pose set (12 poses)")
    p.add_argument("--resume", action="store_true", help="go on with the subject's last session")
    p.add_argument(
        "--redo",
        action="store_true",
        help="quick re-don: two poses, refit only the offsets of SUBJECT's profile",
    )
    p.add_argument("--prompts", metavar="DIR", help="also draw each prompt as a PNG into DIR")
    p.add_argument("--no-activate", action="store_true", help="fit but do not switch to it")
    p.add_argument(
        "--timeout",
        type=float,
        default=15.0,
        metavar="S",
        help="seconds to wait for a still hold per pose (default 15)",
    )
    add_daemon_arguments(p)
    return p


class _Remote:
    """Calibration mode of a daemon over Zenoh (``control/calibrate/<verb>``)."""

    def __init__(self, session: Any, keys: Keys) -> None:
        self.session = session
        self.keys = keys

    def call(self, verb: str, body: dict[str, Any] | None = None, timeout: float = 10.0) -> dict:
        from handeyed.errors import CalibrationError, TransportError
        from handeyed.transport.payloads import decode
        from handeyed.transport.session import get

        key = self.keys.control(f"calibrate/{verb}")
        for ok, payload in get(self.session, key, json.dumps(body or {}), timeout=timeout):
            reply = decode(payload, key)
            if ok:
                return reply
            raise CalibrationError(str(reply.get("error", "refused")))
        raise TransportError(f"no answer on {key} (is the daemon running with control enabled?)")


def main(args: argparse.Namespace) -> int:
    from handeyed.transport.session import open_client

    where = endpoints(args)
    prompts_dir = Path(args.prompts) if args.prompts else None
    if prompts_dir:
        prompts_dir.mkdir(parents=True, exist_ok=True)
    with open_client(where, wait_s=10.0) as session:
        remote = _Remote(session, keys(args))
        if args.redo:
            print("re-don: hold a flat hand, seen from the little-finger side, then from the back")
            out = remote.call("redo", {"subject": args.subject, "timeout_s": args.timeout},
                              timeout=4 * args.timeout + 30.0)  # fmt: skip
            for joint, shift in sorted(out["shifts_deg"].items()):
                print(f"  {joint:14} offset {shift:+6.2f}°")
            print(f"active calibration: {out['id']}")
            return 0
        started = remote.call("start", {"subject": args.subject, "quick": args.quick,
                                        "resume": args.resume})  # fmt: skip
        poses = started["poses"]
        todo = [p for p in poses if p["name"] not in set(started["captured"])]
        print(f"session {started['session']}: {len(poses)} poses, {len(todo)} to capture")
        try:
            for i, pose in enumerate(todo, 1):
                if prompts_dir:
                    _draw_prompt(pose, prompts_dir / f"{i:02d}-{pose['name']}.png")
                print(f"[{i}/{len(todo)}] {pose['name']} ({pose['view']} view): {pose['prompt']}"
                      " — hold still …", flush=True)  # fmt: skip
                out = remote.call("capture", {"pose": pose["name"], "timeout_s": args.timeout},
                                  timeout=args.timeout + 30.0)  # fmt: skip
                if out["vision_error"]:
                    print(f"    stored, but the camera measured nothing: {out['vision_error']}")
                else:
                    print(f"    captured {out['samples']} samples, measured "
                          f"{len(out['measured'])} joints")  # fmt: skip
            print("fitting …", flush=True)
            fit = remote.call("fit", {}, timeout=120.0)
            print(fit["report"])
            print(f"profile {fit['id']} written to {fit['path']}"
                  + (f"; plot {fit['plot']}" if fit.get("plot") else ""))  # fmt: skip
            if not args.no_activate:
                active = remote.call("activate")
                print(f"active calibration: {active['active']['id']}")
        except KeyboardInterrupt:
            remote.call("cancel")
            print("cancelled; the captures so far are kept (use --resume)", file=sys.stderr)
            return 130
        remote.call("cancel")
    return 0


def _draw_prompt(pose: dict[str, Any], path: Path) -> None:
    import numpy as np

    from handeyed.hand import JOINT_NAMES
    from handeyed.vision.render import render_prompt, save_png

    angles = np.array([pose["target"].get(j, 0.0) for j in JOINT_NAMES])
    save_png(path, render_prompt(angles, pose["view"]))
