"""Quick re-don: after the glove is taken off and put on again, refit only the offsets.

Putting a glove on again shifts where each bend sensor sits over its joint; the gains barely
change, the offsets do (calibration-literature §2: repeatability between wearings is a few
degrees). So instead of a whole session, a few seconds of guided motion are filmed (the video
re-don, :func:`~handeyed.calibration.motion.redo_script`; or two still poses) and each joint's
intercept is moved so that the active map agrees with what the camera measured (the median
residual). Slopes, cross-coupling terms and gains are kept. ``handeyed evaluate`` and the
daemon's ``calibrate/redo`` refit through the same functions.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from handeyed.calibration.latency import LatencyEstimate
from handeyed.calibration.session import Session
from handeyed.errors import CalibrationError
from handeyed.hand import JOINT_INDEX, JOINT_NAMES
from handeyed.profile.format import Profile
from handeyed.records import Capture


def refit_offsets(
    profile: Profile, captures: Sequence[Capture], sensors: Sequence[str], *, new_id: str
) -> tuple[Profile, dict[str, float]]:
    """``profile`` with each measured joint's intercept shifted to fit ``captures``.

    ``sensors`` is the record order of the captures' counts. Returns the new profile (id
    ``new_id``) and the shift applied to each joint, in degrees (positive: the old map read too
    low). Joints no capture measured keep their intercept.
    """
    if not captures:
        raise CalibrationError("re-don needs at least one capture")
    counts = np.asarray([cap.counts for cap in captures], dtype=float)
    angles = np.full((len(captures), len(JOINT_NAMES)), np.nan)
    for i, cap in enumerate(captures):
        for joint, value in cap.angles.items():
            if joint in JOINT_INDEX:
                angles[i, JOINT_INDEX[joint]] = value
    return refit_offsets_rows(profile, counts, angles, sensors, new_id=new_id)


def refit_offsets_rows(
    profile: Profile, counts: np.ndarray, angles: np.ndarray, sensors: Sequence[str], *,
    new_id: str,
) -> tuple[Profile, dict[str, float]]:  # fmt: skip
    """:func:`refit_offsets` on rows: ``counts`` (n, S) in ``sensors`` order, measured
    ``angles`` (n, 25) radians, NaN where not measured (a video re-don's frames). The shift is
    the median residual, so a mislabelled frame does not move it."""
    if len(counts) == 0:
        raise CalibrationError("re-don needs at least one capture")
    col = {s: i for i, s in enumerate(sensors)}
    data: dict[str, Any] = profile.to_dict()
    shifts: dict[str, float] = {}
    for joint, jm in profile.joints.items():
        if jm.model == "ratio" or not jm.sensors or jm.gain == 0:
            continue
        j = JOINT_INDEX[joint]
        residuals = []
        for row, angle in zip(counts, angles[:, j], strict=True):
            if not np.isfinite(angle):
                continue
            predicted = float(jm.angle(row[[col[s] for s in jm.sensors]]))
            residuals.append(angle / jm.gain - predicted)
        if residuals:
            delta = float(np.median(residuals) if len(residuals) > 4 else np.mean(residuals))
            data["joints"][joint]["intercept"] = jm.intercept + delta
            shifts[joint] = float(np.degrees(delta * jm.gain))
    if not shifts:
        raise CalibrationError("the re-don captures measured no joint the profile maps")
    data["id"] = new_id
    return Profile.from_dict(data, source=f"re-don of {profile.id}"), shifts


@dataclass(frozen=True)
class VideoRedo:
    """A video re-don refitted: the ``profile`` with its offsets shifted, the ``shifts_deg``
    per joint, the ``latency`` the frames were paired at (None: at their stamps) and how many
    paired ``rows`` (frames) it used."""

    profile: Profile
    shifts_deg: dict[str, float]
    latency: LatencyEstimate | None
    rows: int


def refit_offsets_video(profile: Profile, session: Session, *, new_id: str,
                        latency: LatencyEstimate | None = None) -> VideoRedo:  # fmt: skip
    """The offsets of ``profile`` refitted on a video re-don ``session`` (every usable frame
    paired with the glove at its exposure, then :func:`refit_offsets_rows`).

    ``latency`` is the camera latency to pair at: the full calibration's estimate (a minute of
    motion says more than the re-don's seconds); None estimates it from the re-don's own frames
    (0 when they cannot tell). CalibrationError when no frame measured a joint the profile maps.
    """
    from handeyed.calibration.relabel import GloveReading, Leaning, refit_with_relabelling
    from handeyed.calibration.video import video_rows
    from handeyed.profile.mapper import Mapper

    rows, estimate = video_rows(session, latency_s=latency.latency_s if latency else None)

    def fit(angles: np.ndarray, _confidence: np.ndarray) -> tuple[Profile, dict[str, float]]:
        return refit_offsets_rows(profile, rows.counts, angles, session.sensors, new_id=new_id)

    def glove_of(fitted: tuple[Profile, dict[str, float]]) -> GloveReading:
        angles = Mapper.from_profile(fitted[0], session.sensors).map_batch(rows.counts)
        # the profile keeps no posterior row by row: its out-of-fold error is an upper bound
        var = np.full_like(angles, np.inf)
        for joint, jm in fitted[0].joints.items():
            cv = (jm.fit or {}).get("cv_rmse_deg")
            if cv is not None and np.isfinite(cv) and cv > 0:  # 0: the fit could not tell
                var[:, JOINT_INDEX[joint]] = np.radians(float(cv)) ** 2
        return GloveReading(angles, var)

    # the TM labels lean on the other TM angle: taken again at a better estimate of it
    (new, shifts), _ = refit_with_relabelling(rows.angles, rows.confidence,
                                              Leaning(rows.observations, rows.prompts, rows.motion),
                                              fit, glove_of)  # fmt: skip
    return VideoRedo(new, shifts, latency or estimate, len(rows.counts))
