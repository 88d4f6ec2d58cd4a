"""``handeyed calibrate``: a calibration session on a running daemon, prompt by prompt."""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path
from typing import Any

from handeyed.commands._daemon_client import Daemon, add_daemon_arguments, connect


def register(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "calibrate",
        help="calibrate a user on a running daemon (prompts, captures, fit, activate)",
        description=(
            "Drive a calibration session on a running daemon over Zenoh. By default it is a video "
            "session of about a minute: for each guided segment (curls from flat to a fist, "
            "spreads at several knuckle bends, thumb swings and circles, opposition, palm "
            "cupping, the wrist bent and swung with the glove's cuff in view) follow the "
            "animated hand slowly in front of the camera, in the view it names; the daemon "
            "films it continuously, measures every frame, pairs it with the "
            "glove at the frame's exposure (the camera's latency is estimated from the data), "
            "and once the motion is played, fits it and plays again the parts of it that "
            "label what the fit is least sure of, saying why, within 60 s. "
            "With --stills (or --quick, --resume, --manual) it is the still-prompt session: for "
            "each prompted pose "
            "(flat, fist, finger bends, spreads, thumb positions, grasps) move into the pose in "
            "front of the camera and hold still; once the hand has left the previous pose and "
            "held still near the prompt, the daemon captures a camera frame from inside the hold "
            "with its glove samples, measures the angles, and stores the capture durably; a "
            "frame in which the camera saw no hand is asked for again. Then the map is fitted, "
            "written to <profile_dir>/<subject>.json and activated live (and kept active across "
            "restarts). Ctrl-C or a timeout ends the session; --resume continues it. --redo is "
            "the quick re-don after putting the glove on again: by default about 8 s of guided "
            "motion (little-finger side to the camera bending the fingers a little, then the "
            "back spreading them), filmed like a video session; with --stills two held poses "
            "instead. Only the offsets of SUBJECT's profile are refitted; it is saved and "
            "activated. With an emulated glove (run --emulate) the synthetic subject follows "
            "the prompts itself."
        ),
    )
    p.add_argument("--subject", help="the user's profile name, e.g. alice")
    p.add_argument(
        "--cancel",
        action="store_true",
        help="end the daemon's open session (its captures stay on disk; --resume goes on)",
    )
    p.add_argument(
        "--stills",
        action="store_true",
        help="the still-prompt session (55 poses, each formed and held) instead of the video one;"
        " with --redo the two-pose re-don instead of the video re-don",
    )
    p.add_argument("--quick", action="store_true",
                   help="a short still-prompt pose set (12 poses)")  # fmt: skip
    p.add_argument("--resume", action="store_true",
                   help="go on with the subject's last still-prompt session")  # fmt: skip
    p.add_argument(
        "--redo",
        action="store_true",
        help="quick re-don after putting the glove on again: about 8 s of guided motion filmed "
        "(with --stills: two held poses), only the offsets of SUBJECT's profile refitted",
    )
    p.add_argument(
        "--prompts",
        metavar="DIR",
        help="also draw each prompt as a PNG into DIR (a video segment: its animation, 10 frames "
        "a second)",
    )
    p.add_argument(
        "--segments",
        type=int,
        default=None,
        metavar="N",
        help="the video session with only the first N segments of the guided motion (a short "
        "try; default all)",
    )
    p.add_argument(
        "--budget",
        type=float,
        default=None,
        metavar="S",
        help="the video session's time budget in seconds (default 60, the script's 51 s and "
        "what the guidance plays again; with --segments in proportion): more gives the "
        "guidance more time for what the fit is unsure of",
    )
    p.add_argument("--no-activate", action="store_true", help="fit but do not switch to it")
    p.add_argument(
        "--timeout",
        type=float,
        default=15.0,
        metavar="S",
        help="seconds to wait for a still hold per pose (default 15)",
    )
    p.add_argument(
        "--manual",
        action="store_true",
        help="press Enter when each pose is held, instead of the automatic detection (which "
        "waits for the hand to move from the last pose and then hold still)",
    )
    p.add_argument(
        "--retakes",
        type=int,
        default=3,
        metavar="N",
        help="attempts at a pose the camera could not measure before moving on (default 3)",
    )
    p.add_argument(
        "--hand-length",
        type=float,
        default=None,
        metavar="MM",
        help="the user's hand, wrist crease to the tip of the middle finger (the marker sheet's "
        "--hand-length; default 185, or the emulated subject's)",
    )
    add_daemon_arguments(p)
    return p


