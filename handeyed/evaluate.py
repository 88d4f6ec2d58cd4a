"""The closed loop, scored against the truth (DESIGN §6).

A synthetic subject wears an emulated glove (a real pty, read by the real driver). It follows
the calibration prompts imperfectly; the synthetic camera renders what its hand really does;
each capture goes through the vision pipeline into a session on disk; the fitter builds the
profiles; then held-out random poses of the same subject are mapped by every model and compared
with the true angles, in degrees:

* ``generic``: the shipped profile (no calibration);
* ``paper``: the paper's linear/linear2 maps (Table 2 sensors), fitted on the vision labels;
* ``ridge``, ``poly``: one model for every joint, fitted on the vision labels;
* ``best``: the per-joint choice the fit makes (what ``handeyed fit`` writes);
* ``oracle``: the same models fitted on the *true* angles of the same captures, which separates
  mapping error from vision error.

Groups: ``flexion``, ``abduction``, ``thumb``, ``dip``, ``wrist`` (pitch and yaw), and ``all``
(the 23 posture joints: the wrist is scored in its own group, not in ``all``). Held-out poses
are seen through the subject's full sensor response with noise, quantisation and clipping.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from handeyed.calibration.capture import RecordTap, prompt_and_capture
from handeyed.calibration.fit import profile_for_model
from handeyed.calibration.latency import LatencyEstimate
from handeyed.calibration.refit import DEFAULT_MODELS, fit_session, with_fallback
from handeyed.calibration.session import Session
from handeyed.glove import GloveDriver
from handeyed.gloves import GLOVE_MODELS
from handeyed.hand import JOINT_BY_NAME, JOINT_NAMES, JointGroup
from handeyed.poses import pose_set
from handeyed.profile.format import Profile
from handeyed.profile.mapper import Mapper
from handeyed.profile.store import ProfileStore
from handeyed.records import CapturePose
from handeyed.synthetic.world import SyntheticWorld

GROUPS = ("flexion", "abduction", "thumb", "dip", "wrist")
MODELS = ("generic", "paper", "ridge", "poly", "best", "oracle")
#: The joints ``all`` is over: the 23 posture joints (the wrist has its own group).
POSTURE = tuple(j.name for j in JOINT_BY_NAME.values() if j.group is not JointGroup.WRIST)
_GROUP_OF = {j.name: j.group.value for j in JOINT_BY_NAME.values()}

Progress = Callable[[str], None]


@dataclass(frozen=True)
class Evaluation:
    """The contract JSON (see :meth:`as_json`) plus what the table needs."""

    subject: str
    glove_model: str
    poses: int
    captures: int
    held_out: int
    models: dict[str, dict[str, Any]]
    vision: dict[str, Any]
    chosen: dict[str, str]
    session_dir: str
    #: The video session's extras (``mode``, ``user_time_s``, ``labels``, ``latency_ms``,
    #: ``segments``, ``redo``); empty for a still-prompt session.
    video: dict[str, Any] = field(default_factory=dict)

    def as_json(self) -> dict[str, Any]:
        return {
            "mode": "video" if self.video else "stills",
            "subject": self.subject,
            "glove": self.glove_model,
            "poses": self.poses,
            "captures": self.captures,
            "held_out": self.held_out,
            "models": self.models,
            "vision": self.vision,
            "chosen": self.chosen,
            "session": self.session_dir,
            **self.video,
        }


def _rmse(err_deg: np.ndarray) -> float:
    e = err_deg[np.isfinite(err_deg)]
    return float(np.sqrt(np.mean(e**2))) if e.size else float("nan")


def score(angles: np.ndarray, truth: np.ndarray) -> dict[str, Any]:
    """``{"rmse_deg": {group…, "all"}, "per_joint_deg": {joint: rmse}}`` of (n, 25) radians
    (``all``: the posture joints)."""
    err = np.degrees(angles - truth)
    per_joint = {j: _rmse(err[:, JOINT_NAMES.index(j)]) for j in JOINT_NAMES}
    groups: dict[str, float] = {}
    for g in GROUPS:
        cols = [JOINT_NAMES.index(j) for j in JOINT_NAMES if _GROUP_OF[j] == g]
        groups[g] = _rmse(err[:, cols])
    groups["all"] = _rmse(err[:, [JOINT_NAMES.index(j) for j in POSTURE]])
    return {"rmse_deg": groups, "per_joint_deg": per_joint}


def select_poses(n: int | None) -> list[CapturePose]:
    """``n`` prompts spread over the full pose set (all of it when None; repeated if more)."""
    full = pose_set()
    if n is None or n <= len(full):
        return full if n is None else pose_set(count=n)
    # More prompts than the set: go round again (the user's rendition differs each time).
    return [replace(full[i % len(full)], name=f"{full[i % len(full)].name}#{i // len(full)}")
            for i in range(n)]  # fmt: skip


def vision_label_error(session: Session) -> dict[str, Any]:
    """RMSE (degrees) of the vision labels against the synthetic truth, by group and joint
    (``all``: the posture joints' labels)."""
    errs: dict[str, list[float]] = {}
    for cap in session.captures():
        if cap.truth is None:
            continue
        for joint, value in cap.angles.items():
            if joint in cap.truth:
                errs.setdefault(joint, []).append(np.degrees(value - cap.truth[joint]))
    if session.is_video:
        from handeyed.calibration.video import session_track

        labels, _ = session_track(session)
        err = np.degrees(labels.angles - labels.truth)
        for j, joint in enumerate(JOINT_NAMES):
            e = err[:, j][np.isfinite(err[:, j])]
            if e.size:
                errs.setdefault(joint, []).extend(e.tolist())
    per_joint = {j: _rmse(np.asarray(v)) for j, v in sorted(errs.items())}
    groups = {}
    for g in (*GROUPS, "all"):
        vals = [
            e
            for j, v in errs.items()
            if (j in POSTURE if g == "all" else _GROUP_OF.get(j) == g)
            for e in v
        ]
        groups[g] = _rmse(np.asarray(vals)) if vals else float("nan")
    counts = {j: len(v) for j, v in sorted(errs.items())}
    return {"label_rmse_deg": groups, "per_joint_deg": per_joint, "labels": counts}


async def run_captures(
    world: SyntheticWorld,
    poses: list[CapturePose],
    session: Session,
    *,
    seed: int,
    progress: Progress,
) -> int:
    """The world's emulated glove read by the real driver, its simulated user and synthetic
    camera: one capture per pose."""
    rng = np.random.default_rng(seed)
    driver = GloveDriver(world.port(), model=world.model, rate_hz=100.0, mode="poll")
    await driver.start()
    tap = RecordTap()
    feeder = asyncio.create_task(driver.deliver(tap.push))  # ends with driver.close()
    user = world.user(rng)
    # The simulated user holds its imperfect pose on the glove: the camera adds none.
    camera = world.camera(finger_deg=0.0)
    done = 0
    try:
        for i, pose in enumerate(poses, 1):
            outcome = await prompt_and_capture(pose, prompter=user, tap=tap, camera=camera,
                                               session=session, hand=world.subject.hand,
                                               hand_length_mm=world.subject.hand_length_mm,
                                               keep_truth=True)  # fmt: skip
            done += 1
            note = (
                f"vision: {outcome.vision_error}"
                if outcome.vision_error
                else (f"{len(outcome.measured)} joints measured")
            )
            progress(f"  capture {i}/{len(poses)} {pose.name} ({pose.view}): {note}")
    finally:
        await driver.close()
        await feeder
        user.release()
        camera.close()
    return done


#: Kept beside a session by ``evaluate --session DIR`` so that ``--rescore DIR`` can score the
#: same frames again: how the session was made (seed, glove model, fps) and what it gave.
RUN_FILE = "evaluation.json"
#: The subject the session was made with, as ``handeyed subject new`` writes it.
SUBJECT_FILE = "subject.toml"
#: What a video run's JSON says of the session itself, which a rescore keeps.
_SESSION_KEYS = ("user_time_s", "labels", "latency_ms", "segments")


def evaluate(
    subject_path: str | None,
    *,
    model: str = "cg2-22",
    poses: int | None = None,
    held_out: int = 500,
    seed: int = 0,
    session_dir: str | None = None,
    progress: Progress = lambda _: None,
    stills: bool = False,
    redo: bool = True,
    segments: int | None = None,
    fps: float = 30.0,
) -> Evaluation:
    """Run the whole loop and score it. See the module docstring.

    By default the calibration is the video session (:mod:`handeyed.synthetic.video_session`,
    on virtual time: the same seed gives the same JSON) followed by a re-don (``redo``);
    ``stills`` runs the still-prompt session instead (``poses`` prompts, on a pty glove in real
    time). ``segments`` plays only the script's first N segments and ``fps`` sets the
    synthetic camera's frame rate (quick runs). With ``session_dir`` the session is kept there,
    with :data:`RUN_FILE` and :data:`SUBJECT_FILE` for :func:`rescore`.
    """
    from handeyed.emulator.subject import Subject

    subject = Subject.load(subject_path) if subject_path else Subject.default()
    prompts = select_poses(poses) if stills else []
    with contextlib.ExitStack() as stack:
        directory = session_dir or stack.enter_context(
            tempfile.TemporaryDirectory(prefix="handeyed-eval-")
        )
        root = Path(directory) / "session" if not session_dir else Path(directory)
        session = _new_session(root, subject, model, seed, prompts, video=not stills)
        extras: dict[str, Any] = {}
        if stills:
            progress(f"calibrating {subject.name} on an emulated {model}: {len(prompts)} prompts")
            world = stack.enter_context(SyntheticWorld(subject, model=model, seed=seed))
            n_caps = asyncio.run(run_captures(world, prompts, session, seed=seed,
                                              progress=progress))  # fmt: skip
        else:
            from handeyed.calibration.motion import default_script

            script = default_script()[:segments] if segments else None
            run = _video_calibration(subject, model, seed, session, progress, script=script,
                                     fps=fps)  # fmt: skip
            n_caps = sum(t["labelled"] for t in run.takes)
        fit, models = _fit_and_score(session, subject, model, seed, held_out, stills, progress)
        if not stills:
            extras = _video_extras(run, fit.latency)
            if redo:
                extras["redo"] = _redo_block(subject, model, seed, fit.profile, fit.latency,
                                             held_out, Path(directory), progress, fps)  # fmt: skip
        ev = Evaluation(
            subject=subject.name,
            glove_model=model,
            poses=len(prompts) if stills else len(extras.get("segments", [])),
            captures=n_caps,
            held_out=held_out,
            models=models,
            vision=vision_label_error(session),
            chosen=dict(fit.result.chosen),
            session_dir=str(session.directory) if session_dir else "",
            video=extras,
        )
        if session_dir:
            (root / SUBJECT_FILE).write_text(subject.to_toml())
            run_info = {"seed": seed, "model": model, "fps": fps, "stills": stills}
            (root / RUN_FILE).write_text(json.dumps({"run": run_info, "result": ev.as_json()},
                                                    indent=2, allow_nan=True) + "\n")  # fmt: skip
        return ev


def rescore(directory: str | Path, *, held_out: int | None = None,
            progress: Progress = lambda _: None) -> Evaluation:  # fmt: skip
    """Score a session kept by ``evaluate --session DIR`` again, with this version's fitter:
    the same frames and labels, fitted and scored on the same held-out poses (``held_out``,
    default the run's count), the re-don refitted from its stored frames too. What the session
    itself measured (user time, labels per joint, the true latency, the segments) is the
    stored run's; the fit's parts (every model's scores, the chosen maps, the latency
    estimate, the re-don's scores) are new. The same code gives the run's JSON exactly."""
    from handeyed.emulator.subject import Subject
    from handeyed.errors import ConfigError

    root = Path(directory)
    run_path = root / RUN_FILE
    if not run_path.is_file():
        raise ConfigError(f"not found: {root} is not a session kept by 'handeyed evaluate "
                          f"--session DIR'", source=str(run_path))  # fmt: skip
    try:
        kept = json.loads(run_path.read_text())
        run, before = kept["run"], kept["result"]
        seed, model, stills = int(run["seed"]), str(run["model"]), bool(run["stills"])
        if model not in GLOVE_MODELS:
            raise ConfigError(f"unknown glove model {model!r}", source=str(run_path),
                              key="run.model")  # fmt: skip
        poses, captures = int(before["poses"]), int(before["captures"])
        n = int(before["held_out"]) if held_out is None else held_out
        # what the session measured, kept; the latency estimate and the re-don's scores are
        # the fit's, made again below
        measured = {} if stills else {k: before[k] for k in _SESSION_KEYS}
        redo_s = float(before["redo"]["user_time_s"]) if "redo" in before else None
    except (ValueError, TypeError, KeyError) as exc:
        raise ConfigError(f"unreadable run record: {exc!r}", source=str(run_path)) from exc
    subject = Subject.load(root / SUBJECT_FILE)
    session = Session.open(root)
    fit, models = _fit_and_score(session, subject, model, seed, n, stills, progress)
    extras: dict[str, Any] = dict(measured)
    if not stills:
        extras["latency_ms"] = {**measured["latency_ms"],
                                "estimated": _latency_estimate_ms(fit.latency)}  # fmt: skip
        if redo_s is not None and (root / "redo").is_dir():
            progress("re-don: refitting the offsets from the stored re-don session")
            again = _redonned(subject, seed)
            extras["redo"] = {"user_time_s": redo_s,
                              **_redo_score(again, model, seed, fit.profile, fit.latency, n,
                                            Session.open(root / "redo"))}  # fmt: skip
    return Evaluation(
        subject=subject.name,
        glove_model=model,
        poses=poses,
        captures=captures,
        held_out=n,
        models=models,
        vision=vision_label_error(session),
        chosen=dict(fit.result.chosen),
        session_dir=str(session.directory),
        video=extras,
    )


def _fit_and_score(
    session: Session,
    subject: Any,
    model: str,
    seed: int,
    held_out: int,
    stills: bool,
    progress: Progress,
) -> tuple[Any, dict[str, dict[str, Any]]]:
    """The session fitted (vision labels; the true angles for the oracle) and every model's
    profile scored on ``held_out`` poses: the calibration fit, and the scores by model."""
    progress("fitting (vision labels, and the true angles for the oracle) …")
    fit = fit_session(session)
    # the same frames, paired at the same latency (estimated once, from the vision labels)
    oracle = fit_session(session, use_truth=True, latency=fit.latency)
    # every model, for their one-model-for-all rows (a video fit's candidates are fewer)
    every = fit if stills else fit_session(session, models=DEFAULT_MODELS,
                                           latency=fit.latency)  # fmt: skip
    generic, _ = ProfileStore(None, model).load("generic")

    def one_model(result_model: str, result: Any) -> Profile:
        return with_fallback(profile_for_model(result, result_model), generic)

    profiles = {
        "generic": generic,
        "paper": one_model("paper", fit.result),
        "ridge": one_model("ridge", every.result),
        "poly": one_model("poly", every.result),
        "best": fit.profile,
        "oracle": oracle.profile,
    }
    progress(f"scoring {held_out} held-out poses …")
    glove = GLOVE_MODELS[model]
    return fit, {name: held_out_score(p, subject, glove, held_out, seed)
                 for name, p in profiles.items()}  # fmt: skip


def held_out_score(profile: Profile, subject: Any, glove: Any, n: int, seed: int) -> dict[str, Any]:
    """:func:`score` of ``profile`` on ``n`` held-out random poses of ``subject`` (the same
    poses and sensor noise for every profile of one seed), seen through its full response."""
    from handeyed.poses import random_poses

    rng = np.random.default_rng(seed + 1_000_003)
    truth = random_poses(rng, n, subject=subject)
    counts = subject.sensor_counts(truth, glove, rng).astype(float)
    return score(Mapper.from_profile(profile, glove.sensors).map_batch(counts), truth)


def _new_session(directory: Path, subject: Any, model: str, seed: int,
                 prompts: list[CapturePose], *, video: bool) -> Session:  # fmt: skip
    glove = GLOVE_MODELS[model]
    return Session.create(
        directory,
        subject=subject.name,
        glove={"model": model, "sensors": list(glove.sensors), "hand": subject.hand, "bits": 8},
        camera={"source": "synthetic", "seed": seed},
        poses=prompts, hand_length_mm=subject.hand_length_mm,
        video={"script": "default"} if video else None,
    )  # fmt: skip


def _video_calibration(subject: Any, model: str, seed: int, session: Session,
                       progress: Progress, script: Any = None, plan: Any = None,
                       fps: float = 30.0) -> Any:  # fmt: skip
    """The video session of ``subject`` on a virtual glove, into ``session``: ``plan``, or the
    whole guided motion (``script``, default :func:`default_script`) within its budget."""
    from handeyed.calibration.guidance import Plan, sensed_joints
    from handeyed.calibration.motion import budget_for, default_script, script_duration_s
    from handeyed.calibration.uncertainty import session_uncertainty
    from handeyed.synthetic.video_session import run_video_session
    from handeyed.vision.synthetic import CameraTiming

    if plan is None:
        script = default_script() if script is None else script
        # the judge takes no virtual time: computing stops the virtual clock
        plan = Plan(script, budget_for(script), sensed=sensed_joints(model),
                    judge=lambda: session_uncertainty(session))  # fmt: skip
    script = plan.script
    progress(f"calibrating {subject.name} on an emulated {model} from video: {len(script)} "
             f"segments, {script_duration_s(script):.0f} s of guided motion")  # fmt: skip
    with SyntheticWorld(subject, model=model, seed=seed, link="virtual") as world:
        return run_video_session(world, session, plan, seed=seed, progress=progress,
                                 timing=CameraTiming.drawn(seed, fps=fps))  # fmt: skip


def _video_extras(run: Any, estimate: LatencyEstimate | None) -> dict[str, Any]:
    """The JSON a video evaluation adds: user time, labels per joint, the latency (``estimate``,
    the calibration fit's), segments."""
    # The glove stamps its records a few ms after sampling them; what pairing needs is the
    # camera's delay relative to that, so the truth is the difference.
    true_s = run.timing.latency_s - run.glove_delay_s
    return {
        "user_time_s": round(run.user_time_s, 3),
        "labels": run.plan.labels_json(),
        "latency_ms": {
            "true": round(true_s * 1e3, 2),
            "estimated": _latency_estimate_ms(estimate),
            "camera": round(run.timing.latency_s * 1e3, 2),
            "glove_stamp": round(run.glove_delay_s * 1e3, 2),
        },
        "segments": run.takes,
    }


def _latency_estimate_ms(estimate: LatencyEstimate | None) -> float | None:
    """The JSON's ``latency_ms.estimated``: ``estimate`` in ms, or None when not estimated."""
    return round(estimate.latency_s * 1e3, 2) if estimate else None


def _redonned(subject: Any, seed: int) -> Any:
    """The subject after taking the glove off and on (offsets redrawn within the real spread;
    the same for one seed)."""
    from handeyed.synthetic.redon import redonned

    return redonned(subject, np.random.default_rng([seed, 0x4ED0]))


def _redo_block(subject: Any, model: str, seed: int, profile: Profile,
                latency: LatencyEstimate | None, held_out: int, directory: Path,
                progress: Progress, fps: float = 30.0) -> dict[str, Any]:  # fmt: skip
    """The subject re-dons the glove, the video re-don runs (into ``directory``/redo), and
    :func:`_redo_score` scores it."""
    from handeyed.calibration.guidance import redo_plan

    again = _redonned(subject, seed)
    session = _new_session(directory / "redo", again, model, seed + 1, [], video=True)
    progress("re-don: the subject takes the glove off and on; the quick re-don runs")
    run = _video_calibration(again, model, seed + 1, session, progress, plan=redo_plan(model),
                             fps=fps)  # fmt: skip
    return {"user_time_s": round(run.user_time_s, 3),
            **_redo_score(again, model, seed, profile, latency, held_out, session)}  # fmt: skip


def _redo_score(again: Any, model: str, seed: int, profile: Profile,
                latency: LatencyEstimate | None, held_out: int,
                session: Session) -> dict[str, Any]:  # fmt: skip
    """The re-don ``session``'s offsets-only refit of ``profile`` (paired at the calibration's
    ``latency``) scored against the re-donned subject ``again``'s truth, with the stale
    profile, not refitted, for comparison."""
    from handeyed.calibration.redo import refit_offsets_video

    redo = refit_offsets_video(profile, session, new_id=f"{profile.id}-redo",
                               latency=latency)  # fmt: skip
    glove = GLOVE_MODELS[model]
    scored = held_out_score(redo.profile, again, glove, held_out, seed)
    stale = held_out_score(profile, again, glove, held_out, seed)
    return {
        "rmse_deg": scored["rmse_deg"],
        "per_joint_deg": scored["per_joint_deg"],
        "stale_rmse_deg": stale["rmse_deg"],
        "shifts_deg": {j: round(v, 3) for j, v in sorted(redo.shifts_deg.items())},
    }


def format_table(ev: Evaluation) -> str:
    """A readable summary: RMSE by group for each model, and the vision label error."""
    lines = [
        f"subject {ev.subject}, {ev.glove_model}: {ev.poses} "
        f"{'segments' if ev.video else 'prompts'}, {ev.captures} "
        f"{'labelled frames' if ev.video else 'captures'}, "
        f"{ev.held_out} held-out poses (RMSE, degrees)",
        "",
        f"{'model':8} " + " ".join(f"{g:>10}" for g in (*GROUPS, "all")),
    ]
    for name in MODELS:
        r = ev.models[name]["rmse_deg"]
        lines.append(f"{name:8} " + " ".join(f"{r[g]:10.2f}" for g in (*GROUPS, "all")))
    v = ev.vision["label_rmse_deg"]
    lines += ["", "vision labels vs truth: " + ", ".join(
        f"{g} {v[g]:.2f}" for g in (*GROUPS, "all") if np.isfinite(v[g]))]  # fmt: skip
    worst = sorted(ev.models["best"]["per_joint_deg"].items(), key=lambda kv: -kv[1])[:5]
    lines.append("worst joints (best model): " + ", ".join(f"{j} {e:.1f}" for j, e in worst))
    if ev.video:
        lat = ev.video["latency_ms"]
        est = "not estimated" if lat["estimated"] is None else f"{lat['estimated']:.1f} ms"
        lines.append(f"video: user time {ev.video['user_time_s']:.1f} s, latency {est} "
                     f"(true {lat['true']:.1f} ms)")  # fmt: skip
        labels = ev.video["labels"]
        lines.append("labels per joint (count, range °): " + ", ".join(
            f"{j} {v['count']}/{v['range_deg']:.0f}" for j, v in labels.items()))  # fmt: skip
        if "redo" in ev.video:
            r = ev.video["redo"]
            lines.append(f"re-don ({r['user_time_s']:.1f} s): all {r['rmse_deg']['all']:.2f}° "
                         f"(not refitted: {r['stale_rmse_deg']['all']:.2f}°)")  # fmt: skip
    return "\n".join(lines)


def write_json(ev: Evaluation, path: str | Path) -> None:
    Path(path).write_text(json.dumps(ev.as_json(), indent=2, allow_nan=True) + "\n")
