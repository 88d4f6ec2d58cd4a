"""Random subjects against real per-user CyberGlove calibrations (read in place, never copied).

Sources (shared/datasets, see their README.txt):
- ltaquet-cg3/raw_calibrated/*_right_cal.mat: two users' vendor-style calibrations of one
  CyberGlove III; angle = -g·(raw8 - o), so gain = 1/g counts per rad and offset = o counts.
- cyberglove-calib-tables/asr_cyberglove_lib/*.cal: two-point tables "rad:raw rad:raw" (8-bit).
- cyberglove-calib-tables/sr_cyberglove_config/*.yaml: per-user two-point tables [raw/254, deg].
"""

from __future__ import annotations

import ast
import math
import re
from pathlib import Path

import numpy as np
import pytest

from handeyed.emulator.subject import Subject
from handeyed.gloves import glove_model
from handeyed.poses import random_pose

pytestmark = pytest.mark.dataset

#: ltaquet-cg3 calibration column (0-based) → our sensor name (column list in its README.txt).
LT_FLEX = {
    1: "thumb_mcp", 2: "thumb_ip", 4: "index_mcp", 5: "index_pip", 8: "middle_mcp",
    9: "middle_pip", 12: "ring_mcp", 13: "ring_pip", 16: "pinky_mcp", 17: "pinky_pip",
}  # fmt: skip
LT_ABD = {3: "thumb_index_abd", 15: "middle_ring_abd", 19: "ring_pinky_abd"}
USERS = ("Brian_C", "Leon_T")


def _ltaquet(datasets: Path, user: str) -> dict[str, tuple[float, float]]:
    """Sensor → (gain counts/rad, offset counts) of one user's manual calibration."""
    sio = pytest.importorskip("scipy.io")
    path = datasets / "ltaquet-cg3" / "raw_calibrated" / f"{user}_right_cal.mat"
    if not path.exists():
        pytest.skip(f"{path} absent")
    mat = sio.loadmat(path)
    g, o = mat["gains"].ravel(), mat["offsets"].ravel()
    out = {}
    for col, name in {**LT_FLEX, **LT_ABD, 0: "thumb_rotation"}.items():
        # g = 0 is an uncalibrated channel; 1/g > 1000 counts/rad one that barely moved
        if g[col] > 0 and 1.0 / g[col] < 1000:
            out[name] = (1.0 / float(g[col]), float(o[col]))
    return out


def _two_point_flexion(datasets: Path) -> list[tuple[float, float]]:
    """(gain counts/rad, offset counts) of every flexion sensor in the two-point tables."""
    root = datasets / "cyberglove-calib-tables"
    out = []
    for path in sorted((root / "asr_cyberglove_lib").glob("*.cal")):
        for line in path.read_text().splitlines():
            if not line.strip():
                continue
            (a1, r1), (a2, r2) = (map(float, p.split(":")) for p in line.split())
            if a1 == 0.0 and a2 <= -0.8:  # a flexion sensor: rest and a bend of ≥ 0.8 rad
                out.append((abs((r2 - r1) / (a2 - a1)), r1))
    for path in sorted((root / "sr_cyberglove_config").glob("*.yaml")):
        table = ast.literal_eval(path.read_text())["cyberglove_calibration"]
        for name, points in table:
            if len(points) != 2:  # a piecewise-linear table, not a two-point one
                continue
            (r1, d1), (r2, d2) = points
            if name.endswith(("MPJ", "PIJ")) and "Thumb" not in name and (d1, d2) == (0, 90):
                out.append(((r2 - r1) * 254 / math.radians(90), r1 * 254))
    if not out:
        pytest.skip("no two-point calibration tables found")
    return out


@pytest.fixture(scope="module")
def synthetic() -> list[Subject]:
    return [Subject.random(seed) for seed in range(200)]


def _synth(subjects: list[Subject], names) -> np.ndarray:
    return np.array(
        [[abs(s.sensors[n].gain), s.sensors[n].offset] for s in subjects for n in names]
    )


def test_flexion_gains_and_offsets_match_the_real_cg3_users(datasets, synthetic):
    real = np.array(
        [v for u in USERS for k, v in _ltaquet(datasets, u).items() if k in LT_FLEX.values()]
    )
    synth = _synth(synthetic, LT_FLEX.values())
    # the medians agree: gain within 15 %, offset within 10 counts
    assert np.median(synth[:, 0]) == pytest.approx(np.median(real[:, 0]), rel=0.15)
    assert abs(np.median(synth[:, 1]) - np.median(real[:, 1])) < 10
    # and every real value is one a random subject could have
    lo, hi = np.percentile(synth, [0.5, 99.5], axis=0)
    assert np.all((real[:, 0] >= lo[0]) & (real[:, 0] <= hi[0]))
    assert np.all((real[:, 1] >= lo[1]) & (real[:, 1] <= hi[1]))


