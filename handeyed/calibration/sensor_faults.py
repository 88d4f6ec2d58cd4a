"""Dead and stuck sensors, found from a calibration session's own data.

A sensor is *faulty* when it carries no information about the joint it sits on:

- it is dead or stuck: on a rail, or its counts did not move across the captures
  (:func:`handeyed.calibration.fit_robust.find_dead_sensors`);
- or it does not follow its joint: the labels of what it measures (its
  :data:`handeyed.hand.SENSOR_PRIMARY` combination of joint angles) span at least
  :data:`FOLLOW_MIN_RANGE_RAD` over :data:`FOLLOW_MIN_LABELS` or more captures, yet its counts
  are uncorrelated with them *and with every other labelled joint* (``|r|`` <
  :data:`FOLLOW_MIN_CORRELATION`) — a sensor that reads noise around a constant. The other
  joints count because a strongly cross-coupled sensor (an abduction sensor pulled by two MCPs)
  may follow its neighbours more than its own joint and still be healthy.

A faulty sensor is left out of every model; the fitter maps its joint from what the rest of
the hand implies (:mod:`handeyed.calibration.fit`), and the profile lists it
(``faulty_sensors``), so ``handeyed status`` can say so while that profile is active.
"""

from __future__ import annotations

import numpy as np

from handeyed.calibration.fit_robust import find_dead_sensors
from handeyed.hand import JOINT_INDEX, SENSOR_PRIMARY

#: The labels of a sensor's primary must span at least this (radians) before its lack of
#: correlation means anything: 20°, several times the vision label error (2–4°).
FOLLOW_MIN_RANGE_RAD = float(np.radians(20.0))
#: ... over at least this many labelled captures.
FOLLOW_MIN_LABELS = 8
#: A healthy sensor's counts correlate with its primary's labels at |r| ≥ 0.9 (vision noise of a
#: few degrees over a 20° range, cross-talk of ≤ 0.1 rad/rad; docs/subject.md); below this the
#: sensor does not follow its joint.
FOLLOW_MIN_CORRELATION = 0.3


def find_sensor_faults(
    counts: np.ndarray, angles: np.ndarray, sensors: tuple[str, ...], max_count: int
) -> list[tuple[str, str]]:
    """``(sensor, reason)`` for every faulty sensor, in ``sensors`` order.

    ``counts`` ``(n, S)`` in ``sensors`` order; ``angles`` ``(n, 25)`` labels in radians (NaN =
    not measured); ``max_count`` the glove's largest healthy count.
    """
    counts = np.asarray(counts, dtype=float)
    faults = dict(find_dead_sensors(counts, sensors, max_count))
    for i, sensor in enumerate(sensors):
        if sensor in faults:
            continue
        primary = SENSOR_PRIMARY[sensor]
        cols = [JOINT_INDEX[j] for j in primary]
        weights = np.array(list(primary.values()))
        labelled = np.all(np.isfinite(angles[:, cols]), axis=1)
        if labelled.sum() < FOLLOW_MIN_LABELS:
            continue
        u = angles[np.ix_(labelled, cols)] @ weights
        x = counts[labelled, i]
        if float(np.ptp(u)) < FOLLOW_MIN_RANGE_RAD:
            continue
        r = _correlation(x, u)
        if abs(r) < FOLLOW_MIN_CORRELATION and _follows_nothing(counts[:, i], angles):
            joint = " − ".join(primary) if len(primary) > 1 else next(iter(primary))
            faults[sensor] = (
                f"does not follow {joint}: its labels span {np.degrees(np.ptp(u)):.0f}° over "
                f"{int(labelled.sum())} captures but the counts correlate |r| = {abs(r):.2f}"
            )
    return [(s, faults[s]) for s in sensors if s in faults]


def _correlation(x: np.ndarray, u: np.ndarray) -> float:
    sx, su = float(np.std(x)), float(np.std(u))
    if sx == 0.0 or su == 0.0:
        return 0.0
    return float(np.mean((x - x.mean()) * (u - u.mean())) / (sx * su))


def _follows_nothing(x: np.ndarray, angles: np.ndarray) -> bool:
    """True when counts ``x`` correlate with no joint's labels (enough of them, over a range)."""
    for j in range(angles.shape[1]):
        rows = np.isfinite(angles[:, j])
        if rows.sum() < FOLLOW_MIN_LABELS or float(np.ptp(angles[rows, j])) < FOLLOW_MIN_RANGE_RAD:
            continue
        if abs(_correlation(x[rows], angles[rows, j])) >= FOLLOW_MIN_CORRELATION:
            return False
    return True