def main(args: argparse.Namespace) -> int:
    from handeyed.calibration.motion import BUDGET_RANGE_S
    from handeyed.errors import ConfigError, ControlRefused

    if not args.cancel and not args.subject:
        raise ConfigError("give the user's profile name (or --cancel)", source="command line",
                          key="--subject")  # fmt: skip
    video = not (args.stills or args.quick or args.resume or args.manual)
    for key, value in (("--segments", args.segments), ("--budget", args.budget)):
        if value is not None and not (video and not args.redo):
            raise ConfigError("is for the video session (not with --stills, --quick, --resume, "
                              "--manual or --redo)", source="command line", key=key)  # fmt: skip
    lo, hi = BUDGET_RANGE_S
    if args.budget is not None and not lo <= args.budget <= hi:
        raise ConfigError(f"must be {lo:g}..{hi:g} seconds, got {args.budget:g}",
                          source="command line", key="--budget")  # fmt: skip
    prompts_dir = Path(args.prompts) if args.prompts else None
    if prompts_dir:
        prompts_dir.mkdir(parents=True, exist_ok=True)
    with connect(args) as daemon:
        if args.cancel:
            ended = daemon.request("calibrate/cancel", {})["ended"]
            print(f"ended the session of {ended['subject'] or '(none open)'}; "
                  f"{len(ended['captured'])} captures are kept")  # fmt: skip
            return 0
        if args.redo:
            try:
                return _redo(daemon, args)
            except KeyboardInterrupt:
                daemon.request("calibrate/cancel", {})
                print("re-don cancelled; the profile is unchanged", file=sys.stderr)
                return 130
        short = {} if args.segments is None else {"segments": args.segments}
        if args.budget is not None:
            short["budget_s"] = args.budget
        # A refused start (another session open, no camera) ends here: that session is not ours.
        opening = {"subject": args.subject, "video": True, **short, **_hand(args)} if video else {
            "subject": args.subject, "quick": args.quick, "resume": args.resume, **_hand(args),
        }  # fmt: skip
        started = daemon.request("calibrate/start", opening)
        try:
            if video:
                return _video_session(daemon, args, started, prompts_dir)
            return _session(daemon, args, started, prompts_dir)
        except KeyboardInterrupt:
            daemon.request("calibrate/cancel", {})
            print("cancelled; the segments recorded so far are kept in the session (a new video "
                  "session starts over)" if video else
                  "cancelled; the captures so far are kept (go on with --resume)",
                  file=sys.stderr)  # fmt: skip
            return 130
        except ControlRefused:
            # A capture that timed out (nobody held still) or a fit that failed: end the session
            # so that the next start is not refused; what was captured stays on disk.
            daemon.request("calibrate/cancel", {})
            print("session ended; the captures so far are kept (go on with --resume)",
                  file=sys.stderr)  # fmt: skip
            raise


def _hand(args: argparse.Namespace) -> dict[str, float]:
    """The hand length for the daemon, when the command line gives one (else its default)."""
    return {} if args.hand_length is None else {"hand_length_mm": args.hand_length}


def _redo(daemon: Daemon, args: argparse.Namespace) -> int:
    from handeyed.calibration.controller import RETAKES, TURN_S

    body: dict[str, Any] = {"subject": args.subject, **_hand(args)}
    if args.stills:
        print("re-don: hold a flat hand with its little-finger side to the camera; once it is "
              f"captured, turn the back of the hand to the camera (within {TURN_S:g} s) and "
              "hold it there", flush=True)  # fmt: skip
        body |= {"stills": True, "timeout_s": args.timeout}
        # Every attempt the daemon may make at both poses, and the turn between them.
        out = daemon.request("calibrate/redo", body,
                             timeout=2 * RETAKES * (args.timeout + TURN_S) + 30.0)  # fmt: skip
    else:
        out = _redo_video(daemon, body)
    for joint, shift in sorted(out["shifts_deg"].items()):
        print(f"  {joint:14} offset {shift:+6.2f}°")
    if out.get("mode") == "video":
        latency = out.get("latency")
        print(f"re-don: {out['frames']} frames, {out['motion_s']:.1f} s of guided motion in "
              f"{out['user_time_s']:.1f} s (budget {out['budget_s']:.0f} s); camera latency "
              + (f"{latency['latency_ms']:.1f} ms (from the {latency['from']})" if latency
                 else "not estimated (frames paired at their stamps)"))  # fmt: skip
        labels = out["labels"].items()
        print("labels per joint (count, range °): " + ", ".join(
            f"{j} {v['count']}/{v['range_deg']:.0f}" for j, v in labels))  # fmt: skip
    print(f"active calibration: {out['id']}")
    return 0


