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

The wrist is not part of the posture fit and is not scored. Held-out poses are seen through the
subject's full sensor response with noise, quantisation and clipping.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from handeyed.calibration.capture import RecordTap, prompt_and_capture
from handeyed.calibration.fit import profile_for_model
from handeyed.calibration.refit import fit_session, with_fallback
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

GROUPS = ("flexion", "abduction", "thumb", "dip")
MODELS = ("generic", "paper", "ridge", "poly", "best", "oracle")
SCORED = tuple(j.name for j in JOINT_BY_NAME.values() if j.group is not JointGroup.WRIST)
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

    def as_json(self) -> dict[str, Any]:
        return {
            "subject": self.subject,
            "glove": self.glove_model,
            "poses": self.poses,
            "captures": self.captures,
            "held_out": self.held_out,
            "models": self.models,
            "vision": self.vision,
            "chosen": self.chosen,
            "session": self.session_dir,
        }


def _rmse(err_deg: np.ndarray) -> float:
    e = err_deg[np.isfinite(err_deg)]
    return float(np.sqrt(np.mean(e**2))) if e.size else float("nan")


def score(angles: np.ndarray, truth: np.ndarray) -> dict[str, Any]:
    """``{"rmse_deg": {group…, "all"}, "per_joint_deg": {joint: rmse}}`` of (n, 25) radians."""
    err = np.degrees(angles - truth)
    per_joint = {j: _rmse(err[:, JOINT_NAMES.index(j)]) for j in SCORED}
    groups: dict[str, float] = {}
    for g in GROUPS:
        cols = [JOINT_NAMES.index(j) for j in SCORED if _GROUP_OF[j] == g]
        groups[g] = _rmse(err[:, cols])
    groups["all"] = _rmse(err[:, [JOINT_NAMES.index(j) for j in SCORED]])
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
    """RMSE (degrees) of the vision labels against the synthetic truth, by group and joint."""
    errs: dict[str, list[float]] = {}
    for cap in session.captures():
        if cap.truth is None:
            continue
        for joint, value in cap.angles.items():
            if joint in cap.truth:
                errs.setdefault(joint, []).append(np.degrees(value - cap.truth[joint]))
    per_joint = {j: _rmse(np.asarray(v)) for j, v in sorted(errs.items())}
    groups = {}
    for g in (*GROUPS, "all"):
        vals = [e for j, v in errs.items() if g == "all" or _GROUP_OF.get(j) == g for e in v]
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

    async def feed() -> None:
        async for record in driver.records():
            tap.push(record)

    feeder = asyncio.create_task(feed())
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
        feeder.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await feeder
        await driver.close()
        user.release()
        camera.close()
    return done


def evaluate(
    subject_path: str | None,
    *,
    model: str = "cg2-22",
    poses: int | None = None,
    held_out: int = 500,
    seed: int = 0,
    session_dir: str | None = None,
    progress: Progress = lambda _: None,
) -> Evaluation:
    """Run the whole loop and score it. See the module docstring."""
    from handeyed.emulator.subject import Subject
    from handeyed.poses import random_poses

    subject = Subject.load(subject_path) if subject_path else Subject.default()
    glove = GLOVE_MODELS[model]
    prompts = select_poses(poses)
    with contextlib.ExitStack() as stack:
        directory = session_dir or stack.enter_context(
            tempfile.TemporaryDirectory(prefix="handeyed-eval-")
        )
        session = Session.create(
            Path(directory) / "session" if not session_dir else directory,
            subject=subject.name,
            glove={"model": model, "sensors": list(glove.sensors), "hand": subject.hand,
                   "bits": 8},
            camera={"source": "synthetic", "seed": seed},
            poses=prompts, hand_length_mm=subject.hand_length_mm,
        )  # fmt: skip
        progress(f"calibrating {subject.name} on an emulated {model}: {len(prompts)} prompts")
        world = stack.enter_context(SyntheticWorld(subject, model=model, seed=seed))
        n_caps = asyncio.run(run_captures(world, prompts, session, seed=seed, progress=progress))
        progress("fitting (vision labels, and the true angles for the oracle) …")
        fit = fit_session(session)
        oracle = fit_session(session, use_truth=True)
        generic, _ = ProfileStore(None, model).load("generic")

        def one_model(result_model: str, result: Any) -> Profile:
            return with_fallback(profile_for_model(result, result_model), generic)

        profiles = {
            "generic": generic,
            "paper": one_model("paper", fit.result),
            "ridge": one_model("ridge", fit.result),
            "poly": one_model("poly", fit.result),
            "best": fit.profile,
            "oracle": oracle.profile,
        }
        progress(f"scoring {held_out} held-out poses …")
        rng = np.random.default_rng(seed + 1_000_003)
        truth = random_poses(rng, held_out, subject=subject)
        counts = subject.sensor_counts(truth, glove, rng).astype(float)
        models = {
            name: score(Mapper.from_profile(p, glove.sensors).map_batch(counts), truth)
            for name, p in profiles.items()
        }
        vision = vision_label_error(session)
        return Evaluation(
            subject=subject.name,
            glove_model=model,
            poses=len(prompts),
            captures=n_caps,
            held_out=held_out,
            models=models,
            vision=vision,
            chosen=dict(fit.result.chosen),
            session_dir=str(session.directory) if session_dir else "",
        )


def format_table(ev: Evaluation) -> str:
    """A readable summary: RMSE by group for each model, and the vision label error."""
    lines = [
        f"subject {ev.subject}, {ev.glove_model}: {ev.poses} prompts, {ev.captures} captures, "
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
    return "\n".join(lines)


def write_json(ev: Evaluation, path: str | Path) -> None:
    Path(path).write_text(json.dumps(ev.as_json(), indent=2, allow_nan=True) + "\n")
