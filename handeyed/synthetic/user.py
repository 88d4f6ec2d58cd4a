"""The simulated user: a synthetic subject who follows the calibration prompts, imperfectly.

With an emulated glove it stands in for the person in front of the camera: shown a prompt, the
subject's hand moves to its own rendition of the target and holds it; shown an animated segment
of a video session (:mod:`handeyed.calibration.motion`), it mirrors the animation with a reaction
lag and a slowly wandering error. It is a *prompter* for the calibration controller:
``show(pose)`` presents a still prompt, ``perform(segment)`` plays an animation,
``release()`` ends the session.
"""

from __future__ import annotations

import asyncio
import zlib
from typing import Any

import numpy as np

from handeyed.hand import JOINT_NAMES, angles_vector, clip_to_range
from handeyed.records import CapturePose

#: How late a person's hand follows an animation, seconds (uniform per user).
REACTION_S = (0.15, 0.35)
#: Frequencies of the wandering error while mirroring an animation (Hz, uniform per joint).
WANDER_HZ = (0.1, 0.6)


def user_rendition(
    target: np.ndarray, rng: np.random.Generator, finger_deg: float = 3.0
) -> np.ndarray:
    """What a person really forms when shown ``target`` (radians): a few degrees off per joint,
    the DIP still following its PIP loosely, within the range of motion."""
    held = target + np.radians(rng.normal(0.0, finger_deg, target.shape))
    return clip_to_range(held)


class SimulatedUser:
    """The emulated subject following the prompts: holds each target imperfectly.

    With an emulated glove this stands in for the person: on each prompt the subject's hand
    moves (minimum-jerk, ``transition_s``) to its own rendition of the target, with this
    subject's DIP/PIP ratio and a few degrees of error per joint, and holds it.

    People are less obliging, and these modes behave like them (the tests use them):

    * ``linger_s``: the prompt is seen, but the hand stays in the previous pose that long before
      it moves (the capture must not take the previous pose for the new one);
    * ``overshoot_deg``: the hand first goes that far past the target on every joint it moves,
      then settles back onto it over another transition;
    * ``drift_deg_s``: while holding, the hand creeps (a random walk at that rate, degrees per
      second, never more than 3° from the pose).
    """

    def __init__(self, emulator: Any, rng: np.random.Generator, *, finger_deg: float = 3.0,
                 transition_s: float = 0.5, linger_s: float = 0.0, overshoot_deg: float = 0.0,
                 drift_deg_s: float = 0.0) -> None:  # fmt: skip
        self.emulator = emulator
        self.rng = rng
        #: This user's reaction lag behind an animation, seconds.
        self.reaction_s = float(rng.uniform(*REACTION_S))
        self.finger_deg = finger_deg
        self.transition_s = transition_s
        self.linger_s = linger_s
        self.overshoot_deg = overshoot_deg
        self.drift_deg_s = drift_deg_s
        self.held: np.ndarray | None = None  # what the hand holds (or is moving to), radians
        self._timers: list[asyncio.TimerHandle] = []
        self._pose_id = 0  # the pose being held: a drift or settle of an older one stops
        self._mirror_key: int | None = None  # drawn at the first animation (see mirroring)
        self._mirrored: dict[str, int] = {}  # times each segment (by name) was mirrored

    def follow(self, pose: CapturePose) -> np.ndarray:
        """Start holding this user's rendition of ``pose``; returns the held angles (radians)."""
        target = angles_vector(pose.target)
        target = self.emulator.subject.true_dip(target)
        held = user_rendition(target, self.rng, self.finger_deg)
        self._pose_id += 1
        pid = self._pose_id
        if self.overshoot_deg > 0 and self.held is not None:
            past = held + np.sign(held - self.held) * np.radians(self.overshoot_deg)
            self.emulator.hold(clip_to_range(past), transition_s=self.transition_s)
            self._later(self.transition_s, self._settle, pid, held)
        else:
            self.emulator.hold(held, transition_s=self.transition_s)
        self.held = held
        if self.drift_deg_s > 0:
            settled = self.transition_s * (2 if self.overshoot_deg > 0 else 1)
            self._later(settled, self._drift, pid, held)
        return held

    def _settle(self, pid: int, held: np.ndarray) -> None:
        if pid == self._pose_id:
            self.emulator.hold(held, transition_s=self.transition_s)

    def _drift(self, pid: int, base: np.ndarray, step_s: float = 0.2) -> None:
        if pid != self._pose_id or self.held is None:
            return
        step = np.radians(self.drift_deg_s * step_s)
        pose = self.held + self.rng.normal(0.0, step, base.shape)
        pose = base + np.clip(pose - base, -np.radians(3.0), np.radians(3.0))
        self.held = clip_to_range(pose)
        self.emulator.hold(self.held, transition_s=step_s)
        self._later(step_s, self._drift, pid, base)

    def _later(self, delay_s: float, fn: Any, *args: Any) -> None:
        self._timers.append(asyncio.get_running_loop().call_later(delay_s, fn, *args))

    def _cancel(self) -> None:
        for timer in self._timers:
            timer.cancel()
        self._timers.clear()

    def mirroring(self, segment: Any) -> Any:
        """What this user's hand does while mirroring ``segment`` (a
        :class:`~handeyed.calibration.motion.Segment`): a function of seconds since the
        animation started, (25,) radians. The hand is :attr:`reaction_s` late, and each joint
        wanders off the animation by up to about ``finger_deg`` (two slow sinusoids); the DIPs
        follow this subject's ratio, everything within the range of motion.

        The wander is this user's for this segment (by name, and how many times it was
        mirrored before), whatever was played before it: a session that plays something else
        first (another guidance) sees the same user in the segments both play, so two sessions
        differ by what they played, not by the user's luck."""
        n = len(JOINT_NAMES)
        if self._mirror_key is None:
            self._mirror_key = int(self.rng.integers(2**63))
        times = self._mirrored.get(segment.name, 0)
        self._mirrored[segment.name] = times + 1
        rng = np.random.default_rng([self._mirror_key, zlib.crc32(segment.name.encode()), times])
        freq = 2 * np.pi * rng.uniform(*WANDER_HZ, (2, n))
        phase = rng.uniform(0.0, 2 * np.pi, (2, n))
        amp = np.radians(self.finger_deg) * rng.uniform(0.3, 0.8, (2, n))
        lag = self.reaction_s
        true_dip = self.emulator.subject.true_dip

        def hand_at(t_s: float) -> np.ndarray:
            wander = (amp * np.sin(freq * t_s + phase)).sum(axis=0)
            return np.asarray(true_dip(clip_to_range(segment.target_at(t_s - lag) + wander)))

        return hand_at

    async def perform(self, segment: Any) -> None:
        """The animation of ``segment`` starts now: the hand mirrors it (see :meth:`mirroring`)
        until the next prompt; returns at once."""
        self._cancel()
        self._pose_id += 1
        self.emulator.follow(self.mirroring(segment), transition_s=self.transition_s)
        self.held = None

    def release(self) -> None:
        self._cancel()
        self._pose_id += 1
        self.held = None
        self.emulator.hold(None, transition_s=self.transition_s)

    async def show(self, pose: CapturePose) -> None:
        """The prompt appears: move to this user's rendition of ``pose`` and settle there (a
        lingering user starts moving only ``linger_s`` later, and this returns at once)."""
        self._cancel()
        if self.linger_s > 0:
            self._later(self.linger_s, self.follow, pose)
            return
        self.follow(pose)
        await asyncio.sleep(self.transition_s)