def _redo_video(daemon: Daemon, body: dict[str, Any]) -> dict[str, Any]:
    """The video re-don: one request plays every segment; meanwhile the daemon's status says
    which segment is being filmed, and its prompt is printed as it starts."""
    from concurrent.futures import ThreadPoolExecutor

    from handeyed.calibration.motion import REDO_BUDGET_S, redo_script, script_duration_s

    script = redo_script()
    print(f"re-don: {len(script)} guided motions, about {script_duration_s(script):.0f} s; "
          "follow each prompt slowly in front of the camera", flush=True)  # fmt: skip
    prompts = {s.name: s for s in script}
    pool = ThreadPoolExecutor(1, thread_name_prefix="handeyed-redo")
    try:
        reply = pool.submit(daemon.request, "calibrate/redo", body,
                            timeout=REDO_BUDGET_S + 60.0)  # fmt: skip
        shown = None
        while not reply.done():
            mode = daemon.request("status").get("calibration_mode") or {}
            now = mode.get("next") if mode.get("mode") == "video" else None
            if now is not None and now != shown and now in prompts:
                segment = prompts[now]
                print(f"  now: {segment.prompt} ({segment.view} view, {segment.duration_s:.0f} s)",
                      flush=True)  # fmt: skip
                shown = now
            with contextlib.suppress(TimeoutError):
                reply.result(timeout=0.2)
        return reply.result()
    finally:
        # Ctrl-C: the caller cancels the re-don, which answers the request still waiting
        pool.shutdown(wait=False)


def _session(daemon: Daemon, args: argparse.Namespace, started: dict[str, Any],
             prompts_dir: Path | None) -> int:  # fmt: skip
    poses = started["poses"]
    todo = [p for p in poses if p["name"] not in set(started["captured"])]
    print(f"session {started['session']}: {len(poses)} poses, {len(todo)} to capture")
    skipped = []
    for i, pose in enumerate(todo, 1):
        if prompts_dir:
            _draw_prompt(pose, prompts_dir / f"{i:02d}-{pose['name']}.png")
        for attempt in range(1, max(1, args.retakes) + 1):
            how = "press Enter when you hold it" if args.manual else "move into it, hold still"
            print(f"[{i}/{len(todo)}] {pose['name']} ({pose['view']} view): {pose['prompt']}"
                  f" — {how} …", flush=True)  # fmt: skip
            if args.manual:
                input()
            body = {"pose": pose["name"], "timeout_s": args.timeout, "manual": args.manual}
            out = daemon.request("calibrate/capture", body, timeout=args.timeout + 30.0)
            if out["retake"] is None:
                print(f"    captured {out['samples']} samples, measured "
                      f"{len(out['measured'])} joints")  # fmt: skip
                break
            print(f"    again ({attempt}/{args.retakes}): {out['retake']}; then move the hand "
                  "out of the pose and back into it")  # fmt: skip
        else:
            skipped.append(pose["name"])
    if skipped:
        print(f"no usable capture of {', '.join(skipped)}: the fit goes on without them "
              "(--resume later captures them)")  # fmt: skip
    print("fitting …", flush=True)
    fit = daemon.request("calibrate/fit", {}, timeout=120.0)
    print(fit["report"])
    print(f"profile {fit['id']} written to {fit['path']}"
          + (f"; plot {fit['plot']}" if fit.get("plot") else ""))  # fmt: skip
    if not args.no_activate:
        active = daemon.request("calibrate/activate", {})
        print(f"active calibration: {active['active']['id']}")
    daemon.request("calibrate/cancel", {})
    return 0


