"""Synthetic hand motion: the true joint angles a subject moves through, radians.

:class:`MotionGenerator` moves from one random plausible posture to the next with minimum-jerk
transitions (zero velocity and acceleration at both ends, so velocity is continuous), rests a
little at each, and adds a slow drift. Postures come from :func:`handeyed.poses.random_poses`,
which builds them from synergies rather than independent joints (the pose vocabulary module says
how). Speeds were matched to the real CyberGlove grasp recordings in
``shared/datasets/graspdb14-hbrs`` (docs/subject.md gives the figures).

Everything is a pure function of ``(seed, t)``: asking for the same time twice, or in any order,
gives the same pose, so the emulator, the synthetic camera and the evaluation agree on the truth.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable

import numpy as np

from handeyed.emulator.subject import Subject
from handeyed.hand import JOINT_LOWER, JOINT_NAMES, JOINT_UPPER
from handeyed.poses import derive_coupled, dip_ratios, named_pose, random_poses

_N = len(JOINT_NAMES)

#: Duration of one transition between postures, seconds (uniform). With the postures' typical
#: amplitudes this gives flexion speeds like graspdb14-hbrs: p90 ≈ 60–90 °/s, p99 ≈ 200–300 °/s.
MOVE_S = (0.45, 1.4)
#: Rest at each posture, seconds (uniform); real grasp recordings are still about half the time.
DWELL_S = (0.2, 1.5)
#: Slow drift added to the free motion: amplitude (radians, per sinusoid) and frequencies (Hz).
DRIFT_RAD = math.radians(0.8)
DRIFT_HZ = (0.1, 0.5)
#: Physiological tremor while holding: 8–12 Hz, ≈ 0.05° RMS per joint (finger postural tremor
#: is a fraction of a degree; at ~70 counts/rad this is well under one 8-bit count).
TREMOR_HZ = (8.0, 12.0)
TREMOR_RAD = math.radians(0.05)  # per sinusoid; two of them give this RMS
#: Postures of the free motion keep this far inside the range of motion (radians), so that the
#: drift never has to be clipped.
_MARGIN = 2 * DRIFT_RAD + math.radians(0.5)
#: Segments kept behind the latest one asked for (older ones are regenerated on demand).
_KEEP_SEGMENTS = 128


def _min_jerk(tau: np.ndarray | float) -> np.ndarray | float:
    """The minimum-jerk blend 10τ³ − 15τ⁴ + 6τ⁵ on 0..1 (flat ends, monotone)."""
    return tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau))


class MotionGenerator:
    """Smooth, plausible, deterministic true motion of ``subject``'s hand.

    ``pose_at(t_s)`` is a pure function of ``seed`` and ``t_s`` (seconds, from 0) while no pose is
    held; ``hold(pose)`` pins the hand to a pose (plus tremor) for calibration captures.
    ``seed`` defaults to the subject's own seed.
    """

    def __init__(self, subject: Subject | None = None, seed: int | None = None) -> None:
        self.subject = subject if subject is not None else Subject.default()
        self.seed = int(self.subject.seed if seed is None else seed)
        self._ratios = dip_ratios(self.subject)
        self._restart()
        rng = np.random.default_rng([self.seed, 0xD81F7])
        self._drift_f = rng.uniform(*DRIFT_HZ, (2, _N)) * 2 * math.pi
        self._drift_p = rng.uniform(0.0, 2 * math.pi, (2, _N))
        # one sinusoid in each half of the band, ≥ 1 Hz apart, so that their beat does not
        # silence a joint for seconds
        lo, hi = TREMOR_HZ
        mid = (lo + hi) / 2
        bands = np.array([[lo], [mid + 0.5]]), np.array([[mid - 0.5], [hi]])
        self._tremor_f = rng.uniform(bands[0], bands[1], (2, _N)) * 2 * math.pi
        self._tremor_p = rng.uniform(0.0, 2 * math.pi, (2, _N))
        self._held: np.ndarray | None = None
        self._follow: tuple[float, Callable[[float], np.ndarray]] | None = None
        self._blend: tuple[float, float, np.ndarray] | None = None  # (t0, duration, from pose)

    # --- the free motion ---------------------------------------------------------------------

    def _restart(self) -> None:
        """Forget the segments: they are regenerated (identically) from time 0."""
        self._base = 0  # index of the first segment kept
        self._starts: list[float] = [0.0]  # start time of each kept segment (and the next), s
        self._moves: list[float] = []  # transition duration of each kept segment, s
        self._keys: list[np.ndarray] = [named_pose("flat", subject=self.subject)]

    def _segment(self, k: int) -> None:
        """Append segment ``k`` (its target posture and timing), drawn from its own stream."""
        rng = np.random.default_rng([self.seed, 0x5E6, k])
        move = float(rng.uniform(*MOVE_S))
        dwell = float(rng.uniform(*DWELL_S))
        self._keys.append(random_poses(rng, 1, subject=self.subject, margin=_MARGIN)[0])
        self._moves.append(move)
        self._starts.append(self._starts[-1] + move + dwell)

    def free_pose_at(self, t_s: float) -> np.ndarray:
        """The free motion at ``t_s`` seconds (ignores :meth:`hold`), (25,) radians."""
        t = max(float(t_s), 0.0)
        if t < self._starts[0]:
            self._restart()  # an old time: only after pruning, so rare
        while self._starts[-1] <= t:
            self._segment(self._base + len(self._moves))
        if len(self._moves) > 2 * _KEEP_SEGMENTS:
            # a daemon emulates for days: keep memory flat by dropping segments long past
            drop = len(self._moves) - _KEEP_SEGMENTS
            del self._starts[:drop], self._moves[:drop], self._keys[:drop]
            self._base += drop
        k = bisect.bisect_right(self._starts, t) - 1
        tau = min((t - self._starts[k]) / self._moves[k], 1.0)
        a, b = self._keys[k], self._keys[k + 1]
        pose = a + (b - a) * _min_jerk(tau)
        drift = (DRIFT_RAD * np.sin(self._drift_f * t + self._drift_p)).sum(axis=0)
        pose = np.clip(pose + drift, JOINT_LOWER, JOINT_UPPER)
        return derive_coupled(pose, self._ratios)

    # --- holding -----------------------------------------------------------------------------

    def tremor(self, t_s: float) -> np.ndarray:
        """Physiological tremor at ``t_s``: 8–12 Hz, ≈ 0.05° RMS per joint, radians."""
        return (TREMOR_RAD * np.sin(self._tremor_f * t_s + self._tremor_p)).sum(axis=0)

    def hold(
        self, pose: np.ndarray | None, *, t_s: float | None = None, transition_s: float = 1.0
    ) -> None:
        """Hold ``pose`` (25 radians, kept as given, within range) from now on; None resumes.

        Without ``t_s`` the change is immediate. With ``t_s`` (the current time, s) the hand moves
        there, or back into the free motion, with a minimum-jerk transition of ``transition_s``.
        """
        start = self.pose_at(t_s) if t_s is not None else None
        self._follow = None
        if pose is None:
            self._held = None
        else:
            p = np.asarray(pose, dtype=float)
            if p.shape != (_N,):
                raise ValueError(f"expected {_N} joint angles, got shape {p.shape}")
            self._held = np.clip(p, JOINT_LOWER, JOINT_UPPER)
        if start is not None and transition_s > 0:
            self._blend = (float(t_s), float(transition_s), start)  # type: ignore[arg-type]
        else:
            self._blend = None

    def follow(
        self, trajectory: Callable[[float], np.ndarray], *, t_s: float, transition_s: float = 0.3
    ) -> None:
        """Move along ``trajectory(seconds since t_s)`` ((25,) radians, plus tremor) from
        ``t_s`` on, blending in from the current pose over ``transition_s``; :meth:`hold` ends it.

        A video calibration's simulated user mirrors an animation this way: the hand's motion
        stays a pure function of time.
        """
        start = self.pose_at(t_s)
        self._held = None
        self._follow = (float(t_s), trajectory)
        self._blend = (float(t_s), float(transition_s), start) if transition_s > 0 else None

    @property
    def held(self) -> np.ndarray | None:
        """The pose being held (radians), or None during free motion."""
        return None if self._held is None else self._held.copy()

    def pose_at(self, t_s: float) -> np.ndarray:
        """The true joint angles at ``t_s`` seconds, (25,) radians in JOINT_NAMES order."""
        if self._follow is not None:
            t0, trajectory = self._follow
            pose = np.asarray(trajectory(t_s - t0), dtype=float) + self.tremor(t_s)
            target = np.clip(pose, JOINT_LOWER, JOINT_UPPER)
        elif self._held is None:
            target = self.free_pose_at(t_s)
        else:
            target = np.clip(self._held + self.tremor(t_s), JOINT_LOWER, JOINT_UPPER)
        if self._blend is not None:
            t0, dur, start = self._blend
            tau = (t_s - t0) / dur
            if tau < 1.0:
                return start + (target - start) * _min_jerk(max(tau, 0.0))
            self._blend = None
        return target

    def trajectory(self, times_s: np.ndarray) -> np.ndarray:
        """``pose_at`` for each time, (len(times), 25) radians."""
        return np.array([self.pose_at(float(t)) for t in np.asarray(times_s, dtype=float)])


__all__ = ["MotionGenerator"]
