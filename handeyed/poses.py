"""The pose vocabulary: every named posture, pose set and pose generator handeyed uses.

One module, so the emulated subject, the calibration prompts, the vision tests and the re-don
agree on what "a fist" or "a spread" is. All angles are radians in
:data:`handeyed.hand.JOINT_NAMES` order (degrees only inside the tables, for readability).

* :func:`named_pose`: the paper's prompted postures (flat, fist, spread, point, thumb
  opposition, pinch, power grasp);
* :func:`random_poses`: random plausible postures built from synergies (the long fingers close
  together in grasps, abduction narrows as the fingers flex, the three CMC joints follow the palm
  arch (:data:`handeyed.hand.ARCH_WEIGHTS`), every DIP is the subject's ``dip_ratio`` × PIP);
  the emulated subject moves through them and the evaluation holds them out;
* :func:`pose_set`: the calibration prompts, each with the camera view it needs. A fit is only
  as good as the range its labels cover, so the set is built in series, each sweeping the joints
  one view measures well across their range (calibration-literature §3: the poses must reach
  MCP ≈ 90° and PIP ≈ 100°, or the gains are extrapolated in power grasps): ``side_radial`` /
  ``side_ulnar`` curls from flat to a power grasp plus MCP-only and PIP-only bends; ``back``
  spreads at a few MCP flexions; ``thumb`` a grid of TM flexion × abduction with MCP and IP
  bends; then the named postures. Every level is a target, not the truth: the user holds it
  imperfectly, and the labels are what the camera sees;
* :func:`redo_poses`: the two poses of the quick re-don;
* :func:`well_presented`: random poses a given camera view shows well (vision tests, bench).

A "subject" argument is anything with a ``dip_ratio`` mapping (finger → DIP/PIP ratio), such as
:class:`handeyed.emulator.subject.Subject`; without one the paper's 2/3 is used.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from types import MappingProxyType
from typing import Protocol

import numpy as np

from handeyed.hand import (
    ARCH_WEIGHTS,
    DEFAULT_DIP_RATIO,
    DIP_OF_PIP,
    JOINT_BY_NAME,
    JOINT_INDEX,
    JOINT_LOWER,
    JOINT_NAMES,
    JOINT_UPPER,
    LONG_FINGERS,
    angles_vector,
    clip_to_range,
)
from handeyed.records import CapturePose

_N = len(JOINT_NAMES)
_J = JOINT_INDEX


class _HasDipRatio(Protocol):
    @property
    def dip_ratio(self) -> Mapping[str, float]: ...


# --- synergies and random postures -----------------------------------------------------------


def dip_ratios(subject: _HasDipRatio | None) -> np.ndarray:
    """The DIP/PIP ratio of each long finger (LONG_FINGERS order) of ``subject``, or 2/3."""
    if subject is None:
        return np.full(len(LONG_FINGERS), DEFAULT_DIP_RATIO)
    return np.array([subject.dip_ratio[f] for f in LONG_FINGERS])


_DIP_IDX = np.array([_J[d] for d in DIP_OF_PIP])
_PIP_IDX = np.array([_J[p] for p in DIP_OF_PIP.values()])
_ARCH_IDX = np.array([_J[j] for j in ARCH_WEIGHTS])
_ARCH_W = np.array(list(ARCH_WEIGHTS.values()))
_PINKY_CMC = _J["pinky_cmc"]


def derive_coupled(poses: np.ndarray, ratios: np.ndarray) -> np.ndarray:
    """Set the coupled joints in place: DIP = ratio × PIP, the CMCs from the pinky CMC (arch)."""
    poses[..., _DIP_IDX] = np.clip(
        poses[..., _PIP_IDX] * ratios, JOINT_LOWER[_DIP_IDX], JOINT_UPPER[_DIP_IDX]
    )
    arch = poses[..., _PINKY_CMC : _PINKY_CMC + 1] / ARCH_WEIGHTS["pinky_cmc"]
    poses[..., _ARCH_IDX] = np.clip(arch * _ARCH_W, JOINT_LOWER[_ARCH_IDX], JOINT_UPPER[_ARCH_IDX])
    return poses


def random_poses(
    rng: np.random.Generator, n: int, *, subject: _HasDipRatio | None = None, margin: float = 0.0
) -> np.ndarray:
    """``n`` random plausible postures, (n, 25) radians in JOINT_NAMES order.

    Built from synergies (see the module docstring). DIPs follow ``subject``'s ratio, or 2/3
    without one. ``margin`` (radians) keeps every joint that far inside its range of motion.
    """
    deg = math.radians
    out = np.zeros((n, _N))
    closure = rng.beta(1.1, 1.1, n)  # the common grasp closure, 0 open .. 1 fist
    per_finger = np.clip(closure[:, None] + rng.normal(0.0, 0.08, (n, 4)), 0.0, 1.0)
    # now and then one finger does its own thing (pointing, a lifted pinky …)
    odd = rng.random((n, 4)) < 0.06
    per_finger = np.where(odd, rng.uniform(0.0, 1.0, (n, 4)), per_finger)
    pip_share = np.clip(per_finger + rng.normal(0.0, 0.08, (n, 4)), 0.0, 1.0)
    for k, f in enumerate(LONG_FINGERS):
        out[:, _J[f"{f}_mcp"]] = (
            deg(-12.0) + deg(102.0) * per_finger[:, k] + rng.normal(0.0, deg(4.0), n)
        )
        out[:, _J[f"{f}_pip"]] = deg(100.0) * pip_share[:, k]
    # spread, narrowed by flexion (the fingers cannot spread in a fist)
    open_hand = 1.0 - per_finger.mean(axis=1)
    spread = rng.uniform(0.0, 1.0, n) * open_hand**1.5
    noise = rng.normal(0.0, deg(1.5), (n, 4))
    out[:, _J["index_abd"]] = deg(17.0) * spread + noise[:, 0]
    out[:, _J["middle_abd"]] = deg(2.0) * spread + noise[:, 1]
    out[:, _J["ring_abd"]] = -deg(11.0) * spread + noise[:, 2]
    out[:, _J["pinky_abd"]] = -deg(22.0) * spread + noise[:, 3]
    # thumb: opposition goes with closure, but the thumb also moves on its own
    own = rng.uniform(0.0, 1.0, (n, 4))
    mix = 0.5 * closure[:, None] + 0.5 * own
    out[:, _J["thumb_tm_abd"]] = deg(5.0) + deg(50.0) * own[:, 0]
    out[:, _J["thumb_tm_flex"]] = deg(-12.0) + deg(58.0) * mix[:, 1]
    out[:, _J["thumb_mcp"]] = deg(-8.0) + deg(60.0) * mix[:, 2]
    out[:, _J["thumb_ip"]] = deg(-12.0) + deg(88.0) * mix[:, 3]
    # palm arch: cupping goes with ulnar closure and thumb opposition
    cup = 0.5 * per_finger[:, 3] + 0.3 * own[:, 0] + 0.2 * rng.uniform(0.0, 1.0, n)
    out[:, _PINKY_CMC] = deg(25.0) * np.clip(cup, 0.0, 1.0)
    out[:, _J["wrist_pitch"]] = rng.normal(0.0, deg(18.0), n)
    out[:, _J["wrist_yaw"]] = rng.normal(deg(3.0), deg(7.0), n)
    out = np.clip(out, JOINT_LOWER + margin, JOINT_UPPER - margin)
    return derive_coupled(out, dip_ratios(subject))


def random_pose(rng: np.random.Generator, *, subject: _HasDipRatio | None = None) -> np.ndarray:
    """One random plausible posture, (25,) radians (for held-out evaluation)."""
    return random_poses(rng, 1, subject=subject)[0]


def _pose(**deg: float) -> np.ndarray:
    return angles_vector({name: math.radians(v) for name, v in deg.items()})


def _fingers(mcp: float, pip: float, abd: tuple[float, float, float, float] = (0, 0, 0, 0),
             **extra: float) -> dict[str, float]:  # fmt: skip
    d = {f"{f}_mcp": mcp for f in LONG_FINGERS} | {f"{f}_pip": pip for f in LONG_FINGERS}
    d |= dict(zip((f"{f}_abd" for f in LONG_FINGERS), abd, strict=True))
    return d | extra


#: The named postures, degrees for readability (DIP and the index/ring CMC are derived).
_NAMED_DEG: Mapping[str, dict[str, float]] = MappingProxyType(
    {
        "flat": _fingers(0, 0, thumb_tm_abd=10),
        "fist": _fingers(85, 100, pinky_cmc=15, thumb_tm_flex=35, thumb_tm_abd=25,
                         thumb_mcp=45, thumb_ip=30),
        "spread": _fingers(0, 0, (18, 0, -12, -22), thumb_tm_abd=55, thumb_tm_flex=-5),
        "point": _fingers(80, 95, pinky_cmc=12, thumb_tm_flex=30, thumb_tm_abd=20,
                          thumb_mcp=35, thumb_ip=20)
        | {"index_mcp": 0.0, "index_pip": 0.0, "index_abd": 3.0},
        "thumb_opposition": _fingers(15, 15, pinky_cmc=20, thumb_tm_flex=45,
                                     thumb_tm_abd=50, thumb_mcp=30, thumb_ip=20),
        "pinch": _fingers(30, 35, pinky_cmc=8, thumb_tm_flex=30, thumb_tm_abd=45,
                          thumb_mcp=25, thumb_ip=20)
        | {"index_mcp": 45.0, "index_pip": 50.0},
        "power_grasp": _fingers(90, 100, pinky_cmc=20, thumb_tm_flex=40, thumb_tm_abd=35,
                                thumb_mcp=40, thumb_ip=35),
    }
)  # fmt: skip
NAMED_POSES: tuple[str, ...] = tuple(_NAMED_DEG)


def named_pose(name: str, *, subject: _HasDipRatio | None = None) -> np.ndarray:
    """A named posture, (25,) radians: one of :data:`NAMED_POSES`.

    ``power_grasp`` reaches MCP 90° and PIP 100° (the calibration poses must, or the gains are
    extrapolated). DIPs follow ``subject``'s ratio, or 2/3 without one.
    """
    try:
        deg = _NAMED_DEG[name]
    except KeyError:
        raise KeyError(f"unknown pose {name!r} (known: {', '.join(NAMED_POSES)})") from None
    pose = np.clip(_pose(**deg), JOINT_LOWER, JOINT_UPPER)
    return derive_coupled(pose, dip_ratios(subject))


# --- the calibration prompts -------------------------------------------------------------------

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


def _flexion(mcp: float, pip: float) -> np.ndarray:
    a = np.zeros(len(JOINT_NAMES))
    for f in LONG_FINGERS:
        a[JOINT_INDEX[f"{f}_mcp"]] = math.radians(mcp)
        a[JOINT_INDEX[f"{f}_pip"]] = math.radians(pip)
        a[JOINT_INDEX[f"{f}_dip"]] = math.radians(pip * DEFAULT_DIP_RATIO)
    # A closing hand arches the palm and brings the thumb in a little.
    closure = min(1.0, (mcp + pip) / 190.0)
    a[JOINT_INDEX["pinky_cmc"]] = math.radians(20 * closure)
    a[JOINT_INDEX["ring_cmc"]] = math.radians(12 * closure)
    a[JOINT_INDEX["index_cmc"]] = math.radians(4 * closure)
    a[JOINT_INDEX["thumb_tm_abd"]] = math.radians(15)
    return a


def _spread(level: float, mcp: float) -> np.ndarray:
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
        a[JOINT_INDEX[f"{f}_dip"]] = math.radians(mcp * 0.4 * DEFAULT_DIP_RATIO)
    a[JOINT_INDEX["thumb_tm_abd"]] = math.radians(20 + 30 * max(level, 0.0))
    return a


def _thumb(tm_flex: float, tm_abd: float, mcp: float, ip: float) -> np.ndarray:
    return _pose(thumb_tm_flex=tm_flex, thumb_tm_abd=tm_abd, thumb_mcp=mcp, thumb_ip=ip)


def flexion_pose(mcp_deg: float, pip_deg: float) -> np.ndarray:
    """The four long fingers curled together (MCP, PIP in degrees; DIP 2/3 of PIP, the palm
    arch closing with the hand), (25,) radians: the flexion series' posture."""
    return clip_to_range(_flexion(mcp_deg, pip_deg))


