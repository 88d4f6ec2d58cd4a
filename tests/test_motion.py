"""Synthetic motion: in range, smooth, deterministic, with realistic co-movement."""

from __future__ import annotations

import math

import numpy as np
import pytest

from handeyed.emulator.motion import MotionGenerator
from handeyed.emulator.subject import Subject
from handeyed.hand import (
    ARCH_WEIGHTS,
    DEFAULT_DIP_RATIO,
    DIP_OF_PIP,
    JOINT_INDEX,
    JOINT_LOWER,
    JOINT_NAMES,
    JOINT_UPPER,
    LONG_FINGERS,
)
from handeyed.poses import NAMED_POSES, named_pose, random_pose, random_poses

J = JOINT_INDEX
MCP = [J[f"{f}_mcp"] for f in LONG_FINGERS]
PIP = [J[f"{f}_pip"] for f in LONG_FINGERS]
DERIVED = {*DIP_OF_PIP, "index_cmc", "ring_cmc"}


def _in_range(poses: np.ndarray) -> bool:
    return bool(np.all(poses >= JOINT_LOWER - 1e-12) and np.all(poses <= JOINT_UPPER + 1e-12))


@pytest.fixture(scope="module")
def run() -> tuple[MotionGenerator, np.ndarray, np.ndarray]:
    """Two minutes of free motion at 100 Hz."""
    gen = MotionGenerator(Subject.random(42), seed=3)
    t = np.arange(0.0, 120.0, 0.01)
    return gen, t, gen.trajectory(t)


def test_free_motion_stays_in_the_range_of_motion(run):
    _, _, poses = run
    assert _in_range(poses)
    # and uses a good part of it (not a hand that barely moves)
    span = np.degrees(poses.max(axis=0) - poses.min(axis=0))
    assert np.all(span[MCP] > 60) and np.all(span[PIP] > 60)


def test_free_motion_is_smooth():
    gen = MotionGenerator(Subject.random(1), seed=9)
    h = 1e-3
    t = np.arange(0.0, 20.0, h)
    p = gen.trajectory(t)
    v = np.diff(p, axis=0) / h
    acc = np.diff(v, axis=0) / h
    # continuous velocity: no step between neighbouring millisecond samples (bounded acceleration)
    assert np.abs(acc).max() < 150.0  # rad/s²; a velocity jump of 1 rad/s would read 1000
    assert np.abs(v).max() < math.radians(600)


def test_motion_is_deterministic_in_seed_and_time():
    s = Subject.random(5)
    times = [0.0, 3.3, 17.25, 61.0, 0.5]
    a = MotionGenerator(s, seed=1)
    b = MotionGenerator(s, seed=1)
    forward = [a.pose_at(t) for t in times]
    backward = [b.pose_at(t) for t in reversed(times)][::-1]
    np.testing.assert_array_equal(np.array(forward), np.array(backward))
    other = MotionGenerator(s, seed=2)
    assert not np.allclose(other.pose_at(17.25), forward[2])
    assert MotionGenerator(s).seed == s.seed


def test_dip_follows_the_subjects_ratio_and_cmc_follows_the_arch(run):
    gen, _, poses = run
    for dip, pip in DIP_OF_PIP.items():
        ratio = gen.subject.dip_ratio[dip.removesuffix("_dip")]
        np.testing.assert_allclose(poses[:, J[dip]], ratio * poses[:, J[pip]], atol=1e-12)
    arch = poses[:, J["pinky_cmc"]]
    for joint, weight in ARCH_WEIGHTS.items():
        np.testing.assert_allclose(poses[:, J[joint]], weight * arch, atol=1e-12)
    assert np.ptp(arch) > math.radians(10)


def test_fingers_flex_together_and_abduction_narrows_with_flexion(run):
    _, _, poses = run
    flex = poses[:, MCP] + poses[:, PIP]
    corr = np.corrcoef(flex.T)
    assert corr[np.triu_indices(4, 1)].min() > 0.4  # every pair of fingers co-moves
    spread = poses[:, J["index_abd"]] - poses[:, J["pinky_abd"]]
    assert np.corrcoef(spread, flex.mean(axis=1))[0, 1] < -0.3
    curled = flex.mean(axis=1) > math.radians(150)
    opened = flex.mean(axis=1) < math.radians(40)
    assert spread[curled].mean() < spread[opened].mean() - math.radians(5)


def test_motion_rests_and_moves(run):
    _, t, poses = run
    speed = np.abs(np.diff(poses[:, MCP], axis=0)).max(axis=1) / np.diff(t)
    still = speed < math.radians(5)
    assert 0.15 < still.mean() < 0.7  # rests between movements, like the real recordings


