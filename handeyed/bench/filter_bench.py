"""Bench helpers for the Kalman smoother and the mapper (called by the ``daemon`` section).

:func:`measure_filter` times one predict+update of 25 joints with :class:`JointKalman` against
filterpy on the same model, both as one 50-state ``KalmanFilter`` and as 25 separate 2-state
filters, and checks that all three give the same estimates. :func:`measure_mapper` times one
record through :class:`Mapper` against a per-joint Python loop. Figures are µs per record,
the median of several repeats.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from handeyed.bench import Figure, Report, median

N_JOINTS = 25
DT = 0.01  # 100 Hz, the glove's nominal rate
Q = 8.0  # rad²/s³
R = float(np.radians(0.7) ** 2)  # rad²


def _signals(n_steps: int, seed: int = 1) -> np.ndarray:
    """Noisy finger-like joint motion, radians: ±0.3..0.8 rad at 0.3..2 Hz, 0.7° noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(n_steps)[:, None] * DT
    truth = rng.uniform(0.3, 0.8, N_JOINTS) * np.sin(
        2 * np.pi * rng.uniform(0.3, 2.0, N_JOINTS) * t + rng.uniform(0, 6.3, N_JOINTS)
    )
    return truth + rng.normal(0.0, np.sqrt(R), truth.shape)


def _time_us(run: Callable[[int], None], n: int, repeats: int) -> float:
    """Median over ``repeats`` of the µs per step of ``run(k)`` for k in range(n)."""
    samples = []
    for _ in range(repeats):
        start = time.perf_counter_ns()
        for k in range(n):
            run(k)
        samples.append((time.perf_counter_ns() - start) / n / 1e3)
    return median(samples)


def measure_filter(report: Report, n_steps: int = 2000, repeats: int = 5) -> dict[str, Figure]:
    """µs per step for 25 joints: JointKalman vs filterpy (50 states; 25 × 2 states)."""
    from handeyed.filtering import JointKalman, reference_filter

    z = _signals(n_steps)
    out = np.empty(N_JOINTS)

    # same output first, on fresh filters over the whole signal
    ours = JointKalman(N_JOINTS, DT, Q, R)
    block = reference_filter(N_JOINTS, DT, Q, R)
    bank = [reference_filter(1, DT, Q, R) for _ in range(N_JOINTS)]
    worst = 0.0
    for row in z:
        ours.step(row, out)
        block.predict()
        block.update(row)
        for j, kf in enumerate(bank):
            kf.predict()
            kf.update(row[j])
        worst = max(worst, float(np.max(np.abs(out - block.x[0::2, 0]))))
        worst = max(worst, max(abs(out[j] - kf.x[0, 0]) for j, kf in enumerate(bank)))
    report(f"  kalman: max |JointKalman - filterpy| = {worst:.2e} rad over {n_steps} steps")

    def step_ours(k: int) -> None:
        ours.step(z[k], out)

    def step_block(k: int) -> None:
        block.predict()
        block.update(z[k])

    def step_bank(k: int) -> None:
        row = z[k]
        for j, kf in enumerate(bank):
            kf.predict()
            kf.update(row[j])

    us_ours = _time_us(step_ours, n_steps, repeats)
    us_block = _time_us(step_block, n_steps, repeats)
    us_bank = _time_us(step_bank, max(n_steps // 10, 50), repeats)
    report(
        f"  kalman: JointKalman {us_ours:.1f} µs, filterpy 50-state {us_block:.1f} µs, "
        f"25 x 2-state {us_bank:.1f} µs per step"
    )
    return {
        "kalman_25_joints_us": Figure(
            us_ours, "µs", baseline=us_block, target=">= 5x faster than filterpy",
            note="baseline: one filterpy KalmanFilter, 50 states, same model",
        ),
        "kalman_25_joints_vs_bank_us": Figure(
            us_ours, "µs", baseline=us_bank,
            note="baseline: 25 filterpy KalmanFilter(2, 1) in a Python loop",
        ),
        "kalman_max_diff_rad": Figure(
            worst, "rad", target="<= 1e-9", note="JointKalman vs filterpy, same inputs",
        ),
    }  # fmt: skip


def measure_mapper(report: Report, n_records: int = 5000, repeats: int = 5) -> dict[str, Figure]:
    """µs per record through :class:`Mapper` (generic cg2-22 profile and a poly-heavy one)
    against a per-joint Python loop over the same profile."""
    from handeyed.hand import JOINT_NAMES, SENSORS_22
    from handeyed.profile.format import expand_features
    from handeyed.profile.mapper import Mapper
    from handeyed.profile.store import load_generic_profile

    profile = load_generic_profile("cg2-22")
    mapper = Mapper.from_profile(profile, SENSORS_22)
    rng = np.random.default_rng(2)
    records = [tuple(int(c) for c in row) for row in rng.integers(1, 256, (n_records, 22))]
    out = np.empty(len(JOINT_NAMES))
    position = {s: i for i, s in enumerate(SENSORS_22)}
    plan = [
        (i, m, [position[s] for s in m.sensors])
        for i, name in enumerate(JOINT_NAMES)
        if (m := profile.joint_map(name)) is not None and m.model != "ratio"
    ]

    def loop(k: int) -> None:
        x = records[k]
        for i, m, cols in plan:
            phi = expand_features(m.features, np.array([x[c] for c in cols]))
            out[i] = m.gain * (m.intercept + float(np.dot(m.coef, phi)))

    def vectorised(k: int) -> None:
        mapper.map(records[k], out)

    us_map = _time_us(vectorised, n_records, repeats)
    us_loop = _time_us(loop, n_records // 5, repeats)
    report(f"  mapper: {us_map:.2f} µs per record (per-joint loop {us_loop:.1f} µs)")
    return {
        "map_record_us": Figure(
            us_map, "µs", baseline=us_loop, target="a few µs (of <= 50 µs per record)",
            note="generic cg2-22 profile; baseline: per-joint Python loop",
        )
    }  # fmt: skip


def run(report: Report) -> dict[str, Figure]:
    """Both measurements, for use as a bench section."""
    return {**measure_mapper(report), **measure_filter(report)}
