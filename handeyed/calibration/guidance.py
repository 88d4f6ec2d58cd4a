"""Active guidance of a video calibration: after each segment, what is still uncertain, and
what to play next.

A joint is *covered* when the frames have labelled it at least :data:`MIN_LABELS` times over at
least :data:`MIN_RANGE_FRACTION` of the range the script's segments sweep it (a map fitted on
a narrow range extrapolates). After each segment, the joints that segment was meant to label
(those its view measures and its trajectory moves) and that are not covered get something
played again, told why, as long as the rest of the script still fits in the time budget; a
repeat is at most :data:`REPEAT_FRACTION` of its segment and what is left, and a segment is
repeated at most :data:`MAX_REPEATS` times. What is played depends on why the joint is not
covered:

* its labels span the range but are too few: the segment again from its start ("spread the
  fingers again: the ring finger was hidden in 70 % of the frames");
* its labels stop short of the range (a *missing range*, :class:`Missing`, beyond where they
  stop): each frame's prompt (the animation at its stamp) says whether the segment *reached*
  that range (:data:`REACHED_FRAMES` frames with the hand in view), and its labels whether the
  view labelled the joint there. A view that reached it but labelled it in fewer than
  :data:`LABELLED_FRACTION` of those frames cannot label it there (the joint is hidden past
  some angle): that segment is not played again for it. Then, in order:

  - a segment still to come sweeps the range in a view that measures the joint: nothing now;
  - the segment's own view can label it (its frames there were few: fast, dropped, hidden by
    chance): only the moves that sweep the range (:meth:`Segment.sweeps`, :meth:`Segment.part`),
    up to :data:`SLOWER` × slower as the budget allows ("... few frames got past 29°: only
    those 2 moves again, more slowly");
  - another segment, played before, whose view labels it: the part of that one that sweeps
    the range ("bend the little finger's end joint again, seen from the thumb side: from the
    little finger's side it was hidden past 37°");
  - no view labels it: nothing is played; the plan keeps it in :attr:`Plan.unlabelled`
    (:class:`Unlabelled`) and the fit report and the calibrate command say so ("pinky_dip:
    labels up to 37° of 67°; no view labels it further; ..."), and the seconds stay for the
    next uncertain joint.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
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
#: Labels that stop this far short of the script's sweep leave a *missing range* (degrees)...
MISSING_DEG = 10.0
#: ... or this fraction of the sweep short, if less (the ring finger's palm arch moves 12°).
MISSING_FRACTION = 0.25
#: Frames with the hand in view whose prompt put a joint in its missing range, at least, for a
#: segment to have *reached* that range (a third of a second at 30 frames a second).
REACHED_FRAMES = 8
#: A segment that reached a missing range but labelled the joint in fewer than this fraction of
#: those frames cannot label it there from its view (the joint is hidden past some angle).
LABELLED_FRACTION = 0.2
#: A repeat of the part that sweeps a missing range plays its moves up to this much slower
#: than the segment did, when the budget allows.
SLOWER = 1.5
#: A frame skipped for one of these did not see the hand.
_UNSEEN = ("no_hand", "vision_error")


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


def _base(segment: Segment) -> str:
    return segment.name.split("#")[0]


def _finger(joint: str) -> str:
    finger = JOINT_BY_NAME[joint].finger
    return {"thumb": "the thumb", "pinky": "the little finger"}.get(finger, f"the {finger} finger")


def _what(joint: str) -> str:
    j = JOINT_BY_NAME[joint]
    kind = {"mcp": "knuckle", "pip": "middle joint", "dip": "end joint", "abd": "spread",
            "tm_flex": "base", "tm_abd": "base", "ip": "end joint", "cmc": "palm"}  # fmt: skip
    return f"{_finger(joint)}'s {kind.get(joint.removeprefix(f'{j.finger}_'), joint)}"


def _seen_from(view: str) -> str:
    from handeyed.vision.views import get_view

    return get_view(view).seen_from or f"in the {view} view"


def why_again(segment: Segment, lacking: dict[str, JointCoverage], swept: dict[str, float]) -> str:
    """The prompt's reason for playing ``segment`` again: the worst-covered joint, said as a
    person understands it (hidden, or only part of its range seen)."""
    joint, cov = min(lacking.items(), key=lambda kv: (kv[1].count, kv[1].range_deg))
    if cov.count < MIN_LABELS:
        share = 100.0 * cov.hidden / max(cov.seen, 1)
        return (f"{_finger(joint)} was hidden in {share:.0f} % of the frames "
                f"({cov.count} labels of {joint})")  # fmt: skip
    return (f"{_what(joint)} was only seen between {cov.low_deg:.0f}° and {cov.high_deg:.0f}° "
            f"of the {swept.get(joint, 0.0):.0f}° it should sweep")  # fmt: skip


@dataclass(frozen=True)
class Missing:
    """The part of ``joint``'s range its labels have not spanned: ``low_deg``..``high_deg`` of
    what the script sweeps it over, beyond where the labels stop (``edge_deg``: the labels'
    high end when the range is above them, their low end when below)."""

    joint: str
    low_deg: float
    high_deg: float
    edge_deg: float

    @property
    def above(self) -> bool:
        return self.low_deg >= self.edge_deg

    def beyond(self) -> str:
        """Where the range lies, in words: "past 37°" or "below 12°"."""
        return f"{'past' if self.above else 'below'} {self.edge_deg:.0f}°"


@dataclass(frozen=True)
class Unlabelled:
    """A joint no view of the script labels over part of its range (``missing``): its labels
    span ``low_deg``..``high_deg`` of the script's ``swept_low_deg``..``swept_high_deg``."""

    missing: Missing
    low_deg: float
    high_deg: float
    swept_low_deg: float
    swept_high_deg: float

    def line(self) -> str:
        """The fit report's and the calibrate command's sentence for it."""
        m = self.missing
        if m.above:
            labels = f"labels up to {self.high_deg:.0f}° of {self.swept_high_deg:.0f}°"
        else:
            labels = f"labels down to {self.low_deg:.0f}° of {self.swept_low_deg:.0f}°"
        return (f"{m.joint}: {labels}; no view labels it further; {m.beyond()} its map is "
                f"extrapolated from the labels and the population prior")  # fmt: skip

    def to_json(self) -> dict[str, Any]:
        return {"joint": self.missing.joint,
                "labelled_deg": [round(self.low_deg, 1), round(self.high_deg, 1)],
                "swept_deg": [round(self.swept_low_deg, 1), round(self.swept_high_deg, 1)],
                "missing_deg": [round(self.missing.low_deg, 1), round(self.missing.high_deg, 1)],
                "text": self.line()}  # fmt: skip


