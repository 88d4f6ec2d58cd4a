"""The guided motion of a video calibration: a script of segments the user mirrors.

A still-prompt session asks for 55 poses, each formed and held; a video session instead shows an
animation of the target hand moving slowly through a joint group's range, and the camera labels
every frame. Each :class:`Segment` is one view and one trajectory (keyframe postures joined by
minimum-jerk moves, with a short lead-in on the first, so the user can turn the hand and catch
up): curls from flat to a fist (and MCP-only, PIP-only bends, so flexion of the two joints is not
one line), spreads at several MCP flexions, thumb circles and opposition, palm cupping, wrist
bends. :func:`default_script` is the whole motion, within :data:`BUDGET_S`.

Everything is radians in :data:`handeyed.hand.JOINT_NAMES` order; times are seconds from the
segment's start. The postures come from the one pose vocabulary (:mod:`handeyed.poses`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from handeyed.hand import JOINT_INDEX, JOINT_NAMES, clip_to_range
from handeyed.poses import flexion_pose, named_pose, spread_pose, thumb_pose

#: The whole session's time budget, seconds of motion (the script and its extensions).
BUDGET_S = 60.0
#: The budgets a user may give a video session instead (s: ``calibrate --budget``).
BUDGET_RANGE_S = (5.0, 300.0)
#: The first keyframe is held this long before the motion starts (s): the user turns the hand
#: to the view and takes the starting posture.
LEAD_IN_S = 0.75


def _min_jerk(tau: np.ndarray | float) -> Any:
    return tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau))


@dataclass(frozen=True)
class Segment:
    """One guided motion: the ``view`` the camera sees it in, and keyframe postures (each (25,)
    radians) passed through in ``duration_s`` seconds (lead-in included).

    ``group`` names what it is for (``flexion``, ``abduction``, ``thumb``, ``arch``, ``wrist``);
    ``prompt`` is what the user is told; ``why`` is set on a repeat the guidance asked for.
    """

    name: str
    view: str
    group: str
    keyframes: tuple[np.ndarray, ...] = field(repr=False)
    duration_s: float
    prompt: str
    why: str = ""
    lead_in_s: float = LEAD_IN_S

    def __post_init__(self) -> None:
        if len(self.keyframes) < 2:
            raise ValueError(f"segment {self.name!r}: needs at least two keyframes")
        if self.duration_s <= self.lead_in_s:
            raise ValueError(f"segment {self.name!r}: duration must exceed the lead-in")
        for k in self.keyframes:
            if np.shape(k) != (len(JOINT_NAMES),):
                raise ValueError(f"segment {self.name!r}: keyframes must be 25 angles")

    def target_at(self, t_s: float) -> np.ndarray:
        """The animated target at ``t_s`` seconds into the segment, (25,) radians (the first
        keyframe before the motion starts, the last after it ends)."""
        moves = len(self.keyframes) - 1
        span = self.duration_s - self.lead_in_s
        x = min(max((t_s - self.lead_in_s) / span, 0.0), 1.0) * moves
        k = min(int(x), moves - 1)
        a, b = self.keyframes[k], self.keyframes[k + 1]
        return np.asarray(a + (b - a) * _min_jerk(x - k))

    def targets(self, times_s: np.ndarray) -> np.ndarray:
        """:meth:`target_at` at each time, (len(times), 25) radians."""
        return np.array([self.target_at(float(t)) for t in np.asarray(times_s, float)])

    def range_deg(self) -> dict[str, float]:
        """The range each joint sweeps in this segment, degrees (joints that move ≥ 1°)."""
        k = np.degrees(np.asarray(self.keyframes))
        span = k.max(axis=0) - k.min(axis=0)
        return {j: float(span[i]) for i, j in enumerate(JOINT_NAMES) if span[i] >= 1.0}

    @property
    def motion(self) -> str:
        """The script's segment this one is, or was cut from (:func:`motion_of`)."""
        return motion_of(self.name)

    @property
    def moves(self) -> int:
        """Keyframe-to-keyframe moves in this segment."""
        return len(self.keyframes) - 1

    @property
    def move_s(self) -> float:
        """Seconds each move takes."""
        return (self.duration_s - self.lead_in_s) / self.moves

    def part_s(self, moves: int, pace: float = 1.0) -> float:
        """How long a :meth:`part` of ``moves`` moves at ``pace`` takes (s, lead-in included)."""
        return self.lead_in_s + moves * self.move_s * pace

    def part(self, first: int, moves: int, why: str, *, pace: float = 1.0) -> Segment:
        """Moves ``first``..``first + moves - 1`` of this segment played again, ``pace`` times as
        slowly, told ``why`` (named ``<name>#again``; the lead-in holds its first keyframe)."""
        if not (first >= 0 and moves >= 1 and first + moves <= self.moves) or pace <= 0:
            raise ValueError(f"segment {self.name!r}: no part of {moves} move(s) from move "
                             f"{first} at pace {pace} in its {self.moves}")  # fmt: skip
        return Segment(f"{self.motion}#again", self.view, self.group,
                       self.keyframes[first : first + moves + 1], self.part_s(moves, pace),
                       self.prompt, why, self.lead_in_s)  # fmt: skip

    def to_json(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "view": self.view,
            "group": self.group,
            "duration_s": self.duration_s,
            "lead_in_s": self.lead_in_s,
            "prompt": self.prompt,
            "why": self.why,
            "keyframes": [dict(zip(JOINT_NAMES, k.tolist(), strict=True)) for k in self.keyframes],
        }

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> Segment:
        """The inverse of :meth:`to_json`; ValueError/KeyError/TypeError for a malformed one."""
        keys = []
        for frame in data["keyframes"]:
            a = np.zeros(len(JOINT_NAMES))
            for joint, value in dict(frame).items():
                a[JOINT_INDEX[joint]] = float(value)
            keys.append(a)
        return cls(str(data["name"]), str(data["view"]), str(data["group"]), tuple(keys),
                   float(data["duration_s"]), str(data.get("prompt", "")),
                   str(data.get("why", "")), float(data.get("lead_in_s", LEAD_IN_S)))  # fmt: skip