def spread_pose(level: float, mcp_deg: float) -> np.ndarray:
    """The fingers spread (``level`` 1: fully, negative: pressed together) at an MCP flexion
    (degrees), (25,) radians: the spread series' posture."""
    return clip_to_range(_spread(level, mcp_deg))


def thumb_pose(tm_flex_deg: float, tm_abd_deg: float, mcp_deg: float, ip_deg: float) -> np.ndarray:
    """The thumb alone (TM flexion and abduction, MCP, IP in degrees; the fingers straight),
    (25,) radians: the thumb series' posture."""
    return clip_to_range(_thumb(tm_flex_deg, tm_abd_deg, mcp_deg, ip_deg))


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


# --- the quick re-don -------------------------------------------------------------------------

#: The re-don poses: a flat hand seen from the little-finger side (flexion of all four
#: fingers) and from the back (abduction and the thumb's TM abduction).
REDO_POSES = (("flat", "side_ulnar"), ("flat", "back"))


def redo_poses() -> list[CapturePose]:
    """The prompts of the quick re-don (:data:`REDO_POSES`), as capture poses."""
    return [
        CapturePose(f"{name}-{view}", view,
                    dict(zip(JOINT_NAMES, named_pose(name).tolist(), strict=True)),
                    f"{name.replace('_', ' ')} (re-don)")
        for name, view in REDO_POSES
    ]  # fmt: skip


