"""The glove–camera latency, estimated from a video session's own data.

A camera stamps its frames some tens of milliseconds after their exposure (transfer, driver,
USB), and nothing on the host can measure that offset directly. But during a guided motion a
joint's measured angle and its sensor's counts move together: paired at the right offset the
angle is a smooth function of the counts; paired too early or too late it lags or leads them,
and the residual grows with the joint's speed. So for each candidate latency ``L`` every
well-labelled joint's labels (but the thumb's: :data:`PROMPT_DEPENDENT`) are regressed on its
sensors' counts at ``stamp - L`` (a quadratic per sensor, the sensors the paper's map uses),
and the latency is the ``L`` with the smallest total residual (the Gaussian log-likelihood, so
that joints whose residual changes most with the offset count most), refined to a fraction of
a millisecond by a parabola through the best grid point and its neighbours.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handeyed.calibration.pairing import FrameLabels, GloveTrack
from handeyed.gloves import GLOVE_MODELS
from handeyed.hand import JOINT_NAMES, paper_sensors

#: Latencies searched, seconds (a webcam is 30–150 ms behind its exposure).
SEARCH_S = (0.0, 0.25)
#: Grid step of the search, seconds (then refined by a parabola).
STEP_S = 0.002
#: A joint takes part with at least this many labels, over at least this range (degrees).
MIN_LABELS = 30
MIN_RANGE_DEG = 15.0
#: Joints left out: the vision measures the thumb's angles through the prompted thumb pose (the
#: view carried with the prompted TM abduction, each TM axis inverted at the other's prompted
#: angle), and the user mirrors the prompt a reaction time late, so these labels' errors follow
#: the motion's timing and pull the estimate (seed 21: 34.2 ms with them, 38.0 without, true
#: 39.4).
PROMPT_DEPENDENT = frozenset(name for name in JOINT_NAMES if name.startswith("thumb_"))


@dataclass(frozen=True)
class LatencyEstimate:
    """``latency_s`` (stamp − exposure on the glove records' clock), the ``joints`` it was
    estimated from, and ``sharpness``: the log-likelihood per label lost 10 ms away from the
    estimate (≈ 0 means the data did not say; the estimate is then unreliable).
    """

    latency_s: float
    joints: tuple[str, ...]
    sharpness: float

    def to_json(self) -> dict[str, object]:
        return {"latency_ms": round(self.latency_s * 1e3, 2), "joints": list(self.joints),
                "sharpness": round(self.sharpness, 4)}  # fmt: skip


def _design(c: np.ndarray) -> np.ndarray:
    mean = c.mean(axis=0)
    scale = c.std(axis=0) + 1e-9
    z = (c - mean) / scale
    return np.column_stack([np.ones(len(c)), z, z**2])


def estimate_latency(
    labels: FrameLabels, glove: GloveTrack, sensors: tuple[str, ...], glove_model: str = "cg2-22",
    *, search_s: tuple[float, float] = SEARCH_S, step_s: float = STEP_S,
) -> LatencyEstimate | None:  # fmt: skip
    """The latency that pairs ``labels`` best with ``glove`` (see the module docstring), or
    None when no joint has :data:`MIN_LABELS` labels over :data:`MIN_RANGE_DEG`."""
    model = GLOVE_MODELS[glove_model]
    columns = {s: i for i, s in enumerate(sensors)}
    joints: list[tuple[str, np.ndarray, list[int]]] = []
    for j, name in enumerate(JOINT_NAMES):
        if name in PROMPT_DEPENDENT:
            continue
        rows = np.flatnonzero(np.isfinite(labels.angles[:, j]))
        use = [columns[s] for s in paper_sensors(name, model) if s in columns]
        if len(rows) < MIN_LABELS or not use:
            continue
        y = labels.angles[rows, j]
        if np.degrees(np.ptp(y)) < MIN_RANGE_DEG:
            continue
        joints.append((name, rows, use))
    if not joints:
        return None

    def cost(latency_s: float) -> float:
        counts = glove.at(labels.t_ns - round(latency_s * 1e9))
        total = 0.0
        for j_name, rows, use in joints:
            c = counts[np.ix_(rows, np.asarray(use))]
            ok = np.isfinite(c).all(axis=1)
            if ok.sum() < MIN_LABELS:
                return float("inf")
            y = labels.angles[rows[ok], JOINT_NAMES.index(j_name)]
            x = _design(c[ok])
            coef, *_ = np.linalg.lstsq(x, y, rcond=None)
            resid = y - x @ coef
            # Robust: a mislabelled frame must not pull the minimum; trim the worst 5 %.
            r2 = np.sort(resid**2)[: max(1, int(0.95 * len(resid)))]
            # The likelihood of Gaussian residuals of unknown spread: a joint whose residual
            # changes a lot with the latency (it moved fast, its labels are good) counts most.
            total += 0.5 * len(r2) * float(np.log(r2.mean() + 1e-12))
        return total

    grid = np.arange(search_s[0], search_s[1] + step_s / 2, step_s)
    costs = np.array([cost(float(g)) for g in grid])
    k = int(np.argmin(costs))
    best = float(grid[k])
    if 0 < k < len(grid) - 1 and np.isfinite(costs[k - 1 : k + 2]).all():
        a, b, c = costs[k - 1], costs[k], costs[k + 1]
        denom = a - 2 * b + c
        if denom > 0:
            best += 0.5 * step_s * (a - c) / denom
    away = [cost(best + d) for d in (-0.010, 0.010)]
    # per label, the log-likelihood lost 10 ms away from the best latency
    n = sum(len(rows) for _, rows, _ in joints)
    sharp = float((np.mean(away) - cost(best)) / n) if np.isfinite(away).all() else 0.0
    return LatencyEstimate(best, tuple(n for n, _, _ in joints), sharp)