def test_hold_pins_the_pose_with_tiny_tremor_then_resumes():
    gen = MotionGenerator(Subject.random(8), seed=4)
    pose = named_pose("pinch", subject=gen.subject)
    gen.hold(pose)
    np.testing.assert_array_equal(gen.held, pose)
    t = np.arange(10.0, 12.0, 0.001)
    held = gen.trajectory(t)
    dev = np.degrees(np.abs(held - pose))
    assert dev.max() < 0.15  # tremor is a fraction of a degree
    assert dev.max() > 0.01  # but a living hand is never perfectly still
    rms = np.degrees(np.sqrt(((held - pose) ** 2).mean(axis=0)))
    # ≈ 0.05° RMS, as documented; a joint resting against its limit only trembles away from it
    free = (pose > JOINT_LOWER + 0.01) & (pose < JOINT_UPPER - 0.01)
    assert np.all((rms[free] > 0.03) & (rms[free] < 0.07))
    assert np.all(rms[~free] < 0.07)
    # 8–12 Hz: the tremor crosses its mean 16–24 times per second
    crossings = np.count_nonzero(np.diff(np.sign(held[:, J["index_mcp"]] - pose[J["index_mcp"]])))
    assert 30 <= crossings <= 50
    gen.hold(None)
    assert gen.held is None
    np.testing.assert_array_equal(gen.pose_at(12.5), MotionGenerator(gen.subject, 4).pose_at(12.5))


def test_hold_with_a_transition_moves_there_smoothly():
    gen = MotionGenerator(Subject.random(8), seed=4)
    start = gen.pose_at(5.0)
    target = named_pose("fist", subject=gen.subject)
    gen.hold(target, t_s=5.0, transition_s=1.0)
    np.testing.assert_allclose(gen.pose_at(5.0), start, atol=1e-12)
    mid = gen.pose_at(5.5)
    assert np.all(np.abs(mid - (start + target) / 2) < np.abs(target - start) / 2 + 1e-2)
    np.testing.assert_allclose(gen.pose_at(6.5), target, atol=math.radians(0.2))


def test_hold_rejects_a_wrong_shape():
    with pytest.raises(ValueError, match="25"):
        MotionGenerator().hold(np.zeros(22))


@pytest.mark.parametrize("name", NAMED_POSES)
def test_named_poses_are_in_range(name):
    pose = named_pose(name)
    assert pose.shape == (25,) and _in_range(pose)
    for dip, pip in DIP_OF_PIP.items():
        assert pose[J[dip]] == pytest.approx(DEFAULT_DIP_RATIO * pose[J[pip]])


def test_named_poses_are_what_they_say():
    flat, fist, power = named_pose("flat"), named_pose("fist"), named_pose("power_grasp")
    spread, point = named_pose("spread"), named_pose("point")
    assert np.all(np.abs(flat[MCP + PIP]) < 1e-12)
    assert np.all(np.degrees(power[MCP]) >= 89) and np.all(np.degrees(power[PIP]) >= 99)
    assert np.all(fist[MCP + PIP] > math.radians(60))
    assert spread[J["index_abd"]] - spread[J["pinky_abd"]] > math.radians(30)
    assert point[J["index_mcp"]] < math.radians(5) < point[J["middle_mcp"]]
    s = Subject.from_toml("[anatomy]\ndip_ratio = { ring = 0.6 }\n")
    assert named_pose("fist", subject=s)[J["ring_dip"]] == pytest.approx(0.6 * fist[J["ring_pip"]])
    with pytest.raises(KeyError, match="power_grasp"):
        named_pose("jazz_hands")


def test_random_poses_are_plausible_and_varied():
    rng = np.random.default_rng(0)
    poses = random_poses(rng, 5000)
    assert poses.shape == (5000, 25) and _in_range(poses)
    assert _in_range(random_pose(rng))
    assert np.all(np.std(poses[:, MCP + PIP], axis=0) > math.radians(20))
    corr = np.corrcoef(poses[:, MCP].T)
    assert corr[np.triu_indices(4, 1)].min() > 0.4
    s = Subject.random(3)
    p = random_pose(np.random.default_rng(1), subject=s)
    assert p[J["index_dip"]] == pytest.approx(s.dip_ratio["index"] * p[J["index_pip"]])
    # the margin holds for the independent joints; DIP and index/ring CMC follow them
    inner = random_poses(np.random.default_rng(2), 500, margin=0.05)
    own = [i for i, name in enumerate(JOINT_NAMES) if name not in DERIVED]
    assert np.all(inner[:, own] >= JOINT_LOWER[own] + 0.05 - 1e-12)
    assert np.all(inner[:, own] <= JOINT_UPPER[own] - 0.05 + 1e-12)
    assert _in_range(inner)


def test_memory_stays_flat_and_old_times_are_still_exact():
    gen = MotionGenerator(Subject.random(2), seed=6)
    early = gen.pose_at(3.0)
    for t in np.arange(0.0, 3000.0, 0.5):  # about 2,500 segments
        gen.pose_at(float(t))
    assert len(gen._keys) <= 2 * 128 + 1  # pruned, not one per segment ever made
    late = gen.pose_at(2999.0)
    np.testing.assert_array_equal(gen.pose_at(3.0), early)  # regenerated identically
    np.testing.assert_array_equal(gen.pose_at(2999.0), late)
