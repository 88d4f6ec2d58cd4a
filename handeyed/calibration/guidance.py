"""Active guidance of a video calibration: once the script has been played, what the fit is
still unsure of, and which parts of the motion to play again in the time left.

When the last segment of the script has been played, the session so far is fitted as it will be
at the end and each joint's map has a posterior uncertainty (:mod:`handeyed.calibration.
uncertainty`). The time left in the budget then goes, part by part, to what lowers that
uncertainty most per second of the user's time: a *part* is a run of moves of a played segment
(keyframe to keyframe), played again :data:`REPEAT_PACE` times as slowly, and its worth is the
drop in the posterior variance of every joint its labels of the first take would bring again.
After each pick the posteriors count it as played (the next pick sees what is still unsure),
until no part fits the time left or the best is worth less than :data:`MIN_DROP_DEG2_PER_S`.
Each part is told why ("the ring finger's knuckle is still uncertain (±0.7°)"): the
joint it sharpens most.

So a repeat is not the segment again from its start: it is the moves that label what the fit
lacks (the hook of a curl for a PIP, the little-finger-side fist for the palm arch), at whatever
point of the script they were, and a joint the later segments label well is not asked for again.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from handeyed.calibration.motion import BUDGET_S, REDO_BUDGET_S, Segment, redo_script
from handeyed.hand import JOINT_BY_NAME, JOINT_INDEX

if TYPE_CHECKING:
    from handeyed.calibration.uncertainty import Uncertainty

#: A part shorter than this is not worth turning the hand back for (s, lead-in included).
MIN_REPEAT_S = 2.5
#: A part is played this many times as slowly as the first time (the user knows the motion now
#: and follows it closer; more frames per degree).
REPEAT_PACE = 1.25
#: A part whose labels would lower the joints' summed squared posterior sd by less than this
#: per second of the user's time is not worth playing (degrees² / s: one joint at ±1° going
#: to ±0.99° in a second).
MIN_DROP_DEG2_PER_S = 0.02
#: A joint hidden in at least this share of the frames whose view measures it is said so.
HIDDEN_SHARE = 0.3


@dataclass(frozen=True)
class JointCoverage:
    """A joint's labels so far: ``count``, the range they span (``low_deg``..``high_deg``),
    and in frames of views that measure it, how many did not label it (``hidden``) of
    ``seen``."""

    count: int
    low_deg: float
    high_deg: float
    hidden: int
    seen: int

    @property
    def range_deg(self) -> float:
        return self.high_deg - self.low_deg if self.count else 0.0

    def to_json(self) -> dict[str, Any]:
        return {"count": self.count, "range_deg": round(self.range_deg, 1),
                "low_deg": round(self.low_deg, 1), "high_deg": round(self.high_deg, 1)}  # fmt: skip


def coverage(frames: Sequence[Any]) -> dict[str, JointCoverage]:
    """Per joint, what ``frames`` (:class:`~handeyed.calibration.video.FrameLabel`) labelled."""
    from handeyed.vision.views import get_view

    values: dict[str, list[float]] = {}
    hidden: dict[str, int] = {}
    seen: dict[str, int] = {}
    for f in frames:
        for joint in get_view(f.view).measures:
            seen[joint] = seen.get(joint, 0) + 1
            if joint in f.angles:
                values.setdefault(joint, []).append(float(np.degrees(f.angles[joint])))
            else:
                hidden[joint] = hidden.get(joint, 0) + 1
    out = {}
    for joint in sorted(set(seen) | set(values)):
        v = values.get(joint, [])
        lo, hi = (float(np.percentile(v, 2)), float(np.percentile(v, 98))) if v else (0.0, 0.0)
        out[joint] = JointCoverage(len(v), lo, hi, hidden.get(joint, 0), seen.get(joint, 0))
    return out


def _what(joint: str) -> str:
    """``joint`` as a person says it: "the little finger's knuckle"."""
    j = JOINT_BY_NAME[joint]
    kind = {"mcp": "knuckle", "pip": "middle joint", "dip": "end joint", "abd": "spread",
            "tm_flex": "base", "tm_abd": "base", "ip": "end joint", "cmc": "palm arch"}  # fmt: skip
    part = kind.get(joint.removeprefix(f"{j.finger}_"), joint)
    said = {"thumb": "thumb", "pinky": "little finger"}.get(j.finger, f"{j.finger} finger")
    return f"the {said}'s {part}"


def why_again(joint: str, sd_deg: float, cov: JointCoverage | None) -> str:
    """The prompt's reason for a part played again: the joint it sharpens most, its
    uncertainty, and that it was hidden when it mostly was."""
    why = f"{_what(joint)} is still uncertain (±{sd_deg:.1f}°)"
    if cov is not None and cov.seen and cov.hidden >= HIDDEN_SHARE * cov.seen:
        why += f": hidden in {100.0 * cov.hidden / cov.seen:.0f} % of the frames"
    return why


def sensed_joints(glove_model: str) -> frozenset[str]:
    """The joints a glove model has sensors for (the paper's map's sensors)."""
    from handeyed.gloves import GLOVE_MODELS
    from handeyed.hand import JOINT_NAMES, paper_sensors

    model = GLOVE_MODELS[glove_model]
    return frozenset(j for j in JOINT_NAMES if paper_sensors(j, model))


@dataclass(frozen=True)
class _Pick:
    """A part worth playing again: moves ``first``.. of ``played[segment]``, ``moves`` of them,
    ``duration_s`` long, lowering the squared sds by ``drop`` (per joint, degrees²)."""

    segment: int
    first: int
    moves: int
    duration_s: float
    drop: dict[str, float]
    rate: float


@dataclass
class Plan:
    """The segments still to play, in order, and what was played (see the module docstring).

    ``budget_s`` bounds the user's time of the whole session; :meth:`after` is told each
    segment's frames and, once the script has been played, asks ``judge`` for the fit's
    :class:`~handeyed.calibration.uncertainty.Uncertainty` (None: no judge, no parts played
    again) and queues the parts worth playing again. ``clock`` (seconds, monotonic) times the
    judge, whose time is the user's too (None: not counted, as on a virtual clock where
    computing takes no time). ``sensed`` names the joints the glove has sensors for
    (:func:`sensed_joints`; None: all): only their uncertainty counts (an 18-sensor glove's
    DIPs follow their PIPs by a ratio).
    """

    script: tuple[Segment, ...]
    budget_s: float = BUDGET_S
    queue: list[Segment] = field(default_factory=list)
    played: list[Segment] = field(default_factory=list)
    frames: list[Any] = field(default_factory=list)
    elapsed: list[float] = field(default_factory=list)
    sensed: frozenset[str] | None = None
    judge: Callable[[], Uncertainty | None] | None = None
    clock: Callable[[], float] | None = None
    #: the judge's time (s) and, once judged, each joint's uncertainty then (degrees)
    judging_s: float = 0.0
    sd_deg: dict[str, float] | None = None

    def __post_init__(self) -> None:
        if not self.queue and not self.played:
            self.queue = list(self.script)

    @property
    def used_s(self) -> float:
        """The user's time so far: each played segment's elapsed time (its duration, or what
        :meth:`after` was told it took, with the camera's tail and storing), and the judge's."""
        return float(sum(self.elapsed)) + self.judging_s

    def next(self) -> Segment | None:
        """The segment to play next, or None when the session is done."""
        return self.queue[0] if self.queue else None

    def after(self, segment: Segment, frames: Sequence[Any],
              elapsed_s: float | None = None) -> Segment | None:  # fmt: skip
        """``segment`` was played and gave ``frames`` (taking ``elapsed_s``, default its
        duration); returns the part played again that this puts next (its ``why`` says the
        reason), or None."""
        if self.queue and self.queue[0] is segment:
            self.queue.pop(0)
        self.played.append(segment)
        self.elapsed.append(segment.duration_s if elapsed_s is None else float(elapsed_s))
        self.frames.extend(frames)
        if self.queue or self.judge is None or self.sd_deg is not None:
            return None
        if self.budget_s - self.used_s - self._overhead_s() < MIN_REPEAT_S:
            return None  # no part could fit: the session ends with the script
        began = self.clock() if self.clock else 0.0
        uncertainty = self.judge()
        sd = {} if uncertainty is None else uncertainty.sd_deg()
        parts = [] if uncertainty is None else self._parts(uncertainty, began)
        self.judging_s += (self.clock() - began) if self.clock else 0.0
        self.sd_deg = {j: round(v, 3) for j, v in sd.items()}
        self.queue.extend(parts)
        return self.next()

    def _overhead_s(self) -> float:
        """What each played segment took beyond its motion, on average (the camera's tail,
        storing): every part to come will take it too."""
        return max(0.0, (float(sum(self.elapsed)) - sum(s.duration_s for s in self.played))
                   / max(len(self.played), 1))  # fmt: skip

    def _parts(self, uncertainty: Uncertainty, began: float) -> list[Segment]:
        """The parts to play again, best first, within the time left (module docstring); the
        judge's time since ``began`` (by :attr:`clock`) is the user's too."""
        overhead = self._overhead_s()
        spare = self.budget_s - self.used_s - ((self.clock() - began) if self.clock else 0.0)
        script = {s.name: s for s in self.script}
        cov = coverage(self.frames)
        parts: list[Segment] = []
        while (pick := self._best(uncertainty, spare - overhead, overhead, script)) is not None:
            played = uncertainty.played[pick.segment]
            joint = max(pick.drop, key=lambda j: pick.drop[j])
            why = why_again(joint, uncertainty.sd_deg()[joint], cov.get(joint))
            part = script[played.name].part(pick.first, pick.moves, why, pace=REPEAT_PACE)
            taken = sum(p.motion == played.name for p in parts)
            if taken:  # a second part of the same segment: its own name (its animation differs)
                part = dataclasses.replace(part, name=f"{part.name}-{taken + 1}")
            parts.append(part)
            uncertainty.take(pick.segment, pick.first, pick.moves, REPEAT_PACE)
            spare -= pick.duration_s + overhead
        return parts

    def _best(self, uncertainty: Uncertainty, room_s: float, overhead_s: float,
              script: dict[str, Segment]) -> _Pick | None:  # fmt: skip
        """The part worth most per second that fits in ``room_s``, or None."""
        best = None
        for i, played in enumerate(uncertainty.played):
            seg = played.segment
            if seg.name not in script:
                continue  # only the script's own segments are played again
            for first in range(seg.moves):
                for moves in range(1, seg.moves - first + 1):
                    duration = seg.part_s(moves, REPEAT_PACE)
                    if duration > room_s:
                        break
                    if duration < MIN_REPEAT_S:
                        continue
                    drop = {j: d for j, d in uncertainty.drop(i, first, moves, REPEAT_PACE).items()
                            if d > 0 and (self.sensed is None or j in self.sensed)}  # fmt: skip
                    rate = sum(drop.values()) / (duration + overhead_s)
                    if drop and rate >= MIN_DROP_DEG2_PER_S and (best is None or rate > best.rate):
                        best = _Pick(i, first, moves, duration, drop, rate)
        return best

    def labels_json(self) -> dict[str, dict[str, Any]]:
        """Per joint: label count and range covered (degrees), for every joint labelled."""
        return {j: c.to_json() for j, c in coverage(self.frames).items()
                if j in JOINT_INDEX}  # fmt: skip


def redo_plan(glove_model: str) -> Plan:
    """The video re-don's plan for a ``glove_model`` glove: the segments of
    :func:`~handeyed.calibration.motion.redo_script` within
    :data:`~handeyed.calibration.motion.REDO_BUDGET_S` (``handeyed evaluate`` and the daemon's
    ``calibrate/redo`` both play it)."""
    return Plan(redo_script(), budget_s=REDO_BUDGET_S, sensed=sensed_joints(glove_model))
