"""Synthetic motion against the real CyberGlove trajectories of graspdb14-hbrs (read in place).

The real files are calibrated angles (radians, ≈ 60 Hz, 23 columns after 7 of time and switch; see
the folder's README.txt). The glove repeats frames (its update is slower than the log), so speeds
are taken over 0.1 s windows, for the real and the synthetic motion alike.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from handeyed.emulator.motion import MotionGenerator
from handeyed.emulator.subject import Subject
from handeyed.hand import JOINT_INDEX, LONG_FINGERS

pytestmark = pytest.mark.dataset

#: graspdb14 angle columns (0-based, after the 7 time/switch columns) of the finger MCP and PIP
#: flexions, index..pinky, and the matching joints here.
REAL_MCP = [4, 8, 12, 16]
REAL_PIP = [5, 9, 13, 17]
MCP = [JOINT_INDEX[f"{f}_mcp"] for f in LONG_FINGERS]
PIP = [JOINT_INDEX[f"{f}_pip"] for f in LONG_FINGERS]
WINDOW_S = 0.1


def _load(path: Path) -> tuple[np.ndarray, np.ndarray]:
    data = np.loadtxt(path)
    t = data[:, 3] * 3600 + data[:, 4] * 60 + data[:, 5]
    return t - t[0], data[:, 7:]


def _speeds(t: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """|Δangle| / Δt over WINDOW_S windows, rad/s, pooled over joints."""
    k = max(1, round(WINDOW_S / float(np.median(np.diff(t)))))
    return (np.abs(angles[k:] - angles[:-k]) / (t[k:] - t[:-k])[:, None]).ravel()


def _pairwise(a: np.ndarray) -> np.ndarray:
    c = np.corrcoef(a.T)
    return c[np.triu_indices(a.shape[1], 1)]


@pytest.fixture(scope="module")
def real(datasets):
    folder = datasets / "graspdb14-hbrs"
    files = sorted(p for p in folder.glob("*.txt") if "annot" not in p.name and "grasp" in p.name)
    if not files:
        pytest.skip(f"no graspdb14 recordings in {folder}")
    return [_load(p) for p in files], _load(folder / "00_calib-rad-su01.txt")


@pytest.fixture(scope="module")
def synthetic():
    gen = MotionGenerator(Subject.random(77), seed=5)
    t = np.arange(0.0, 240.0, 1 / 60)
    return t, gen.trajectory(t)


def test_flexion_speeds_are_within_a_factor_of_the_real_grasps(real, synthetic):
    grasps, _ = real
    real_v = np.concatenate([_speeds(t, a[:, REAL_MCP + REAL_PIP]) for t, a in grasps])
    t, a = synthetic
    synth_v = _speeds(t, a[:, MCP + PIP])
    for q in (90, 99):
        r, s = np.percentile(real_v, q), np.percentile(synth_v, q)
        assert r / 2 < s < r * 2, (q, math.degrees(r), math.degrees(s))
    assert synth_v.max() < 2 * real_v.max()
    # both rest a good part of the time (real: frames repeat while the hand is still)
    assert 0.2 < (synth_v < math.radians(5)).mean() < 0.8
    assert (real_v < math.radians(5)).mean() > 0.2


def test_flexion_ranges_are_like_the_real_calibration_sequence(real, synthetic):
    _, (_, calib) = real
    real_span = np.ptp(calib[:, REAL_MCP + REAL_PIP], axis=0)
    _, a = synthetic
    synth_span = np.ptp(a[:, MCP + PIP], axis=0)
    ratio = synth_span / real_span
    assert np.all((ratio > 0.5) & (ratio < 2.0)), np.round(np.degrees(synth_span))


def test_fingers_co_move_like_the_real_recordings(real, synthetic):
    grasps, (_, calib) = real
    real_corr = np.concatenate(
        [
            _pairwise(a[:, cols])
            for _, a in [*grasps, (None, calib)]
            for cols in (REAL_MCP, REAL_PIP)
        ]
    )
    _, a = synthetic
    synth_corr = np.concatenate([_pairwise(a[:, MCP]), _pairwise(a[:, PIP])])
    assert abs(np.median(synth_corr) - np.median(real_corr)) < 0.25
    assert synth_corr.min() > 0.3  # every pair of fingers co-moves in the synthetic hand