def test_flexion_spread_covers_the_two_point_tables(datasets, synthetic):
    """The asr and shadow-robot tables (other gloves, min/max poses) are looser; most fit."""
    real = np.array(_two_point_flexion(datasets))
    synth = _synth(synthetic, LT_FLEX.values())
    lo, hi = np.percentile(synth, [0.5, 99.5], axis=0)
    inside = (real >= lo) & (real <= hi)
    assert inside[:, 1].mean() > 0.8  # offsets
    assert inside[:, 0].mean() > 0.4  # gains: two-point tables under-read (poses short of 90°)
    assert np.median(synth[:, 0]) / np.median(real[:, 0]) < 1.6


def test_between_user_differences_match_the_real_pair(datasets, synthetic):
    a, b = (_ltaquet(datasets, u) for u in USERS)
    shared = [n for n in LT_FLEX.values() if n in a and n in b]
    real_ratio = np.array([max(a[n][0], b[n][0]) / min(a[n][0], b[n][0]) for n in shared])
    real_offset = np.array([abs(a[n][1] - b[n][1]) for n in shared])
    # the same statistics over pairs of random subjects
    pairs = list(zip(synthetic[0::2], synthetic[1::2], strict=True))
    ratio = np.array(
        [max(abs(p.sensors[n].gain), abs(q.sensors[n].gain))
         / min(abs(p.sensors[n].gain), abs(q.sensors[n].gain))
         for p, q in pairs for n in shared]
    )  # fmt: skip
    offset = np.array(
        [abs(p.sensors[n].offset - q.sensors[n].offset) for p, q in pairs for n in shared]
    )
    assert np.median(ratio) == pytest.approx(np.median(real_ratio), rel=0.15)
    assert real_ratio.max() <= ratio.max() * 1.05  # up to ×1.8 between users
    assert np.median(offset) == pytest.approx(np.median(real_offset), abs=6)
    assert real_offset.max() <= np.percentile(offset, 99)


def test_abduction_and_thumb_roll_gains_match(datasets, synthetic):
    real = [_ltaquet(datasets, u) for u in USERS]
    for name in (*LT_ABD.values(), "thumb_rotation"):
        values = [r[name][0] for r in real if name in r]
        synth = np.array([abs(s.sensors[name].gain) for s in synthetic])
        for v in values:
            # within the synthetic spread, allowing a quarter beyond it for the 451 counts/rad
            # of one user whose glove would clip in a full spread (offset 161)
            assert synth.min() / 1.25 <= v <= synth.max() * 1.25, (name, v)
        assert np.median(synth) == pytest.approx(np.median(values), rel=0.35), name


#: One CG III stream record (ltaquet-cg3 README): ASCII glove time, 'S', 22 big-endian uint16.
_RECORD = re.compile(rb"(\d\d:\d\d:\d\d:\d\d:\d)S(.{44})\r\n", re.S)


def _static_captures(datasets: Path) -> list[np.ndarray]:
    folder = datasets / "ltaquet-cg3" / "serial_stream" / "Leon_T"
    out = []
    for path in sorted(folder.glob("Leon_T_*")):
        records = [np.frombuffer(m.group(2), ">u2") for m in _RECORD.finditer(path.read_bytes())]
        if len(records) > 100:
            out.append(np.array(records, dtype=float))
    if not out:
        pytest.skip(f"no static CG III captures in {folder}")
    return out


def _still_and_noise(captures: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Per capture: channels perfectly still, and the largest std(first difference)/√2."""
    still = np.array([np.count_nonzero(np.ptp(c, axis=0) == 0) for c in captures])
    noise = np.array([(np.diff(c, axis=0).std(axis=0) / math.sqrt(2)).max() for c in captures])
    return still, noise


def test_12_bit_noise_is_like_a_real_static_cg3_capture(datasets):
    real = _static_captures(datasets)
    model = glove_model("cg3")
    synth = []
    for seed in range(30):
        s = Subject.random(seed)
        pose = random_pose(np.random.default_rng(seed), subject=s)
        rng = np.random.default_rng(seed)
        synth.append(s.sensor_counts(np.tile(pose, (370, 1)), model, rng, high_res=True))
    real_still, real_noise = _still_and_noise(real)
    synth_still, synth_noise = _still_and_noise([c.astype(float) for c in synth])
    # most channels perfectly still, as in the real captures (median within 2 channels of 22)
    assert abs(np.median(synth_still) - np.median(real_still)) <= 2
    assert synth_still.min() >= real_still.min() - 6
    # and the noisy ones no noisier than the real ones
    assert synth_noise.max() <= 1.25 * real_noise.max()
    assert np.median(synth_noise) > 0.25 * real_noise.max()
