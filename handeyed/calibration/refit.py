"""Fit a profile from a stored calibration session: shared by ``handeyed fit`` and the daemon.

Pure and CPU-bound: the daemon calls :func:`fit_session` through ``asyncio.to_thread``.
"""

from __future__ import annotations

import datetime as _dt
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from handeyed.calibration.fit import FitData, FitResult, fit_profile
from handeyed.calibration.latency import LatencyEstimate
from handeyed.calibration.relabel import (
    LEANS_ON,
    GloveReading,
    Leaning,
    Relabelled,
    reading_var,
    refit_with_relabelling,
)
from handeyed.calibration.session import Session
from handeyed.errors import CalibrationError
from handeyed.hand import JOINT_INDEX, JOINT_NAMES
from handeyed.profile.format import Profile, save_profile
from handeyed.profile.store import shipped_generic_path

DEFAULT_MODELS = ("linear", "linear2", "coupled", "ridge", "poly")
#: The candidates for a video session. Its guided motion moves one joint group at a time, so a
#: model over every sensor (``ridge``) or with cross terms (``poly``) sees its other inputs
#: nearly constant in the frames that label a joint, and hundreds of labels make it a
#: candidate; its cross-validation, on frames of the same motions, cannot see how it swings
#: once those other joints move (measured: seed 7, ``best`` 17.7° with them, against ``paper``
#: 3.7°). The joint's own sensors and the known couplings are what the motion does vary.
VIDEO_MODELS = ("linear", "linear2", "coupled")
#: A video session's frames are cross-validated in blocks of this long (ns): neighbouring
#: frames see the same posture, so a fold holding out single frames would hide extrapolation.
VIDEO_GROUP_NS = 1_000_000_000


@dataclass(frozen=True)
class SessionFit:
    """A fit of one session: the data it saw (with its TM labels as inverted again, see
    ``relabelled``), the result, and the profile built from it; of a video session, the camera
    latency its frames were paired at (None: too little motion to estimate it, paired at 0)."""

    data: FitData
    result: FitResult
    profile: Profile
    latency: LatencyEstimate | None = None
    #: The video frames' TM labels inverted again before the last fit (None: none could be).
    relabelled: Relabelled | None = None


def session_fit_data(
    session: Session, *, use_truth: bool = False, latency_s: float | None = None
) -> FitData:
    """The fitter's input from a session as stored: mean counts of each hold and the vision
    labels; of a video session, each usable frame's labels with the counts at its exposure,
    paired at ``latency_s`` (default: estimated from the session). :func:`fit_session` fits
    these, then inverts a video frame's thumb TM labels again (:mod:`.relabel`) and fits once
    more.

    ``use_truth`` takes the synthetic truth instead of the vision labels (the ``oracle``).
    """
    return _session_rows(session, use_truth=use_truth, latency_s=latency_s)[0]


