"""The guidance when a view cannot label part of a joint's range: not the same segment again,
but the part of a segment that sweeps what is missing, from a view that labels it, or a note.

The frames here are the prompt itself (the animation the vision is given, at each frame's
stamp) for the joints the view measures, at 30 frames a second, with a joint hidden past an
angle where a test says so: what the vision gives a hand that mirrors the animation exactly.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from handeyed.calibration.guidance import MIN_REPEAT_S, Plan
from handeyed.calibration.motion import Segment, default_script, script_duration_s
from handeyed.calibration.video import FrameLabel, prompt_for
from handeyed.hand import JOINT_INDEX
from handeyed.vision.views import get_view

FPS = 30.0
START_NS = 5_000_000_000

Hidden = Callable[[str, float], bool]


def _never(joint: str, deg: float) -> bool:
    return False


def _pinky_dip_past(edge_deg: float) -> Hidden:
    return lambda joint, deg: joint == "pinky_dip" and deg > edge_deg


def _take(segment: Segment, hidden: Hidden = _never, unseen: Hidden = _never,
          start_ns: int = START_NS) -> list[FrameLabel]:  # fmt: skip
    """A frame every 1/30 s of ``segment``: its prompt's angles of the joints its view measures,
    but those ``hidden`` at their prompted angle (degrees); a frame in which ``unseen`` holds
    for some joint saw no hand."""
    prompt = prompt_for(segment, start_ns)
    measures = get_view(segment.view).measures
    frames = []
    for k in range(int(segment.duration_s * FPS)):
        t_ns = start_ns + round(k * 1e9 / FPS)
        p = prompt(t_ns)
        deg = {j: float(np.degrees(p[JOINT_INDEX[j]])) for j in measures}
        if any(unseen(j, d) for j, d in deg.items()):
            frames.append(FrameLabel(t_ns, segment.view, {}, {}, "no_hand"))
            continue
        angles = {j: float(p[JOINT_INDEX[j]]) for j in measures if not hidden(j, deg[j])}
        frames.append(FrameLabel(t_ns, segment.view, angles, dict.fromkeys(angles, 1.0)))
    return frames


def _curls() -> tuple[tuple[Segment, ...], Segment, Segment]:
    script = default_script()
    by_name = {s.name: s for s in script}
    return script, by_name["curl-radial"], by_name["curl-ulnar"]


def _pinky_dip_max(segment: Segment) -> float:
    return float(np.degrees(np.asarray(segment.keyframes)[:, JOINT_INDEX["pinky_dip"]]).max())


def test_a_range_no_view_labels_is_reported_not_played_again():
    """The little finger's end joint is hidden past 37° from both sides (the fist's): playing
    either curl again cannot label it, so neither is repeated for it, and it is reported."""
    script, radial, ulnar = _curls()
    plan = Plan(script)
    assert plan.after(radial, _take(radial, _pinky_dip_past(37.0)), start_ns=START_NS) is None
    assert not plan.unlabelled  # the little finger's side is still to come: wait for it
    assert plan.after(ulnar, _take(ulnar, _pinky_dip_past(37.0)), start_ns=START_NS) is None
    assert plan.next() is script[2]  # the next uncertain joint's segment, no curl again
    note = plan.unlabelled["pinky_dip"]
    assert note.missing.above and 35.0 < note.high_deg <= 37.0 and note.swept_high_deg > 66.0
    assert plan.notes() == [note.line()]
    assert note.line().startswith(f"pinky_dip: labels up to {note.high_deg:.0f}° of 67°; "
                                  "no view labels it further;")  # fmt: skip
    assert note.to_json()["missing_deg"][1] > 66.0


def test_a_segment_whose_view_cannot_label_the_range_is_not_played_again_verbatim():
    """Before: the ulnar curl was played again from its start for the little finger's end
    joint its view had seen to 37° of 67°. The thumb side labels it (its frames there were
    lost: the hand left the picture): that curl's moves that bend it are played again,
    saying why."""
    script, radial, ulnar = _curls()
    plan = Plan(script)
    lost = _take(radial, unseen=lambda j, deg: j == "pinky_dip" and deg > 30.0)
    assert plan.after(radial, lost, start_ns=START_NS) is None  # the other side comes next
    again = plan.after(ulnar, _take(ulnar, _pinky_dip_past(37.0)), start_ns=START_NS)
    assert again is not None and plan.next() is again
    assert again.view == "side_radial" and again.name == "curl-radial#again"
    assert again.why.startswith("bend the little finger's end joint again, seen from the thumb "
                                "side: from the little finger's side it was hidden past 3")  # fmt: skip
    # the moves that bend it (the hook and back), not the whole curl
    assert len(again.keyframes) == 3 and _pinky_dip_max(again) >= 60.0
    assert all(np.array_equal(a, b) for a, b in zip(again.keyframes, radial.keyframes,
                                                    strict=False))  # fmt: skip
    assert not plan.unlabelled


def _lost_at_the_fist(ulnar: Segment) -> list[FrameLabel]:
    """The ulnar curl's frames, but those with the end joints past 30° lost (the hand left the
    picture at the hook and the fist)."""
    return _take(ulnar, unseen=lambda j, deg: j == "pinky_dip" and deg > 30.0)


def test_few_frames_in_the_range_replay_only_the_moves_that_sweep_it_more_slowly():
    """The ulnar view labels the end joint and the palm arch, but the frames that bent them
    furthest were lost: the part of the ulnar curl that bends them furthest (the fist and
    back, not the segment's start) is played again, more slowly as the budget allows."""
    script, radial, ulnar = _curls()
    plan = Plan(script)
    plan.after(radial, _take(radial, _pinky_dip_past(30.0)), start_ns=START_NS)
    again = plan.after(ulnar, _lost_at_the_fist(ulnar), start_ns=START_NS)
    assert again is not None and again.view == "side_ulnar" and again.name == "curl-ulnar#again"
    assert len(again.keyframes) == 3
    assert all(np.array_equal(a, b) for a, b in zip(again.keyframes, ulnar.keyframes[3:],
                                                    strict=True))  # fmt: skip
    assert _pinky_dip_max(again) == _pinky_dip_max(ulnar)  # the fist: the furthest it goes
    pace = (ulnar.duration_s - ulnar.lead_in_s) / (len(ulnar.keyframes) - 1)
    assert (again.duration_s - again.lead_in_s) / 2 > pace * 1.2
    assert "few frames got past" in again.why and "more slowly" in again.why, again.why
    # the repeat labelled them: nothing more, nothing reported
    assert plan.after(again, _take(again), start_ns=START_NS) is None
    assert not plan.unlabelled


def test_a_targeted_repeat_keeps_to_the_budget():
    script, radial, ulnar = _curls()
    # room for the rest of the script and a little more than a repeat's least: one move
    budget = script_duration_s(script) + MIN_REPEAT_S + 0.2
    plan = Plan(script, budget_s=budget)
    plan.after(radial, _take(radial), start_ns=START_NS)
    again = plan.after(ulnar, _lost_at_the_fist(ulnar), start_ns=START_NS)
    assert again is not None and len(again.keyframes) == 2
    assert np.array_equal(again.keyframes[0], ulnar.keyframes[3])  # into the fist
    assert plan.used_s + sum(s.duration_s for s in plan.queue) <= budget
    assert "only that move again, more slowly" in again.why, again.why
    tight = Plan(script, budget_s=script_duration_s(script) + MIN_REPEAT_S - 0.1)
    tight.after(radial, _take(radial), start_ns=START_NS)
    assert tight.after(ulnar, _lost_at_the_fist(ulnar), start_ns=START_NS) is None


def test_a_segment_part_and_what_it_sweeps():
    _, _, ulnar = _curls()
    assert ulnar.sweeps("pinky_dip", 40.0, 67.0) == (3, 5)  # the fist, not the hook
    assert ulnar.sweeps("pinky_dip", 80.0, 90.0) is None
    assert ulnar.sweeps("ring_mcp", 50.0, 90.0) == (3, 5)
    assert ulnar.sweeps("pinky_dip", 0.0, 20.0, upward=False) == (0, 1)  # the hook, from 0°
    assert ulnar.sweeps("ring_abd", -10.0, 3.0) is None  # held at 0°: not swept
    part = ulnar.part(3, 5, "why", duration_s=10.0, slower=1.5)
    pace = (ulnar.duration_s - ulnar.lead_in_s) / 5
    assert np.isclose(part.duration_s, ulnar.lead_in_s + 2 * 1.5 * pace)
    assert part.why == "why" and part.name == "curl-ulnar#again"
    short = ulnar.part(3, 5, "why", duration_s=ulnar.lead_in_s + pace + 0.1)
    assert len(short.keyframes) == 2 and np.isclose(short.duration_s, ulnar.lead_in_s + pace)
    # the whole-segment repeat is the part from the first keyframe to the last
    assert np.isclose(ulnar.repeated("x", duration_s=4.0).duration_s,
                      ulnar.part(0, 5, "x", duration_s=4.0).duration_s)  # fmt: skip
    for first, last in ((2, 2), (3, 9), (-1, 2)):
        try:
            ulnar.part(first, last, "x")
        except ValueError as err:
            assert "curl-ulnar" in str(err)
        else:
            raise AssertionError(f"part({first}, {last}) should fail")