def _video_session(daemon: Daemon, args: argparse.Namespace, started: dict[str, Any],
                   prompts_dir: Path | None) -> int:  # fmt: skip
    """Play the guided segments the daemon hands out, one by one, then fit and activate."""
    import time

    print(f"session {started['session']}: video calibration, {len(started['remaining'])} "
          f"segments, at most {started['budget_s']:.0f} s of guided motion",
          flush=True)  # fmt: skip
    first = time.monotonic()
    segment, i, judged = started["next_segment"], 0, False
    while segment is not None:
        i += 1
        if prompts_dir:
            _draw_animation(segment, prompts_dir / f"{i:02d}-{segment['name'].replace('#', '-')}")
        why = f" — again: {segment['why']}" if segment["why"] else ""
        print(f"[{i}] {segment['name']} ({segment['view']} view, {segment['duration_s']:.1f} s): "
              f"{segment['prompt']}{why}", flush=True)  # fmt: skip
        out = daemon.request("calibrate/capture", {}, timeout=segment["duration_s"] + 30.0)
        line = f"    {out['labelled']} of {out['frames']} frames labelled"
        if out["skipped"]:
            line += "; skipped " + ", ".join(f"{n} {r}" for r, n in out["skipped"].items())
        if out["camera"].get("behind"):
            line += f"; {out['camera']['behind']} dropped (the vision was behind)"
        print(line, flush=True)
        progress = out["progress"]
        if progress.get("uncertainty_deg") and not judged:
            judged = True
            print(_guidance_line(progress), flush=True)
        segment = progress["next_segment"]
    print(f"recorded in {time.monotonic() - first:.0f} s; fitting …", flush=True)
    fit = daemon.request("calibrate/fit", {}, timeout=120.0)
    print(fit["report"])
    latency = fit.get("latency")
    if latency:
        print(f"camera latency: {latency['latency_ms']:.1f} ms (estimated from "
              f"{len(latency['joints'])} joints)")  # fmt: skip
    else:
        print("camera latency: not estimated (too few labels); frames paired at their stamps")
    print(f"profile {fit['id']} written to {fit['path']}"
          + (f"; plot {fit['plot']}" if fit.get("plot") else ""))  # fmt: skip
    if not args.no_activate:
        active = daemon.request("calibrate/activate", {})
        print(f"active calibration: {active['active']['id']}")
    print(f"done in {time.monotonic() - first:.0f} s")
    daemon.request("calibrate/cancel", {})
    return 0


def _guidance_line(progress: dict[str, Any]) -> str:
    """What the guidance found once the script was played: its fit's time, the least certain
    joints, and how many parts it plays again."""
    sd = progress["uncertainty_deg"]
    labelled = {j for j, c in progress.get("labels", {}).items() if c.get("count")}
    worst = sorted(((j, v) for j, v in sd.items() if j in labelled), key=lambda kv: -kv[1])[:3]
    unlabelled = sorted(j for j in sd if j not in labelled)
    from handeyed.calibration.motion import motion_of

    parts = sum(motion_of(name) != name for name in progress["remaining"])
    line = (f"    guidance: the session so far fitted in {progress['judging_s']:.2f} s; least "
            f"certain {', '.join(f'{j} ±{v:.1f}°' for j, v in worst) or 'none labelled'}; "
            f"{parts} part(s) to play again")  # fmt: skip
    if unlabelled:  # no segment played labels them: they keep the population's spread
        line += f"; not labelled by what was played: {', '.join(unlabelled)}"
    return line


def _draw_animation(segment: dict[str, Any], directory: Path) -> None:
    from handeyed.calibration.motion import Segment
    from handeyed.vision.render import render_animation, save_png

    seg = Segment.from_json(segment)
    directory.mkdir(parents=True, exist_ok=True)
    for k, image in enumerate(render_animation(seg.target_at, seg.duration_s, seg.view)):
        save_png(directory / f"{k:03d}.png", image)


def _draw_prompt(pose: dict[str, Any], path: Path) -> None:
    from handeyed.vision.render import render_prompt, save_png

    save_png(path, render_prompt(pose["target"], pose["view"]))