def _session_rows(
    session: Session, *, use_truth: bool, latency_s: float | None
) -> tuple[FitData, Leaning]:
    """:func:`session_fit_data`, and per row what its labels were inverted from (none for
    still captures and the truth)."""
    from handeyed.calibration.pairing import no_observations

    counts, angles, conf = session.label_arrays(use_truth=use_truth)
    groups = np.arange(len(counts))  # a still capture is independent of the others
    stamps = None
    observations = no_observations(len(counts))
    prompts = np.full((len(counts), len(JOINT_NAMES)), np.nan)
    motion = np.full(len(counts), -1, np.int64)
    if session.is_video:  # every usable frame of the video, paired at its exposure time
        from handeyed.calibration.video import video_rows

        rows, _ = video_rows(session, latency_s=latency_s)
        if use_truth:
            ok = np.isfinite(rows.truth).all(axis=1)
            v_angles, v_conf = rows.truth[ok], np.ones_like(rows.truth[ok])
            v_counts, v_t_ns = rows.counts[ok], rows.t_ns[ok]
            v_obs, v_prompts = no_observations(len(v_t_ns)), np.full_like(v_angles, np.nan)
            v_motion = rows.motion[ok]
        else:
            v_counts, v_angles, v_conf = rows.counts, rows.angles, rows.confidence
            v_t_ns, v_obs, v_prompts = rows.t_ns, rows.observations, rows.prompts
            v_motion = rows.motion
        counts = np.concatenate([counts, v_counts])
        angles = np.concatenate([angles, v_angles])
        conf = np.concatenate([conf, v_conf])
        observations = np.concatenate([observations, v_obs])
        prompts = np.concatenate([prompts, v_prompts])
        motion = np.concatenate([motion, v_motion])
        # Frames of the same second of motion are not independent: they are held out together.
        seconds = (v_t_ns // VIDEO_GROUP_NS).astype(np.int64)
        groups = np.concatenate([groups, len(groups) + seconds - seconds.min(initial=0)])
        stamps = np.concatenate([np.full(len(groups) - len(v_t_ns), -1, np.int64), v_t_ns])
    if len(counts) == 0:
        raise CalibrationError(f"{session.directory}: the session has no captures to fit")
    glove = session.meta["glove"]
    data = FitData(
        sensors=session.sensors,
        counts=counts,
        angles=angles,
        weights=conf,
        glove_model=str(glove.get("model", "cg2-22")),
        hand=str(glove.get("hand", "right")),
        subject=str(session.meta.get("subject", "")),
        groups=groups,
        stamps_ns=stamps,
    )
    return data, Leaning(observations, prompts, motion)


def fit_session(
    session: Session,
    *,
    models: Sequence[str] | None = None,
    profile_id: str | None = None,
    use_truth: bool = False,
    progress: Callable[[int, int, str], None] | None = None,
    fallback: Profile | str | None = "generic",
    latency: LatencyEstimate | None = None,
) -> SessionFit:
    """Fit every joint of ``session``; the profile is validated before it is returned.

    Joints the session could not label (no view measures them, e.g. the CMC joints) get the
    posterior of the population prior, which without labels *is* the generic map (with its
    between-user sd). Joints the fitter left out entirely (a model set without their sensors)
    keep the map of ``fallback`` (default: the shipped generic profile of this glove), marked
    ``"fit": {"source": "generic"}``, unless that map reads a sensor the fit found faulty.
    ``fallback=None`` leaves them out. ``models`` defaults to :data:`DEFAULT_MODELS`, for a
    video session :data:`VIDEO_MODELS`. A video session's frames are paired at ``latency``
    (another fit of the same session's :attr:`SessionFit.latency`), else at the latency
    estimated from it. A video session's thumb TM labels, which lean on the other TM angle,
    are inverted again at the prompt's and the first fit's reading of it and the session is
    fitted once more (:mod:`handeyed.calibration.relabel`; ``SessionFit.relabelled``).
    """
    if models is None:
        models = VIDEO_MODELS if session.is_video else DEFAULT_MODELS
    latency_s = None
    if session.is_video:
        if latency is None:
            from handeyed.calibration.video import session_latency

            latency = session_latency(session)
        latency_s = latency.latency_s if latency is not None else 0.0
    rows, leaning = _session_rows(session, use_truth=use_truth, latency_s=latency_s)

    def fit(angles: np.ndarray, confidence: np.ndarray) -> tuple[FitData, FitResult]:
        data = replace(rows, angles=angles, weights=confidence)
        return data, fit_profile(data, models=tuple(models), progress=progress)

    def glove_of(fitted: tuple[FitData, FitResult]) -> GloveReading:
        # the angles leaned on, as the first fit's posteriors read them at every row
        angles = np.full(rows.angles.shape, np.nan)
        var = np.full(rows.angles.shape, np.inf)
        for joint in set(LEANS_ON.values()) & set(fitted[1].posteriors):
            post, j = fitted[1].posteriors[joint], JOINT_INDEX[joint]
            angles[:, j] = post.reading_rad()
            var[:, j] = reading_var(post, fitted[0].angles[:, j], leaning.motion)
        return GloveReading(angles, var)

    # a video frame's TM labels lean on the other TM angle: taken again at a better estimate
    assert rows.weights is not None
    (data, result), relabelled = refit_with_relabelling(rows.angles, rows.weights, leaning,
                                                        fit, glove_of)  # fmt: skip
    draft: dict[str, Any] = dict(result.profile)
    if profile_id:
        draft["id"] = profile_id
    elif not draft.get("id"):
        stamp = _dt.datetime.now(_dt.UTC).strftime("%Y%m%dT%H%M%SZ")
        draft["id"] = f"{data.subject or 'profile'}-{stamp}"
    profile = Profile.from_dict(draft, source=f"fit of {session.directory}")
    fallback_profile: Profile | None
    if isinstance(fallback, str):  # "generic": the shipped profile of this glove
        bits = int(session.meta["glove"].get("bits", 8))
        fallback_profile = _shipped_generic(data.glove_model, bits)
    else:
        fallback_profile = fallback
    if fallback_profile is not None:
        profile = with_fallback(profile, fallback_profile)
    return SessionFit(data, result, profile, latency, relabelled)


def _shipped_generic(glove_model: str, bits: int) -> Profile | None:
    try:
        return Profile.load(shipped_generic_path(glove_model, bits))
    except (KeyError, CalibrationError):
        return None


def with_fallback(profile: Profile, fallback: Profile) -> Profile:
    """``profile`` with the joints it lacks taken from ``fallback`` (each marked
    ``"fit": {"source": fallback id}``; never a map over one of ``profile``'s faulty sensors),
    validated again."""
    data = profile.to_dict()
    sensors = set(profile.sensors) - set(profile.faulty_sensors)
    joints = dict(data["joints"])
    for name, entry in fallback.to_dict()["joints"].items():
        # a map on a faulty sensor would publish a constant: the joint stays out (0.0)
        if name in joints or not set(entry.get("sensors", [])) <= sensors:
            continue
        joints[name] = {**entry, "fit": {"source": str(fallback.id)}}
    return Profile.from_dict({**data, "joints": joints}, source=f"{profile.id} + {fallback.id}")


def write_profile(fit: SessionFit, path: str | Path) -> Path:
    """Save the fitted profile atomically; returns the path."""
    path = Path(path)
    save_profile(fit.profile, path)
    return path
