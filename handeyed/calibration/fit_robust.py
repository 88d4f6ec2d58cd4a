"""Robustness rules of the fitter: dead or stuck sensors, and gross vision labels.

Both are detected before any model is fitted, reported, and kept out of every model:

- a sensor is *dead* when it sits on a rail (≤ 1 or ≥ the glove's largest healthy count) in
  most captures, or when it did not move across the captures (its 10th–90th percentile spread is
  under 2 counts of 8 bits): it carries no information about any joint, and a constant column
  would only add a degenerate direction;
- a label is *gross* when its leave-one-out residual, under a flexible model fitted without it,
  exceeds ``k`` robust standard deviations (1.4826 × MAD) and an absolute floor. The floor keeps
  near-perfect data (MAD close to 0) from flagging quantisation noise.
"""

from __future__ import annotations

import numpy as np

from handeyed.calibration.fit_models import RIDGE_ALPHAS, solve

#: A sensor on a rail in at least this fraction of captures is stuck.
RAIL_FRACTION = 0.9
#: Minimum 10th-90th percentile spread of a live sensor, in 8-bit counts (scaled for 12 bits).
MIN_SPREAD_8BIT = 2.0
#: Gross-label rule: residual > OUTLIER_K robust sigmas and > OUTLIER_FLOOR_RAD.
OUTLIER_K = 5.0
OUTLIER_FLOOR_RAD = float(np.radians(5.0))
#: Fewer labelled captures than this and the MAD is too unsteady to judge anyone.
OUTLIER_MIN_N = 12
#: Refit-and-flag rounds (a gross label can mask a smaller one in the first round).
OUTLIER_ROUNDS = 3

MAD_TO_SIGMA = 1.4826


def find_dead_sensors(
    counts: np.ndarray, sensors: tuple[str, ...], max_count: int
) -> list[tuple[str, str]]:
    """``(sensor, reason)`` for every dead or stuck sensor among ``counts`` (``(n, S)`` counts)."""
    n = counts.shape[0]
    dead: list[tuple[str, str]] = []
    if n == 0:
        return dead
    low = np.mean(counts <= 1.0, axis=0)
    high = np.mean(counts >= max_count, axis=0)
    p10, p90 = np.percentile(counts, [10.0, 90.0], axis=0)
    spread = p90 - p10
    min_spread = MIN_SPREAD_8BIT * max_count / 255.0
    for i, name in enumerate(sensors):
        if low[i] >= RAIL_FRACTION:
            dead.append((name, f"stuck at the low rail (≤ 1) in {low[i]:.0%} of {n} captures"))
        elif high[i] >= RAIL_FRACTION:
            why = f"stuck at the high rail ({max_count}) in {high[i]:.0%} of {n} captures"
            dead.append((name, why))
        elif n >= 3 and spread[i] < min_spread:
            dead.append(
                (name, f"did not move across {n} captures (10-90% spread {spread[i]:.1f} counts "
                       f"< {min_spread:.0f})")
            )  # fmt: skip
    return dead


def gross_labels(z: np.ndarray, y: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Flag the gross labels of one joint.

    ``z`` standardised features of the labelled captures (``(n, p)``), ``y`` their labels
    (radians), ``w`` weights. Returns ``(flagged, residual)``: a bool mask and each flagged
    label's leave-one-out residual (radians; 0 where not flagged). Each round refits a ridge
    model (penalty by leave-one-out) on the labels not yet flagged, and judges *every* label by
    its error when predicted from the others.
    """
    n = len(y)
    flagged = np.zeros(n, dtype=bool)
    residual = np.zeros(n)
    if n < OUTLIER_MIN_N:
        return flagged, residual
    for _ in range(OUTLIER_ROUNDS):
        keep = ~flagged
        sol = solve(z[keep], y[keep], w[keep], RIDGE_ALPHAS)
        err = np.empty(n)
        err[keep] = sol.loo
        err[~keep] = y[~keep] - sol.predict(z[~keep])
        centre = float(np.median(err[keep]))
        sigma = MAD_TO_SIGMA * float(np.median(np.abs(err[keep] - centre)))
        limit = max(OUTLIER_K * sigma, OUTLIER_FLOOR_RAD)
        new = np.abs(err - centre) > limit
        residual = np.where(new, err - centre, 0.0)
        if np.array_equal(new, flagged):
            break
        if new.sum() > n // 4:
            # more than a quarter "gross" means the model, not the labels, is wrong: keep all
            return np.zeros(n, dtype=bool), np.zeros(n)
        flagged = new
    return flagged, residual