def _with(base: np.ndarray, **deg: float) -> np.ndarray:
    a = base.copy()
    for joint, value in deg.items():
        a[JOINT_INDEX[joint]] = math.radians(value)
    return clip_to_range(a)


def default_script() -> tuple[Segment, ...]:
    """The guided motion, in order (51 s; the rest of :data:`BUDGET_S` is for repeats).

    The radial side view hooks the long fingers (PIP only) and bends only the knuckles (MCP
    only); the ulnar side view hooks them, half-curls them and curls them into a fist: MCP and
    PIP are labelled apart across their whole range. The radial view has no fist: the index
    finger's PIP is labelled only from that side (from the other, the other fingers hide it),
    and in a fist its middle-phalanx and DIP markers turn away from the camera, so the PIP was
    labelled over 0–45° of its 100° and its map extrapolated (seed 13, 18-sensor glove,
    ``evaluate --fps 15``: held-out index PIP 5.18°, the DIP that follows it 6.97°, all 2.51°;
    with the hook 1.94°, 2.70°, 1.89°). The back view spreads and closes the fingers at MCP 0°,
    20° and 40° (abduction sensors feel neighbouring flexion), swings the thumb out and in at TM
    flexion 0°, 25° and 45°, and cups the palm. TM abduction is measured only from the back:
    swept there at one TM flexion, its map cannot tell the thumb's rotation sensor's part from
    the abduction sensor's and swings once the thumb flexes (seed 7: 13.6° held-out error, 4.0°
    with the thumb swing). The thumb view circles the TM joint with the MCP and IP bending; the
    view that follows the thumb sees opposition. The wrist bends from extension to flexion seen
    from the thumb's side (``side_wrist``), then swings from the little finger's side to the
    thumb's seen from the back (``back_wrist``), the forearm's cuff in the picture: one move
    each, 2 s with the lead-in (the 4 s a single wrist segment took before). Longer wrist
    segments (5 s and 3.5 s, three moves each) labelled the wrist better (seeds 7 and 21,
    ``evaluate --fps 15``, at 59cbd1d: held-out wrist 0.44° and 0.47° against 0.68° and 0.59°),
    but the 4.5 s they took from the repeats cost subject 21 its little-finger-side curl repeat
    (ring CMC 3.2° → 6.1°, all posture joints 2.35° → 2.67°).
    """
    flat = named_pose("flat")
    circle = []
    for k in range(9):
        phase = 2 * math.pi * k / 8
        tm_flex, tm_abd = 22 + 20 * math.cos(phase), 35 + 25 * math.sin(phase)
        circle.append(thumb_pose(tm_flex, tm_abd, 25 + 20 * math.sin(phase / 2),
                                 30 + 25 * math.sin(phase)))  # fmt: skip
    cupped = _with(flat, pinky_cmc=20, ring_cmc=12, index_cmc=4, thumb_tm_flex=25,
                   thumb_tm_abd=40, thumb_mcp=15)  # fmt: skip
    return (
        Segment("curl-radial", "side_radial", "flexion",
                (flexion_pose(0, 0), flexion_pose(5, 95), flexion_pose(0, 0),
                 flexion_pose(90, 5), flexion_pose(0, 0)), 8.0,
                "hook all four fingers slowly (middle joints only) and open them; then bend "
                "only the knuckles (a table top) and straighten"),
        Segment("curl-ulnar", "side_ulnar", "flexion",
                (flexion_pose(0, 0), flexion_pose(5, 95), flexion_pose(0, 0),
                 flexion_pose(45, 55), flexion_pose(90, 100), flexion_pose(0, 0)), 8.0,
                "little finger to the camera: hook the fingers (middle joints only), open, then "
                "curl slowly into a fist and open"),
        Segment("spread", "back", "abduction",
                (spread_pose(1.0, 0), spread_pose(-0.6, 0), spread_pose(1.0, 20),
                 spread_pose(-0.6, 20), spread_pose(1.0, 40), spread_pose(-0.6, 40),
                 spread_pose(0.0, 0)), 8.0,
                "back of the hand to the camera: spread the fingers and close them, three "
                "times, bending the knuckles a little more each time"),
        Segment("thumb-spread", "back", "thumb",
                (thumb_pose(0, 10, 10, 10), thumb_pose(0, 55, 10, 10), thumb_pose(25, 55, 10, 10),
                 thumb_pose(25, 10, 10, 10), thumb_pose(45, 10, 10, 10), thumb_pose(45, 55, 10, 10),
                 thumb_pose(0, 30, 10, 10)), 6.0,
                "back of the hand to the camera: swing the thumb out and in, straight, then "
                "bent toward the palm, then bent further"),
        Segment("thumb-circle", "thumb", "thumb", tuple(circle), 7.0,
                "thumb to the camera: draw a slow circle with the thumb tip, bending it"),
        Segment("thumb-opposition", "thumb_bent", "thumb",
                (thumb_pose(0, 10, 0, 0), thumb_pose(45, 50, 50, 60), thumb_pose(15, 60, 15, 10),
                 thumb_pose(40, 30, 45, 70), thumb_pose(0, 10, 0, 0)), 6.0,
                "touch the thumb tip to the little finger's base, open wide, bend it in, open"),
        Segment("palm-cup", "back", "arch", (flat, cupped, flat, cupped, flat), 4.0,
                "back of the hand to the camera: cup the palm (little finger toward the thumb) "
                "and flatten it, twice"),
        Segment("wrist-pitch", "side_wrist", "wrist",
                (_with(flat, wrist_pitch=-60), _with(flat, wrist_pitch=50)), 2.0,
                "thumb side and forearm to the camera, hand flat: bend the wrist back, then "
                "all the way down"),
        Segment("wrist-yaw", "back_wrist", "wrist",
                (_with(flat, wrist_yaw=-20), _with(flat, wrist_yaw=30)), 2.0,
                "back of the hand and the forearm to the camera: swing the hand toward the "
                "little finger, then toward the thumb"),
    )  # fmt: skip