# --- poses each camera view shows well ---------------------------------------------------------


def well_presented(view: str, rng: np.random.Generator) -> np.ndarray:
    """A random pose (25 angles, radians) that ``view`` shows well.

    Side views: the long fingers flexed alike (MCP 0–50°, PIP 0–60°, DIP 0–40°, each finger
    within ±8° of the others) so none hides behind its neighbour. Back view: fingers nearly
    straight (≤ 20°) and spread anywhere in 70% of their abduction range. Thumb view: thumb MCP
    0–40°, IP 0–45°, TM flexion 0–30°, long fingers nearly straight. Wrist views: the hand
    flat, the wrist anywhere in its range along the view's angle (``side_wrist`` pitch −65…55°,
    ``back_wrist`` yaw −15…25°) and within ±5° across it.
    """
    a = np.zeros(len(JOINT_NAMES))
    idx = JOINT_INDEX
    deg = np.radians
    if view in ("side_radial", "side_ulnar"):
        base = rng.uniform([0, 0, 0], [50, 60, 40])
        for f in LONG_FINGERS:
            mcp, pip, dip = np.clip(base + rng.uniform(-8, 8, 3), 0, None)
            a[idx[f"{f}_mcp"]], a[idx[f"{f}_pip"]], a[idx[f"{f}_dip"]] = deg([mcp, pip, dip])
            a[idx[f"{f}_abd"]] = deg(rng.uniform(-4, 4))
    elif view == "back":
        for f in LONG_FINGERS:
            j = JOINT_BY_NAME[f"{f}_abd"]
            a[idx[f"{f}_abd"]] = rng.uniform(0.7 * j.lower, 0.7 * j.upper)
            a[idx[f"{f}_mcp"]] = deg(rng.uniform(0, 20))
            a[idx[f"{f}_pip"]] = deg(rng.uniform(0, 20))
            a[idx[f"{f}_dip"]] = deg(rng.uniform(0, 15))
        a[idx["thumb_tm_abd"]] = deg(rng.uniform(10, 50))
        a[idx["thumb_tm_flex"]] = deg(rng.uniform(0, 20))
    elif view in ("thumb", "thumb_bent"):
        a[idx["thumb_mcp"]] = deg(rng.uniform(0, 40))
        a[idx["thumb_ip"]] = deg(rng.uniform(0, 45))
        a[idx["thumb_tm_flex"]] = deg(rng.uniform(0, 30))
        a[idx["thumb_tm_abd"]] = deg(rng.uniform(10, 40))
        for f in LONG_FINGERS:
            a[idx[f"{f}_mcp"]] = deg(rng.uniform(0, 15))
    elif view in ("side_wrist", "back_wrist"):
        along, across = ("wrist_pitch", "wrist_yaw")
        if view == "back_wrist":
            along, across = across, along
        j = JOINT_BY_NAME[along]
        a[idx[along]] = rng.uniform(j.lower + deg(5.0), j.upper - deg(5.0))
        a[idx[across]] = deg(rng.uniform(-5, 5))
    else:
        raise KeyError(f"unknown view {view!r}")
    return clip_to_range(a)
