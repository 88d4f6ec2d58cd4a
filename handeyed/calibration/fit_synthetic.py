"""Synthetic calibration captures with a known answer, for the fitter's tests and bench.

:func:`synthetic_fit_data` draws random poses (radians, within each joint's range of motion),
turns them into glove counts through a per-sensor response with the ingredients of a real
glove — offset and gain spread, a bowed (non-linear) response, cross-coupling (abduction sensors
pulled by the neighbouring MCPs, thumb rotation and abduction mixing, the palm arch pulled by
ring and pinky flexion), noise, quantisation and clipping — and returns the captures the
fitter would get, plus the truth. It is deliberately small and self-contained: the full
synthetic subject of the emulator is a separate, richer model.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from handeyed.calibration.fit import FitData
from handeyed.gloves import glove_model
from handeyed.hand import (
    ARCH_WEIGHTS,
    DIP_OF_PIP,
    JOINT_INDEX,
    JOINT_LOWER,
    JOINT_NAMES,
    JOINT_UPPER,
    sensor_primary_matrix,
)

#: Cross-coupling rows: sensor → {joint: weight relative to the sensor's own measure}.
COUPLING: Mapping[str, Mapping[str, float]] = {
    "index_middle_abd": {"index_mcp": 0.5, "middle_mcp": 0.3},
    "middle_ring_abd": {"middle_mcp": 0.4, "ring_mcp": 0.4},
    "ring_pinky_abd": {"ring_mcp": 0.3, "pinky_mcp": 0.5},
    "thumb_rotation": {"thumb_tm_abd": 0.6},
    "thumb_index_abd": {"thumb_tm_flex": 0.4, "index_mcp": 0.1},
    "palm_arch": {"ring_mcp": 0.15, "pinky_mcp": 0.25},
}


@dataclass(frozen=True)
class SyntheticTruth:
    """What the fitter should find: true ``angles`` ``(n, 25)`` radians, the corrupted labels
    ``outliers`` as ``(capture, joint)`` pairs, the ``dead`` sensors, the true ``dip_ratio``."""

    angles: np.ndarray
    outliers: tuple[tuple[int, str], ...]
    dead: tuple[str, ...]
    dip_ratio: Mapping[str, float]


def random_poses(n: int, rng: np.random.Generator, dip_ratio: Mapping[str, float]) -> np.ndarray:
    """``(n, 25)`` random poses in radians: uniform in range, with the hand's synergies.

    The middle finger barely abducts (it is the reference the others spread from), the CMC
    joints follow the palm arch (:data:`ARCH_WEIGHTS`), DIP follows PIP by the subject's ratio
    with a few degrees of individual play.
    """
    a = rng.uniform(JOINT_LOWER, JOINT_UPPER, size=(n, len(JOINT_NAMES)))
    a[:, JOINT_INDEX["middle_abd"]] = rng.normal(0.0, np.radians(2.0), n)
    arch = a[:, JOINT_INDEX["pinky_cmc"]]
    for joint, weight in ARCH_WEIGHTS.items():
        a[:, JOINT_INDEX[joint]] = weight * arch
    for dip, pip in DIP_OF_PIP.items():
        finger = dip.split("_")[0]
        play = rng.normal(0.0, np.radians(2.0), n)
        a[:, JOINT_INDEX[dip]] = dip_ratio[finger] * a[:, JOINT_INDEX[pip]] + play
    return np.clip(a, JOINT_LOWER, JOINT_UPPER)


def synthetic_fit_data(
    n: int,
    *,
    seed: int = 0,
    glove: str = "cg2-22",
    curvature: float = 0.0,
    coupling: float = 0.0,
    noise_counts: float = 0.3,
    label_noise_deg: float = 0.5,
    outliers: int = 0,
    dead: Mapping[str, float] | None = None,
    dip_ratio: Mapping[str, float] | None = None,
) -> tuple[FitData, SyntheticTruth]:
    """``n`` synthetic captures and their truth.

    ``curvature`` bows each sensor's response (0 = linear; 0.3 ≈ 15 of 200 counts mid-range),
    ``coupling`` scales :data:`COUPLING` (0 = every sensor sees only its own joint, 1 = the
    tabled cross-talk), ``noise_counts`` is the std of count noise before quantisation,
    ``label_noise_deg`` the std of the vision label error, ``outliers`` how many labels are
    grossly wrong (25-45°), ``dead`` sensor → the count it is stuck at.
    """
    rng = np.random.default_rng(seed)
    model = glove_model(glove)
    ratios = dict(dip_ratio or {"index": 0.62, "middle": 0.70, "ring": 0.66, "pinky": 0.58})
    truth = random_poses(n, rng, ratios)
    prim = sensor_primary_matrix(model.sensors)
    for i, s in enumerate(model.sensors):
        for joint, weight in COUPLING.get(s, {}).items():
            prim[i, JOINT_INDEX[joint]] += coupling * weight
    # interval bounds of each sensor's measure over the joints' ranges → its count span
    lo = np.minimum(prim * JOINT_LOWER, prim * JOINT_UPPER).sum(axis=1)
    hi = np.maximum(prim * JOINT_LOWER, prim * JOINT_UPPER).sum(axis=1)
    scale = model.max_count / 255.0
    span = rng.uniform(150.0, 210.0, len(model.sensors)) * scale
    offset = rng.uniform(15.0, 35.0, len(model.sensors)) * scale
    u = (truth @ prim.T - lo) / np.where(hi > lo, hi - lo, 1.0)
    response = u - curvature * u * (1.0 - u)  # bowed: curvature/4 of the span at mid-range
    noise = rng.normal(0.0, noise_counts * scale, (n, len(model.sensors)))
    counts = offset + span * response + noise
    counts = np.clip(np.round(counts), 1, model.max_count)
    dead = dict(dead or {})
    for s, value in dead.items():
        counts[:, model.sensors.index(s)] = value
    labels = truth + rng.normal(0.0, np.radians(label_noise_deg), truth.shape)
    bad: list[tuple[int, str]] = []
    if outliers:
        posture = [j for j in JOINT_NAMES if not j.startswith("wrist")]
        cells = rng.choice(n, size=outliers, replace=False)
        for r in cells:
            joint = posture[int(rng.integers(len(posture)))]
            gross = rng.choice([-1.0, 1.0]) * np.radians(rng.uniform(25.0, 45.0))
            labels[r, JOINT_INDEX[joint]] += gross
            bad.append((int(r), joint))
    data = FitData(model.sensors, counts, labels, glove_model=glove, subject=f"synthetic-{seed}")
    return data, SyntheticTruth(truth, tuple(bad), tuple(dead), ratios)
