"""The simulated user: a synthetic subject who follows the calibration prompts, imperfectly.

With an emulated glove it stands in for the person in front of the camera: shown a prompt, the
subject's hand moves to its own rendition of the target and holds it. It is a *prompter* for the
calibration controller: ``show(pose)`` presents a prompt, ``release()`` ends the session.
"""

from __future__ import annotations

import asyncio
from typing import Any

import numpy as np

from handeyed.hand import JOINT_NAMES, clip_to_range
from handeyed.records import CapturePose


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
    """

    def __init__(self, emulator: Any, rng: np.random.Generator, *, finger_deg: float = 3.0,
                 transition_s: float = 0.5) -> None:  # fmt: skip
        self.emulator = emulator
        self.rng = rng
        self.finger_deg = finger_deg
        self.transition_s = transition_s

    def follow(self, pose: CapturePose) -> np.ndarray:
        """Start holding this user's rendition of ``pose``; returns the held angles (radians)."""
        target = np.array([pose.target.get(j, 0.0) for j in JOINT_NAMES])
        target = self.emulator.subject.true_dip(target)
        held = user_rendition(target, self.rng, self.finger_deg)
        self.emulator.hold(held, transition_s=self.transition_s)
        return held

    def release(self) -> None:
        self.emulator.hold(None, transition_s=self.transition_s)

    async def show(self, pose: CapturePose) -> None:
        """The prompt appears: move to this user's rendition of ``pose`` and settle there."""
        self.follow(pose)
        await asyncio.sleep(self.transition_s)