@dataclass(frozen=True)
class Take:
    """A played ``segment``: when it started (``start_ns``, on its frames' clock) and its
    ``frames`` (:class:`~handeyed.calibration.video.FrameLabel`)."""

    segment: Segment
    start_ns: int
    frames: tuple[Any, ...]

    def reach(self, missing: Missing) -> tuple[int, int]:
        """How many frames saw the hand while the prompt (the animation the vision was given,
        :func:`~handeyed.calibration.video.prompt_for`) put the joint in ``missing``, and
        how many of those labelled it."""
        from handeyed.calibration.video import prompt_for
        from handeyed.vision.views import get_view

        if missing.joint not in get_view(self.segment.view).measures:
            return 0, 0
        prompt = prompt_for(self.segment, self.start_ns)
        i = JOINT_INDEX[missing.joint]
        reached = labelled = 0
        for f in self.frames:
            if f.skipped in _UNSEEN:
                continue
            if missing.low_deg <= float(np.degrees(prompt(f.t_ns)[i])) <= missing.high_deg:
                reached += 1
                labelled += missing.joint in f.angles
        return reached, labelled


@dataclass(frozen=True)
class _Choice:
    """What to do for one joint that is not covered: play ``source``'s keyframes ``first`` to
    ``last`` again (``kind``: ``hidden``, too few labels: from the start; ``few``, the frames
    that reached the missing range were few: that part; ``elsewhere``, the segment's view
    cannot label it but ``source``'s can), wait for a segment still to come (``later``), or
    nothing (``none``: no view labels it; ``spent``: what could label it was repeated)."""

    kind: str
    joint: str
    source: Segment | None = None
    first: int = 0
    last: int = 0
    missing: Missing | None = None
    hidden_in: str = ""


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
    18-sensor glove's DIPs follow their PIPs by a ratio). ``unlabelled`` holds, per joint, the
    range no view of the script labels (:class:`Unlabelled`): not repeated, reported.
    """

    script: tuple[Segment, ...]
    budget_s: float = BUDGET_S
    queue: list[Segment] = field(default_factory=list)
    played: list[Segment] = field(default_factory=list)
    frames: list[Any] = field(default_factory=list)
    repeats: dict[str, int] = field(default_factory=dict)
    elapsed: list[float] = field(default_factory=list)
    sensed: frozenset[str] | None = None
    takes: list[Take] = field(default_factory=list)
    unlabelled: dict[str, Unlabelled] = field(default_factory=dict)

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

    def extent(self, joint: str) -> tuple[float, float] | None:
        """The lowest and highest angle (degrees) the script's segments whose view measures
        ``joint`` take it to, or None when none does."""
        from handeyed.vision.views import get_view

        k = [np.degrees(np.asarray(s.keyframes)[:, JOINT_INDEX[joint]]) for s in self.script
             if joint in get_view(s.view).measures]  # fmt: skip
        if not k:
            return None
        return float(min(a.min() for a in k)), float(max(a.max() for a in k))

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

    def missing(self, joint: str, cov: JointCoverage) -> list[Missing]:
        """The parts of what the script sweeps ``joint`` over that its labels (``cov``) do
        not span, by at least :data:`MISSING_DEG` (:data:`MISSING_FRACTION` of the sweep,
        if less); none for a joint without labels."""
        extent = self.extent(joint)
        if extent is None or not cov.count:
            return []
        lo, hi = extent
        gap = min(MISSING_DEG, MISSING_FRACTION * (hi - lo))
        out = []
        if hi - cov.high_deg >= gap:
            out.append(Missing(joint, cov.high_deg, hi, cov.high_deg))
        if cov.low_deg - lo >= gap:
            out.append(Missing(joint, lo, cov.low_deg, cov.low_deg))
        return out

    def _reached_unlabelled(self, segment: Segment, missing: Missing) -> bool | None:
        """Whether the takes of ``segment`` (and its repeats) reached ``missing`` and did not
        label it there; None when it has not been played."""
        takes = [t for t in self.takes if _base(t.segment) == segment.name]
        if not takes:
            return None
        reached = labelled = 0
        for t in takes:
            r, n = t.reach(missing)
            reached, labelled = reached + r, labelled + n
        return reached >= REACHED_FRAMES and labelled < LABELLED_FRACTION * reached

    @staticmethod
    def _sweep(segment: Segment, gap: Missing) -> tuple[int, int] | None:
        return segment.sweeps(gap.joint, gap.low_deg, gap.high_deg, upward=gap.above)

    def _choose(self, segment: Segment, joint: str, cov: JointCoverage) -> _Choice:
        """What to do for ``joint``, not covered after ``segment`` played (see the module
        docstring). The segments that may label its missing range are those meant for it (so
        one still to come will look at it again) whose moves sweep the range."""
        original = next((s for s in self.script if s.name == _base(segment)), segment)
        gaps = self.missing(joint, cov)
        if not gaps:  # labels over the range, but too few of them: all of it again
            return _Choice("hidden", joint, original, 0, len(original.keyframes) - 1)
        gap = max(gaps, key=lambda m: m.high_deg - m.low_deg)
        others = [s for s in self.script if s is not original]
        candidates = [s for s in (original, *others)
                      if joint in _meant_for(s) and self._sweep(s, gap) is not None]  # fmt: skip
        played = {s.name: self._reached_unlabelled(s, gap) for s in candidates}
        if any(unlabelled is None for unlabelled in played.values()):
            return _Choice("later", joint, missing=gap)  # a segment still to come sweeps it
        # the segment itself (its frames there were few), else one played before whose view
        # labels it
        cannot = sorted((s for s in candidates if played[s.name]), key=lambda s: s is not original)
        hidden_in = _seen_from(cannot[0].view) if cannot else ""
        spent = False
        for s in sorted(candidates, key=lambda s: s is not original):
            if played[s.name]:
                continue
            if self.repeats.get(s.name, 0) >= MAX_REPEATS:
                spent = True
                continue
            window = self._sweep(s, gap)
            assert window is not None
            kind = "elsewhere" if s is not original and cannot else "few"
            return _Choice(kind, joint, s, *window, missing=gap, hidden_in=hidden_in)
        return _Choice("spent" if spent or not cannot else "none", joint, missing=gap)

    def _note(self, joint: str, cov: JointCoverage, missing: Missing) -> None:
        extent = self.extent(joint)
        assert extent is not None
        self.unlabelled[joint] = Unlabelled(missing, cov.low_deg, cov.high_deg, *extent)

    def notes(self) -> list[str]:
        """The sentences for the joints no view labels over part of their range (in joint
        order), for the fit report and the calibrate command."""
        return [self.unlabelled[j].line() for j in sorted(self.unlabelled)]

    def after(self, segment: Segment, frames: Sequence[Any], elapsed_s: float | None = None,
              start_ns: int | None = None) -> Segment | None:  # fmt: skip
        """``segment`` was played and gave ``frames`` (taking ``elapsed_s``, default its
        duration; started at ``start_ns`` on the frames' clock, default the first frame's
        stamp); returns the repeat this puts next (its ``why`` says the reason), or None.
        Joints no view labels further are kept in :attr:`unlabelled` instead."""
        if self.queue and self.queue[0] is segment:
            self.queue.pop(0)
        self.played.append(segment)
        self.elapsed.append(segment.duration_s if elapsed_s is None else float(elapsed_s))
        self.frames.extend(frames)
        if start_ns is None:
            start_ns = int(frames[0].t_ns) if frames else 0
        self.takes.append(Take(segment, int(start_ns), tuple(frames)))
        meant = [j for j in _meant_for(segment) if self.sensed is None or j in self.sensed]
        lacking = self.lacking(meant)
        for j in set(self.unlabelled) - set(self.lacking(list(self.unlabelled))):
            del self.unlabelled[j]  # labelled since, after all
        choices = {j: self._choose(segment, j, c) for j, c in lacking.items()}
        for j, choice in choices.items():
            if choice.kind == "none" and choice.missing is not None:
                self._note(j, lacking[j], choice.missing)
        if self.repeats.get(_base(segment), 0) >= MAX_REPEATS:
            return None
        wanted = {j: c for j, c in choices.items() if c.source is not None}
        if not wanted:
            return None
        # every segment still to play, and the repeat, will take what each took beyond its
        # motion so far (the camera's tail, storing): reserved, so the session ends in budget
        overhead = max(0.0, (self.used_s - sum(s.duration_s for s in self.played))
                       / len(self.played))  # fmt: skip
        spare = (self.budget_s - self.used_s - sum(s.duration_s for s in self.queue)
                 - overhead * (len(self.queue) + 1))  # fmt: skip
        if spare < MIN_REPEAT_S:
            return None
        worst = min(wanted, key=lambda j: (lacking[j].count, lacking[j].range_deg))
        choice = wanted[worst]
        source = choice.source
        assert source is not None
        same = [c for c in wanted.values() if c.source is source and c.kind == choice.kind]
        first, last = min(c.first for c in same), max(c.last for c in same)
        longest = min(spare, REPEAT_FRACTION * source.duration_s)
        slower = 1.0 if choice.kind == "hidden" else SLOWER
        again = source.part(first, last, "", duration_s=longest, slower=slower)
        if again.duration_s < MIN_REPEAT_S:
            return None
        for_whom = {c.joint: lacking[c.joint] for c in same}
        again = replace(again, why=self._why(choice, for_whom, source, again))
        self.repeats[source.name] = self.repeats.get(source.name, 0) + 1
        self.queue.insert(0, again)
        return again

    def _why(self, choice: _Choice, lacking: dict[str, JointCoverage], source: Segment,
             again: Segment) -> str:  # fmt: skip
        """The prompt's reason for ``again``, which plays (part of) ``source`` for ``choice``
        (and the other joints in ``lacking``, the worst of them named for a whole repeat)."""
        if choice.kind == "hidden" or choice.missing is None:
            return why_again(source, lacking, self.swept())
        joint, gap = choice.joint, choice.missing
        if choice.kind == "elsewhere":
            verb = "spread" if joint.endswith("_abd") else "bend"
            return (f"{verb} {_what(joint)} again, seen {_seen_from(source.view)}: "
                    f"{choice.hidden_in} it was hidden {gap.beyond()}")  # fmt: skip
        moves = len(again.keyframes) - 1
        pace = (source.duration_s - source.lead_in_s) / (len(source.keyframes) - 1)
        slower = (again.duration_s - again.lead_in_s) / moves > pace * 1.01
        part = "only that move" if moves == 1 else f"only those {moves} moves"
        return (f"{why_again(source, {joint: lacking[joint]}, self.swept())}, and few frames "
                f"got {gap.beyond()}: {part} again{', more slowly' if slower else ''}")  # fmt: skip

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
