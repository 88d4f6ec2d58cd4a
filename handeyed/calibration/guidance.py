"""Active guidance of a video calibration: after each segment, what is still uncertain, and
what to play next.

A joint is *covered* when the frames have labelled it at least :data:`MIN_LABELS` times over at
least :data:`MIN_RANGE_FRACTION` of the range the script's segments sweep it (a map fitted on
a narrow range extrapolates). After each segment, the joints that segment was meant to label
(those its view measures and its trajectory moves) and that are not covered get that segment
again, told why ("spread the fingers again: the ring finger was hidden in 70 % of the frames"),
as long as the rest of the script still fits in the time budget; a repeat is shortened to what
is left, and a segment is repeated at most :data:`MAX_REPEATS` times.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from handeyed.calibration.motion import BUDGET_S, REDO_BUDGET_S, Segment, redo_script
from handeyed.hand import JOINT_BY_NAME, JOINT_INDEX

#: Labels a joint needs, at least, to count as covered.
MIN_LABELS = 40
#: And the fraction of the range the script sweeps it that its labels must span.
MIN_RANGE_FRACTION = 0.6
#: A segment shorter than this is not worth playing again (s).
MIN_REPEAT_S = 2.5
#: Repeats of one segment, at most.
MAX_REPEATS = 1
#: A repeat plays at most this fraction of its segment (the part that is missing is usually a
#: few of its moves; the budget is shared by every segment that may need one).
REPEAT_FRACTION = 0.6
#: A joint moved less than this by a segment is not what the segment is for (degrees).
MOVES_DEG = 10.0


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


def _meant_for(segment: Segment) -> list[str]:
    from handeyed.vision.views import get_view

    moved = segment.range_deg()
    return [j for j in get_view(segment.view).measures if moved.get(j, 0.0) >= MOVES_DEG]


def _what(joint: str) -> str:
    j = JOINT_BY_NAME[joint]
    kind = {"mcp": "knuckle", "pip": "middle joint", "dip": "end joint", "abd": "spread",
            "tm_flex": "base", "tm_abd": "base", "ip": "end joint", "cmc": "palm"}  # fmt: skip
    part = kind.get(joint.removeprefix(f"{j.finger}_"), joint)
    return f"the {j.finger}{' finger' if j.finger != 'thumb' else ''}'s {part}"


def why_again(segment: Segment, lacking: dict[str, JointCoverage], swept: dict[str, float]) -> str:
    """The prompt's reason for playing ``segment`` again: the worst-covered joint, said as a
    person understands it (hidden, or only part of its range seen)."""
    joint, cov = min(lacking.items(), key=lambda kv: (kv[1].count, kv[1].range_deg))
    finger = JOINT_BY_NAME[joint].finger
    who = f"the {finger}{' finger' if finger != 'thumb' else ''}"
    if cov.count < MIN_LABELS:
        share = 100.0 * cov.hidden / max(cov.seen, 1)
        return f"{who} was hidden in {share:.0f} % of the frames ({cov.count} labels of {joint})"
    return (f"{_what(joint)} was only seen between {cov.low_deg:.0f}° and {cov.high_deg:.0f}° "
            f"of the {swept.get(joint, 0.0):.0f}° it should sweep")  # fmt: skip


def sensed_joints(glove_model: str) -> frozenset[str]:
    """The joints a glove model has sensors for (the paper's map's sensors)."""
    from handeyed.gloves import GLOVE_MODELS
    from handeyed.hand import JOINT_NAMES, paper_sensors

    model = GLOVE_MODELS[glove_model]
    return frozenset(j for j in JOINT_NAMES if paper_sensors(j, model))


@dataclass
class Plan:
    """The segments still to play, in order, and what was played (see the module docstring).

    ``budget_s`` bounds the motion time of the whole session; :meth:`after` is told each
    segment's frames and may put a repeat at the front. ``sensed`` names the joints the glove
    has sensors for (:func:`sensed_joints`; None: all): only they are worth a repeat (an
    18-sensor glove's DIPs follow their PIPs by a ratio).
    """

    script: tuple[Segment, ...]
    budget_s: float = BUDGET_S
    queue: list[Segment] = field(default_factory=list)
    played: list[Segment] = field(default_factory=list)
    frames: list[Any] = field(default_factory=list)
    repeats: dict[str, int] = field(default_factory=dict)
    elapsed: list[float] = field(default_factory=list)
    sensed: frozenset[str] | None = None

    def __post_init__(self) -> None:
        if not self.queue and not self.played:
            self.queue = list(self.script)

    @property
    def used_s(self) -> float:
        """The user's time so far: each played segment's elapsed time (its duration, or what
        :meth:`after` was told it took, with the camera's tail and storing)."""
        return float(sum(self.elapsed))

    def next(self) -> Segment | None:
        """The segment to play next, or None when the session is done."""
        return self.queue[0] if self.queue else None

    def swept(self) -> dict[str, float]:
        """The range (degrees) the script's segments sweep each joint (the most any does)."""
        out: dict[str, float] = {}
        for s in self.script:
            for j, r in s.range_deg().items():
                out[j] = max(out.get(j, 0.0), r)
        return out

    def lacking(self, joints: Sequence[str]) -> dict[str, JointCoverage]:
        """Those of ``joints`` not covered yet, with their coverage."""
        cov = coverage(self.frames)
        swept = self.swept()
        empty = JointCoverage(0, 0.0, 0.0, 0, 0)
        out = {}
        for j in joints:
            c = cov.get(j, empty)
            if c.count < MIN_LABELS or c.range_deg < MIN_RANGE_FRACTION * swept.get(j, 0.0):
                out[j] = c
        return out

    def after(self, segment: Segment, frames: Sequence[Any],
              elapsed_s: float | None = None) -> Segment | None:  # fmt: skip
        """``segment`` was played and gave ``frames`` (taking ``elapsed_s``, default its
        duration); returns the repeat this puts next (its ``why`` says the reason), or None."""
        if self.queue and self.queue[0] is segment:
            self.queue.pop(0)
        self.played.append(segment)
        self.elapsed.append(segment.duration_s if elapsed_s is None else float(elapsed_s))
        self.frames.extend(frames)
        base = segment.name.split("#")[0]
        if self.repeats.get(base, 0) >= MAX_REPEATS:
            return None
        meant = [j for j in _meant_for(segment) if self.sensed is None or j in self.sensed]
        lacking = self.lacking(meant)
        if not lacking:
            return None
        # every segment still to play, and the repeat, will take what each took beyond its
        # motion so far (the camera's tail, storing): reserved, so the session ends in budget
        overhead = max(0.0, (self.used_s - sum(s.duration_s for s in self.played))
                       / len(self.played))  # fmt: skip
        spare = (self.budget_s - self.used_s - sum(s.duration_s for s in self.queue)
                 - overhead * (len(self.queue) + 1))  # fmt: skip
        if spare < MIN_REPEAT_S:
            return None
        original = next((s for s in self.script if s.name == base), segment)
        longest = min(spare, REPEAT_FRACTION * original.duration_s)
        again = original.repeated(why_again(original, lacking, self.swept()), duration_s=longest)
        if again.duration_s < MIN_REPEAT_S:
            return None
        self.repeats[base] = self.repeats.get(base, 0) + 1
        self.queue.insert(0, again)
        return again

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