#: The re-don's time budget, seconds of motion.
REDO_BUDGET_S = 10.0


def redo_script() -> tuple[Segment, ...]:
    """The quick re-don as guided motion (about 8 s): the little-finger side bending the
    fingers a little (flexion of all four), then the back spreading them (abduction and the
    thumb's TM abduction). Only the offsets are refitted, so a small range is enough."""
    return (
        Segment("redo-side", "side_ulnar", "flexion",
                (flexion_pose(0, 0), flexion_pose(35, 45), flexion_pose(0, 0)), 4.0,
                "re-don: little finger to the camera, bend the fingers a little and open"),
        Segment("redo-back", "back", "abduction",
                (spread_pose(0.8, 0), spread_pose(-0.5, 0), spread_pose(0.8, 0)), 4.0,
                "re-don: back of the hand to the camera, spread the fingers, close, spread"),
    )  # fmt: skip


def motion_of(name: str) -> str:
    """The script's segment a segment named ``name`` is, or was cut from: a part played again
    is named ``<motion>#again``, ``<motion>#again-2``, … (:meth:`Segment.part`)."""
    return name.split("#")[0]


def script_duration_s(script: Sequence[Segment]) -> float:
    """Seconds of motion in ``script``."""
    return float(sum(s.duration_s for s in script))


def budget_for(script: Sequence[Segment]) -> float:
    """The user's time budget of ``script`` (s): :data:`BUDGET_S` for the default script; a
    shorter one (its first segments, ``--segments``) keeps the same share of its time for the
    parts played again."""
    return min(BUDGET_S, script_duration_s(script) * BUDGET_S / script_duration_s(default_script()))
