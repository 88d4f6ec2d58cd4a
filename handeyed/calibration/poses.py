"""The calibration pose set: what the user is prompted to hold, and in which camera view.

The paper prompts "a series of hand postures" and fits each joint from the captures; a fit is
only as good as the range its labels cover, so the set is built in series, each sweeping the
joints one view measures well across their range (calibration-literature §3: the poses must
reach MCP ≈ 90° and PIP ≈ 100°, or the gains are extrapolated in power grasps):

* ``side_radial`` / ``side_ulnar``: the long fingers flexing together from flat to a power
  grasp, plus MCP-only and PIP-only bends (so MCP and PIP labels do not move in lock-step);
* ``back``: spreads from fingers together to full spread, at a few MCP flexions (the abduction
  sensors also feel neighbouring MCP flexion, so the fit needs that variation);
* ``thumb``: a grid of TM flexion × TM abduction with MCP and IP bends (thumb rotation and
  abduction sensors mix both TM angles);
* the named postures of the paper's prompts: flat, fist, spread, point, thumb opposition,
  pinch, power grasp.

Every series level is a target, not the truth: the user holds it imperfectly, and the labels
are what the camera sees.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from handeyed.calibration.session import CapturePose
from handeyed.emulator.motion import named_pose
from handeyed.hand import JOINT_INDEX, JOINT_NAMES, LONG_FINGERS, angles_vector, clip_to_range

#: (MCP, PIP) degrees of the flexion series, flat to power grasp.
FLEXION_LEVELS = ((0, 0), (15, 20), (30, 40), (45, 55), (60, 70), (75, 85), (90, 100))
#: Named postures and the view each is captured in.
NAMED = (
    ("flat", "back"),
    ("spread", "back"),
    ("fist", "side_radial"),
    ("power_grasp", "side_ulnar"),
    ("point", "side_radial"),
    ("thumb_opposition", "thumb"),
    ("pinch", "thumb"),
)
_DIP_RATIO = 2.0 / 3.0


def _pose(**deg: float) -> np.ndarray:
    """The 25 angles (radians) with the named joints set in degrees, the rest 0."""
    return angles_vector({name: math.radians(v) for name, v in deg.items()})


def _flexion(mcp: float, pip: float) -> np.ndarray:
    a = np.zeros(len(JOINT_NAMES))
    for f in LONG_FINGERS:
        a[JOINT_INDEX[f"{f}_mcp"]] = math.radians(mcp)
        a[JOINT_INDEX[f"{f}_pip"]] = math.radians(pip)
        a[JOINT_INDEX[f"{f}_dip"]] = math.radians(pip * _DIP_RATIO)
    # A closing hand arches the palm and brings the thumb in a little.
    closure = min(1.0, (mcp + pip) / 190.0)
    a[JOINT_INDEX["pinky_cmc"]] = math.radians(20 * closure)
    a[JOINT_INDEX["ring_cmc"]] = math.radians(12 * closure)
    a[JOINT_INDEX["index_cmc"]] = math.radians(4 * closure)
    a[JOINT_INDEX["thumb_tm_abd"]] = math.radians(15)
    return a


def _spread(level: float, mcp: float) -> np.ndarray:
    from handeyed.hand import JOINT_BY_NAME

    a = np.zeros(len(JOINT_NAMES))
    for f in LONG_FINGERS:
        joint = JOINT_BY_NAME[f"{f}_abd"]
        # Positive level spreads every finger away from the middle one (index radial, ring and
        # pinky ulnar); negative presses them together.
        outward = joint.upper if f in ("index",) else joint.lower
        # Fingers can press together much less far than they spread: 30 % of the range.
        value = 0.0 if f == "middle" else level * outward * (1.0 if level >= 0 else 0.3)
        a[JOINT_INDEX[f"{f}_abd"]] = value
        a[JOINT_INDEX[f"{f}_mcp"]] = math.radians(mcp)
        a[JOINT_INDEX[f"{f}_pip"]] = math.radians(mcp * 0.4)
        a[JOINT_INDEX[f"{f}_dip"]] = math.radians(mcp * 0.4 * _DIP_RATIO)
    a[JOINT_INDEX["thumb_tm_abd"]] = math.radians(20 + 30 * max(level, 0.0))
    return a


def _thumb(tm_flex: float, tm_abd: float, mcp: float, ip: float) -> np.ndarray:
    return _pose(thumb_tm_flex=tm_flex, thumb_tm_abd=tm_abd, thumb_mcp=mcp, thumb_ip=ip)


def _latin_hypercube(n: int, lows: tuple[float, ...], highs: tuple[float, ...],
                     seed: int) -> np.ndarray:  # fmt: skip
    """``n`` points spread over the box: each dimension's range cut in ``n`` strata, one point
    per stratum, strata paired at random (a fixed ``seed``: the pose set is predetermined)."""
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(lows, float), np.asarray(highs, float)
    u = (np.argsort(rng.random((len(lo), n)), axis=1).T + rng.random((n, len(lo)))) / n
    return lo + u * (hi - lo)


def _series() -> list[list[tuple[str, str, np.ndarray, str]]]:
    """The pose series, each a list of (name, view, angles, prompt)."""
    side: dict[str, list[tuple[str, str, np.ndarray, str]]] = {"side_radial": [], "side_ulnar": []}
    for view, seed in (("side_radial", 11), ("side_ulnar", 12)):
        for mcp, pip in FLEXION_LEVELS[::2]:
            side[view].append(
                (
                    f"flex-{mcp}-{pip}-{view[5:]}",
                    view,
                    _flexion(mcp, pip),
                    f"curl all four fingers together: knuckles {mcp}°, middle joints {pip}°",
                )
            )
        for mcp, pip in _latin_hypercube(6, (0, 0), (90, 100), seed).round():
            side[view].append(
                (
                    f"bend-{mcp:.0f}-{pip:.0f}-{view[5:]}",
                    view,
                    _flexion(mcp, pip),
                    f"knuckles {mcp:.0f}°, middle joints {pip:.0f}°",
                )
            )
    back = []
    for level, mcp, tm_flex, tm_abd in _latin_hypercube(16, (-0.6, 0, 0, 0), (1.0, 40, 40, 60), 13):
        a = _spread(level, mcp)
        a[JOINT_INDEX["thumb_tm_flex"]] = math.radians(tm_flex)
        a[JOINT_INDEX["thumb_tm_abd"]] = math.radians(tm_abd)
        back.append(
            (
                f"spread-{level:+.2f}-{mcp:.0f}-{tm_flex:.0f}-{tm_abd:.0f}",
                "back",
                a,
                "spread the fingers" if level > 0 else "fingers together, straight",
            )
        )
    thumb = []
    grid = _latin_hypercube(12, (0, 0, 0, 0), (45, 50, 50, 80), 14)
    for k, (tm_flex, tm_abd, mcp, ip) in enumerate(grid):
        # Every other thumb pose is filmed by the view that follows the prompted thumb: it sees
        # a bent thumb's MCP/IP markers; the fixed view measures TM flexion better.
        thumb.append(
            (
                f"thumb-{tm_flex:.0f}-{tm_abd:.0f}-{mcp:.0f}-{ip:.0f}",
                "thumb_bent" if k % 2 else "thumb",
                _thumb(tm_flex, tm_abd, mcp, ip),
                f"thumb across the palm {tm_flex:.0f}°, away from the index {tm_abd:.0f}°, "
                f"bend {mcp:.0f}°/{ip:.0f}°",
            )
        )
    named = [(name, view, named_pose(name), name.replace("_", " ")) for name, view in NAMED]
    return [side["side_radial"], back, side["side_ulnar"], thumb, named]


def pose_set(*, quick: bool = False, count: int | None = None) -> list[CapturePose]:
    """The prompted poses, in the order they are shown.

    The series are interleaved (one pose of each in turn), so any prefix covers every view:
    ``count`` takes the first ``count`` poses; ``quick`` is the first 12 (a re-don or a smoke
    test). Without either, the whole set.
    """
    series = _series()
    order: list[tuple[str, str, np.ndarray, str]] = []
    for k in range(max(len(s) for s in series)):
        order.extend(s[k] for s in series if k < len(s))
    n = 12 if quick else count if count is not None else len(order)
    poses = []
    for name, view, angles, prompt in order[:n]:
        target = clip_to_range(angles)
        poses.append(CapturePose(name, view, dict(zip(JOINT_NAMES, target.tolist(), strict=True)),
                                 prompt))  # fmt: skip
    return poses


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
