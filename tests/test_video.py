"""Video calibration: the guided motion, the camera's timing, pairing at the exposure, the
latency estimated from the data, the guidance, bad frames, storage, and determinism.

The sessions here run the real virtual glove, read by the real driver on virtual time, with the
simulated user mirroring the animation and the synthetic video camera's timing model. Where a
test is about timing, not vision, the frames' labels are the hand at the exposure plus 2.5° of
noise per joint the view measures (a camera whose vision errs like ours), so it runs in seconds
instead of rendering a thousand frames.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from handeyed.calibration.guidance import MIN_REPEAT_S, REPEAT_PACE, Plan
from handeyed.calibration.motion import BUDGET_S, Segment, default_script, script_duration_s
from handeyed.calibration.pairing import FrameLabels, GloveTrack, pair
from handeyed.calibration.session import Session
from handeyed.calibration.video import (
    FrameLabel,
    LiveRecorder,
    SegmentTake,
    measure_frame,
    prompt_for,
    session_latency,
    store_take,
    video_rows,
)
from handeyed.emulator.subject import Subject
from handeyed.errors import SessionError, VisionError
from handeyed.gloves import GLOVE_MODELS
from handeyed.hand import JOINT_INDEX, JOINT_NAMES
from handeyed.records import Frame
from handeyed.synthetic.video_session import run_video_session
from handeyed.synthetic.world import SyntheticWorld
from handeyed.vision.sources import CameraSource, SyntheticVideoSource
from handeyed.vision.synthetic import LATENCY_S, CameraTiming
from handeyed.vision.views import get_view

GLOVE = GLOVE_MODELS["cg2-22"]


def _session(tmp_path, name="s", sensors=GLOVE.sensors) -> Session:
    return Session.create(tmp_path / name, subject="x",
                          glove={"model": "cg2-22", "sensors": list(sensors), "hand": "right",
                                 "bits": 8},
                          camera={"source": "synthetic"}, poses=[], video={"script": "test"})  # fmt: skip


def noisy_truth(noise_deg: float = 2.5):
    """A labeller: each frame's labels are the hand at its exposure plus Gaussian noise, for
    the joints its view measures (seeded by the frame, so runs repeat)."""

    def label(camera, slots, prompt, **_):
        out = []
        for s in slots:
            rng = np.random.default_rng([camera.seed, s.k])
            joints = get_view(s.view).measures
            angles = {j: float(s.truth[JOINT_INDEX[j]] + np.radians(rng.normal(0, noise_deg)))
                      for j in joints}  # fmt: skip
            out.append(FrameLabel(s.stamp_ns, s.view, angles, dict.fromkeys(angles, 1.0),
                                  truth=tuple(float(x) for x in s.truth)))  # fmt: skip
        return out

    return label


def _video_run(tmp_path, seed, script=None, **kwargs):
    session = _session(tmp_path, f"s{seed}")
    subject = Subject.random(seed)
    with SyntheticWorld(subject, seed=seed, link="virtual") as world:
        run = run_video_session(world, session, Plan(script or default_script()), seed=seed,
                                labeller=noisy_truth(), keyframes=0, **kwargs)  # fmt: skip
    return session, run


# --- the guided motion -----------------------------------------------------------------------


def test_the_script_fits_the_budget_and_sweeps_whole_ranges():
    script = default_script()
    assert script_duration_s(script) <= BUDGET_S
    reach = {}
    for seg in script:
        for joint, deg in seg.range_deg().items():
            reach[joint] = max(reach.get(joint, 0.0), deg)
    # curls reach MCP 90° and PIP 100° (the still set's power grasp), spreads the abduction range
    assert reach["index_mcp"] >= 89 and reach["ring_pip"] >= 99
    assert reach["pinky_abd"] >= 20 and reach["thumb_tm_abd"] >= 45 and reach["pinky_cmc"] >= 15
    seg = script[0]
    assert np.allclose(seg.target_at(0.0), seg.keyframes[0])
    assert np.allclose(seg.target_at(seg.duration_s + 5), seg.keyframes[-1])
    again = Segment.from_json(json.loads(json.dumps(seg.to_json())))
    assert again.name == seg.name and np.allclose(again.target_at(3.3), seg.target_at(3.3))
    part = seg.part(1, 2, "because", pace=1.5)
    per_move = (seg.duration_s - seg.lead_in_s) / seg.moves
    assert part.duration_s == pytest.approx(seg.lead_in_s + 2 * per_move * 1.5)
    assert part.why == "because" and part.name == f"{seg.name}#again" and part.moves == 2
    assert np.allclose(part.target_at(0.0), seg.keyframes[1])
    assert np.allclose(part.target_at(part.duration_s), seg.keyframes[3])
    for bad in ((0, 0), (3, 2), (-1, 1)):
        with pytest.raises(ValueError, match="no part of"):
            seg.part(*bad, "because")


def test_the_back_view_sweeps_thumb_abduction_at_several_thumb_flexions():
    """TM abduction is labelled only in the back view; swept there at one TM flexion (the
    spread's), a map over the thumb's two sensors cannot tell the rotation sensor's part and
    swings once the thumb flexes (seed 7: 13.6° held-out TM abduction error). The script
    sweeps it at TM flexions ≥ 40° apart."""
    abd, flex = JOINT_NAMES.index("thumb_tm_abd"), JOINT_NAMES.index("thumb_tm_flex")
    levels = set()
    for seg in default_script():
        if seg.view != "back":
            continue
        keys = np.degrees(np.array(seg.keyframes))
        for a, b in zip(keys, keys[1:], strict=False):
            if abs(b[abd] - a[abd]) >= 30 and abs(b[flex] - a[flex]) < 1:
                levels.add(round(float(a[flex])))
    assert max(levels) - min(levels) >= 40, levels


def test_the_radial_curl_bends_the_index_pip_where_the_radial_view_can_label_it():
    """The index finger's PIP is labelled only from the radial side (from the ulnar side the
    other fingers hide it once it bends). Curled into a fist, its middle-phalanx and DIP markers
    turn away from that camera: a radial sweep through the fist left the PIP labelled over
    0-45° of its 100° (seed 13, 18-sensor glove: its map extrapolated, held-out index PIP 5.2°,
    and the DIP that follows it 7.0°). Bent with the knuckle straight (a hook) they stay in
    view. Rendered and measured by the real vision along the radial segment, every 0.2 s where
    the prompt bends the index PIP 60° or more, two camera seeds (measured: 10 of 14 frames
    labelled, 6 of them past 80°; through the fist 3 of 16, 1 past 80°)."""
    from handeyed.vision.pipeline import measure
    from handeyed.vision.synthetic import SyntheticCamera

    pip = JOINT_INDEX["index_pip"]
    bent, labelled = 0, []
    for seed in (3, 4):
        camera = SyntheticCamera(seed=seed)
        for seg in default_script():
            if seg.view != "side_radial":
                continue
            for target in seg.targets(np.arange(seg.lead_in_s, seg.duration_s, 0.2)):
                if target[pip] < np.radians(60.0):
                    continue
                bent += 1
                frame = camera.capture(target, seg.view)
                result = measure(frame.image, seg.view, prompt=frame.prompt)
                if "index_pip" in result.angles:
                    labelled.append(float(np.degrees(frame.truth[pip])))
    assert bent >= 8
    assert len(labelled) >= bent / 2, (bent, labelled)
    assert sum(v >= 80.0 for v in labelled) >= 3, labelled


def test_a_malformed_segment_is_refused():
    flat = np.zeros(len(JOINT_NAMES))
    with pytest.raises(ValueError, match="two keyframes"):
        Segment("x", "back", "abduction", (flat,), 3.0, "")
    with pytest.raises(ValueError, match="lead-in"):
        Segment("x", "back", "abduction", (flat, flat), 0.5, "")
    with pytest.raises(KeyError):
        Segment.from_json({"name": "x", "view": "back", "group": "g", "duration_s": 3,
                           "keyframes": [{"no_such_joint": 1.0}, {}]})  # fmt: skip


def test_the_simulated_user_mirrors_the_animation_late_and_imperfectly():
    import asyncio

    from handeyed.clock import run_virtual

    segment = default_script()[0]

    async def main(world):
        glove = world.virtual_glove()
        user = world.user(np.random.default_rng(4))
        await user.perform(segment)
        t0 = glove.clock.time_ns()
        seen = []
        for t in np.arange(0.5, segment.duration_s, 0.25):
            await asyncio.sleep(0.25)
            seen.append((t, glove.pose_at(t0 + round(t * 1e9))))
        user.release()
        glove.close()
        return user.reaction_s, seen

    with SyntheticWorld(Subject.random(4), seed=4, link="virtual") as world:
        lag, seen = run_virtual(main(world))
    assert 0.15 <= lag <= 0.35
    mcp = JOINT_INDEX["index_mcp"]
    late = [np.degrees(p[mcp] - segment.target_at(t - lag)[mcp]) for t, p in seen]
    on_time = [np.degrees(p[mcp] - segment.target_at(t)[mcp]) for t, p in seen]
    # it follows the lagged animation within its few degrees, not the animation itself
    assert max(abs(e) for e in late) < 4.0
    assert np.sqrt(np.mean(np.square(late))) < np.sqrt(np.mean(np.square(on_time)))


def test_the_user_mirrors_a_segment_alike_whatever_was_played_before_it():
    """Two sessions of one seed that play different things first see the same user in the
    segments both play: a segment's wander is the user's for that segment (and how often it
    was played), not the next draws of one stream."""
    from types import SimpleNamespace

    from handeyed.synthetic.user import SimulatedUser

    curl, ulnar, spread = default_script()[:3]
    glove = SimpleNamespace(subject=Subject.random(4))  # what mirroring reads of the glove
    times = np.linspace(0.0, spread.duration_s, 17)

    def hand(segment, before=(), seed=4):
        user = SimulatedUser(glove, np.random.default_rng(seed))
        for other in before:
            user.mirroring(other)
        return np.array([user.mirroring(segment)(t) for t in times])

    alone = hand(spread)
    after_two, after_one = hand(spread, (curl, ulnar)), hand(spread, (curl,))
    again = hand(spread, (spread,))  # the second take of the same segment
    other_user = hand(spread, seed=5)
    assert np.array_equal(alone, after_two) and np.array_equal(alone, after_one)
    # a segment played again is mirrored afresh (another take), and another user otherwise
    assert not np.allclose(alone, again) and not np.allclose(alone, other_user)


# --- the camera's timing ---------------------------------------------------------------------


def test_the_video_camera_stamps_late_drops_some_and_blurs_with_speed():
    timing = CameraTiming.drawn(11)
    assert LATENCY_S[0] <= timing.latency_s <= LATENCY_S[1]
    assert CameraTiming.drawn(11) == timing and CameraTiming.drawn(12) != timing
    assert timing.blur_px(0.0) == 0.0 and timing.blur_px(3.0) > timing.blur_px(1.0) > 0
    src = SyntheticVideoSource(lambda t: np.full(len(JOINT_NAMES), 1e-10 * t), seed=11,
                               timing=timing, t0_ns=1_000_000_000)  # fmt: skip
    slot = src.slot(30)
    assert slot.exposure_ns == 1_000_000_000 + 30 * timing.period_ns
    assert slot.stamp_ns - slot.exposure_ns == round(timing.latency_s * 1e9)
    assert slot.speed_rad_s == pytest.approx(0.1, rel=1e-3)
    dropped = sum(src.dropped(k) for k in range(3000))
    assert 0.01 * 3000 < dropped < 0.035 * 3000
    assert [src.dropped(k) for k in range(100)] == [src.dropped(k) for k in range(100)]
    with pytest.raises(VisionError, match="unknown frame fault"):
        SyntheticVideoSource(lambda t: np.zeros(25), faults={"smoke": 1.0})
    with pytest.raises(ValueError, match="exposure_s"):
        CameraTiming(fps=30.0, exposure_s=0.05)


# --- pairing and latency ---------------------------------------------------------------------


def test_glove_counts_are_interpolated_to_the_exposure_and_never_across_a_gap():
    t = np.array([0, 10, 20, 30, 200, 210], dtype=np.int64) * 1_000_000
    counts = np.array([[0.0], [10.0], [20.0], [30.0], [100.0], [110.0]])
    track = GloveTrack(t, counts)
    got = track.at(np.array([5, 25, 100, -1, 205, 211]) * 1_000_000)
    assert got[0, 0] == 5.0 and got[1, 0] == 25.0 and got[4, 0] == 105.0
    assert np.isnan(got[2]).all()  # between 30 and 200 ms: a gap, not invented counts
    assert np.isnan(got[3]).all() and np.isnan(got[5]).all()  # outside the records
    n = len(JOINT_NAMES)
    angles = np.full((3, n), np.nan)
    angles[:2, 0] = 0.1
    labels = FrameLabels(np.array([15, 25, 35]) * 1_000_000, angles, np.ones((3, n)),
                         np.full((3, n), np.nan))  # fmt: skip
    rows = pair(labels, track, latency_ns=10_000_000)  # exposure = stamp - 10 ms
    assert rows.counts[:, 0].tolist() == [5.0, 15.0]  # the third frame measured nothing


@pytest.mark.parametrize("seed", [1, 2, 3, 5])
def test_the_latency_is_recovered_within_5_ms(tmp_path, seed):
    session, run = _video_run(tmp_path, seed)
    estimate = session_latency(session)
    assert estimate is not None and len(estimate.joints) >= 10
    # What pairing needs: the camera's stamp delay relative to the glove's (the emulated glove
    # stamps its records a few ms after sampling them).
    true_s = run.timing.latency_s - run.glove_delay_s
    assert abs(estimate.latency_s - true_s) < 0.005, (estimate.latency_s, true_s)
    assert run.user_time_s <= BUDGET_S + 1.0
    rows, used = video_rows(session)
    assert used == estimate and len(rows.counts) > 500


def test_too_few_labels_give_no_estimate_rather_than_a_guess():
    n = len(JOINT_NAMES)
    labels = FrameLabels(np.arange(10) * 33_000_000, np.zeros((10, n)), np.ones((10, n)),
                         np.zeros((10, n)))  # fmt: skip
    track = GloveTrack(np.arange(40) * 10_000_000, np.zeros((40, len(GLOVE.sensors))))
    from handeyed.calibration.latency import estimate_latency

    assert estimate_latency(labels, track, GLOVE.sensors) is None


def test_the_same_seed_records_the_same_session(tmp_path):
    script = default_script()[:2]
    a, _ = _video_run(tmp_path / "a", 9, script)
    b, _ = _video_run(tmp_path / "b", 9, script)
    read = [[(s.segment, s.t_ns.tolist(), s.sensors.tolist(), s.frames) for s in x.segments()]
            for x in (a, b)]  # fmt: skip
    assert read[0] == read[1] and len(read[0]) >= 2


# --- guidance --------------------------------------------------------------------------------


def _uncertain(script, sd_deg, where, *, frames_per_move=10):
    """An :class:`Uncertainty` over ``script`` played once: each joint of ``sd_deg`` has a map
    (an angle at the centre and one slope) that uncertain, labelled only in the moves of
    ``where[joint]`` (``(segment name, move)`` pairs), 10 frames each."""
    from handeyed.calibration.fit import JointPosterior
    from handeyed.calibration.uncertainty import Played, Uncertainty
    from handeyed.calibration.video import REACTION_S

    played, stamps, at = [], [], {}
    start = 0
    for seg in script:
        p = Played(seg, start)
        for m in range(seg.moves):
            at[(seg.name, m)] = list(range(len(stamps), len(stamps) + frames_per_move))
            for k in range(frames_per_move):
                t_s = seg.lead_in_s + (m + (k + 0.5) / frames_per_move) * seg.move_s + REACTION_S
                stamps.append(start + round(t_s * 1e9))
        played.append(p)
        start += round((seg.duration_s + 0.4) * 1e9)
    x = np.linspace(-1.0, 1.0, len(stamps))
    design = np.column_stack([np.ones(len(x)), x])
    posteriors = {}
    for joint, sd in sd_deg.items():
        rows = np.array(sorted(r for key in where[joint] for r in at[key]), dtype=np.intp)
        var = np.radians(sd) ** 2 / (1.0 + np.mean(x * x))  # sd over the poses: ``sd``
        posteriors[joint] = JointPosterior(design, rows, np.ones(len(rows)),
                                           np.diag([var, var]), 1.0 / np.radians(2.0) ** 2)
    return Uncertainty.of(posteriors, played, np.array(stamps))


def _played_once(plan, tail_s=0.0):
    while plan.queue and "#" not in plan.queue[0].name:
        seg = plan.next()
        again = plan.after(seg, [], seg.duration_s + tail_s)
    return again


def test_guidance_plays_again_the_moves_that_label_the_least_certain_joint_and_says_why():
    script = default_script()
    spread = next(s for s in script if s.name == "spread")
    calls = []

    def judge():
        calls.append(1)
        return _uncertain(script, {"ring_abd": 2.0, "index_mcp": 0.3},
                          {"ring_abd": [("spread", 4)], "index_mcp": [("curl-radial", 0)]})

    plan = Plan(script, judge=judge)
    first = plan.next()
    assert plan.after(first, [], first.duration_s) is None and not calls  # not before the end
    again = _played_once(plan)
    assert calls == [1] and again is plan.next() and again.name == "spread#again"
    # the part that labels it (spread move 4, from closed at MCP 20° to spread at MCP 40°),
    # more slowly, not the segment from its start: the shortest such part worth turning the
    # hand back for (one move of the spread is shorter than MIN_REPEAT_S)
    per_move = (spread.duration_s - spread.lead_in_s) / spread.moves
    assert spread.lead_in_s + per_move * REPEAT_PACE < MIN_REPEAT_S
    assert again.view == "back" and again.moves == 2
    keys = [next(k for k, s in enumerate(spread.keyframes) if np.allclose(s, a))
            for a in again.keyframes]  # fmt: skip
    assert keys in ([3, 4, 5], [4, 5, 6]), keys
    assert again.duration_s == pytest.approx(spread.lead_in_s + 2 * per_move * REPEAT_PACE)
    assert again.why == "the ring finger's spread is still uncertain (±2.0°)", again.why
    assert plan.sd_deg == {"ring_abd": 2.0, "index_mcp": 0.3}
    # each further part sees the posteriors as if the first were played: it is worth less
    assert plan.used_s + sum(s.duration_s for s in plan.queue) <= plan.budget_s
    parts = list(plan.queue)
    told = [float(p.why.split("±")[1].split("°")[0]) for p in parts if "ring finger" in p.why]
    assert told[0] == 2.0 and told == sorted(told, reverse=True) and told[-1] < 2.0, told
    assert len(parts) >= 2 and parts[0].name == "spread#again"
    # each part has its own name: a console asks for its animation by it
    assert len({p.name for p in parts}) == len(parts) and all("#again" in p.name for p in parts)
    # the judge is asked once: the parts played do not start another round
    for part in parts:
        plan.after(part, [], part.duration_s)
    assert calls == [1] and plan.next() is None


def test_a_frame_belongs_to_the_move_the_animation_showed_a_reaction_earlier():
    from handeyed.calibration.uncertainty import Played
    from handeyed.calibration.video import REACTION_S

    # the spread: every move goes between two other postures, so its half-way pose is its own
    spread = next(s for s in default_script() if s.name == "spread")
    played = Played(spread, start_ns=5_000_000_000)
    for k in range(spread.moves):
        # the animation's time at which it is half way from keyframe k to k + 1 (minimum jerk:
        # half way in time is half way in angle), found by the animation itself
        grid = np.arange(0.0, spread.duration_s, 0.001)
        half = (spread.keyframes[k] + spread.keyframes[k + 1]) / 2
        t = grid[np.argmin([np.abs(spread.target_at(t) - half).max() for t in grid])]
        stamp = played.start_ns + round((t + REACTION_S) * 1e9)
        assert played.move_of(np.array([stamp]))[0] == k
    # the lead-in belongs to the first move, after the end to the last
    assert played.move_of(np.array([played.start_ns, played.start_ns + 10**11])).tolist() == [
        0, spread.moves - 1]


def test_a_part_played_again_lowers_the_uncertainty_by_a_bayesian_update():
    from handeyed.calibration.uncertainty import _updated

    u = _uncertain(default_script(), {"ring_abd": 2.0, "pinky_abd": 2.0},
                   {"ring_abd": [("spread", 4)], "pinky_abd": [("spread", 1), ("spread", 4)]})
    i = [p.name for p in u.played].index("spread")
    # the update is (C⁻¹ + λ·DᵀWD)⁻¹
    p = u.posteriors["ring_abd"]
    d = p.design[p.rows]
    direct = np.linalg.inv(np.linalg.inv(p.cov) + p.precision * d.T @ d)
    assert np.allclose(_updated(p.cov, p.precision * d.T @ d), direct)
    drop = u.drop(i, 4, 1)
    assert drop["ring_abd"] > 0 and drop["pinky_abd"] > 0
    assert u.drop(i, 0, 1) == {}  # the first move labels neither
    assert u.drop(i, 1, 1).keys() == {"pinky_abd"}
    assert u.drop(i, 3, 2)["ring_abd"] == pytest.approx(drop["ring_abd"])  # move 3 adds none
    assert u.drop(i, 4, 1, pace=2.0)["ring_abd"] > drop["ring_abd"]  # twice the frames
    before = u.sd_deg()["ring_abd"]
    u.take(i, 4, 1)
    assert u.sd_deg()["ring_abd"] < before
    assert 0 < u.drop(i, 4, 1)["ring_abd"] < drop["ring_abd"]  # diminishing returns


def test_guidance_stays_within_the_budget_counting_every_segments_tail():
    script = default_script()

    def judge():
        return _uncertain(script, {"ring_abd": 2.0}, {"ring_abd": [("spread", 4)]})

    motion = script_duration_s(script)
    spread = next(s for s in script if s.name == "spread")
    part_s = spread.lead_in_s + 2 * REPEAT_PACE * (spread.duration_s - spread.lead_in_s) / 6
    cramped = Plan(script, budget_s=motion + part_s - 0.01, judge=judge)
    assert _played_once(cramped) is None and cramped.next() is None  # no time left for it
    assert cramped.sd_deg == {"ring_abd": 2.0}  # it still knows what is uncertain
    assert _played_once(Plan(script, budget_s=motion + part_s + 0.01, judge=judge)) is not None
    # each segment takes longer than its motion (the camera's tail, storing): a part that
    # would fit by the motions alone but not with the tail it adds, is not made
    tail_s = 0.4
    fits_alone = motion + len(script) * tail_s + part_s + 0.01
    assert _played_once(Plan(script, budget_s=fits_alone, judge=judge), tail_s) is None
    roomy = Plan(script, budget_s=fits_alone + tail_s, judge=judge)
    again = _played_once(roomy, tail_s)
    assert again is not None and roomy.used_s + again.duration_s + tail_s <= roomy.budget_s
    # the judge's own time is the user's: timed by the plan's clock
    ticks = iter([100.0, 101.0, 101.5])  # before the fit, after it, after choosing the parts
    slow = Plan(script, budget_s=fits_alone + tail_s, judge=judge, clock=lambda: next(ticks))
    assert _played_once(slow, tail_s) is None and slow.judging_s == 1.5
    # a fit that has nothing to say leaves the session as it is
    assert _played_once(Plan(script, judge=lambda: None)) is None
    # with too little time left for any part, the session is not even fitted for it
    asked = []
    short = Plan(script, budget_s=motion + MIN_REPEAT_S - 0.01, judge=lambda: asked.append(1))
    assert _played_once(short) is None and not asked and short.sd_deg is None


def test_a_session_the_guidance_cannot_fit_ends_with_its_script(tmp_path, caplog):
    from handeyed.calibration.uncertainty import session_uncertainty

    session, _ = _video_run(tmp_path, 6, default_script()[:1])
    assert session_uncertainty(session) is not None
    stored = next(session.segments_dir.iterdir()) / "segment.json"
    stored.write_text(stored.read_text()[:-40])  # a damaged segment: the fit cannot read it
    with caplog.at_level("WARNING"):
        assert session_uncertainty(Session.open(session.directory)) is None
    assert "guidance: the session so far could not be fitted" in caplog.text


def test_guidance_does_not_repeat_for_joints_the_glove_cannot_sense():
    from handeyed.calibration.guidance import sensed_joints

    script = default_script()

    def judge():
        return _uncertain(script, {"index_dip": 3.0, "index_pip": 0.01},
                          {"index_dip": [("curl-radial", 0)], "index_pip": [("curl-radial", 0)]})

    assert "dip" not in "".join(sensed_joints("cg2-18")) and "index_dip" in sensed_joints("cg2-22")
    assert _played_once(Plan(script, sensed=sensed_joints("cg2-18"), judge=judge)) is None
    again = _played_once(Plan(script, sensed=sensed_joints("cg2-22"), judge=judge))
    assert again is not None and again.why.startswith("the index finger's end joint"), again.why


def test_guidance_on_a_recorded_session_picks_parts_by_the_fits_posterior(tmp_path):
    """A real session (virtual glove, simulated user, labels the truth plus noise): once the
    two segments are played, the guidance fits them and spends the time left on parts of
    them, each told which joint it is for."""
    from handeyed.calibration.uncertainty import session_uncertainty

    script = default_script()[:2]
    session = _session(tmp_path)
    subject = Subject.random(4)
    plan = Plan(script, budget_s=script_duration_s(script) + 7.0,
                judge=lambda: session_uncertainty(session))  # fmt: skip
    with SyntheticWorld(subject, seed=4, link="virtual") as world:
        run = run_video_session(world, session, plan, seed=4, labeller=noisy_truth(),
                                keyframes=0)  # fmt: skip
    names = [s.name for s in plan.played]
    assert names[:2] == ["curl-radial", "curl-ulnar"] and len(names) >= 3
    parts = plan.played[2:]
    assert all(p.name.split("#")[0] in ("curl-radial", "curl-ulnar") for p in parts)
    assert all("is still uncertain (±" in p.why for p in parts), [p.why for p in parts]
    assert all(p.moves < next(s for s in script if s.name == p.name.split("#")[0]).moves
               for p in parts)  # fmt: skip
    assert run.user_time_s <= plan.budget_s
    # each part says the uncertainty of a joint the fit had then
    assert plan.sd_deg and max(plan.sd_deg.values()) > 0
    said = float(parts[0].why.split("±")[1].split("°")[0])
    assert said in {round(v, 1) for v in plan.sd_deg.values()}, (parts[0].why, plan.sd_deg)
    stored = [s.segment["name"] for s in session.segments()]
    assert stored == names
    # a part played again is filmed in its segment's motion (how far a map carries is told
    # between motions, not between a motion and its repeat)
    from handeyed.calibration.video import session_track

    labels, _ = session_track(session)
    assert sorted(set(labels.motion.tolist())) == [0, 1]


# --- labels that lean on another angle --------------------------------------------------------


def _back_view_inverts_tm_abduction_at_the_prompt(noise_deg: float = 1.0):
    """A labeller that labels TM abduction in the back view as the vision does: the angle
    between the metacarpals the true hand shows, inverted at the *prompt's* TM flexion (the
    vision's own inversion, without rendering), its observation kept; every other joint of a
    view is the truth plus noise. Every frame keeps its prompt, as the vision's do."""
    from dataclasses import replace

    from handeyed.vision.features import _thumb_abd_table, tm_abd_from_observation

    plain = noisy_truth(noise_deg)

    def label(camera, slots, prompt, **kwargs):
        out = []
        for s, lab in zip(slots, plain(camera, slots, prompt, **kwargs), strict=True):
            if s.view != "back":
                out.append(replace(lab, prompt=tuple(prompt(s.stamp_ns))))
                continue
            grid, shown = _thumb_abd_table(round(float(s.truth[JOINT_INDEX["thumb_tm_flex"]]), 4))
            seen = float(np.interp(s.truth[JOINT_INDEX["thumb_tm_abd"]], grid, shown))
            at = float(prompt(s.stamp_ns)[JOINT_INDEX["thumb_tm_flex"]])
            angles = {**lab.angles, "thumb_tm_abd": tm_abd_from_observation(seen, at)[0]}
            out.append(FrameLabel(s.stamp_ns, s.view, angles, dict.fromkeys(angles, 1.0),
                                  truth=lab.truth, observations={"thumb_tm_abd": [seen]},
                                  prompt=tuple(prompt(s.stamp_ns))))  # fmt: skip
        return out

    return label


def _tm_abduction_fit(tmp_path, motions, seed=6):
    """A real session (virtual glove, simulated user off the animation) of ``motions``, its
    back-view TM abduction labelled by :func:`_back_view_inverts_tm_abduction_at_the_prompt`,
    fitted: the fit, and the labels the vision stored (the fitter's rows)."""
    from handeyed.calibration.refit import fit_session, session_fit_data

    script = [s for s in default_script() if s.name in motions]
    session = _session(tmp_path)
    with SyntheticWorld(Subject.random(seed), seed=seed, link="virtual") as world:
        run_video_session(world, session, Plan(script), seed=seed,
                          labeller=_back_view_inverts_tm_abduction_at_the_prompt(), keyframes=0)  # fmt: skip
    fit = fit_session(session)
    assert fit.latency is not None and fit.relabelled is not None  # the curls tell the latency
    stored = session_fit_data(session, latency_s=fit.latency.latency_s)
    # `handeyed fit` says so when it inverted labels again
    run = subprocess.run([sys.executable, "-m", "handeyed", "fit", str(session.directory),
                          "-o", str(tmp_path / "p.json")], capture_output=True, text=True,
                         timeout=120)  # fmt: skip
    assert run.returncode == 0, run.stderr
    said = "thumb TM labels inverted again at the glove's reading"
    assert (said in run.stdout) == (fit.relabelled.count > 0), run.stdout[-400:]
    # the labels that lean on nothing are the vision's
    k = JOINT_INDEX["thumb_tm_abd"]
    others = [j for j in range(len(JOINT_NAMES)) if j != k]
    np.testing.assert_array_equal(fit.data.angles[:, others], stored.angles[:, others])
    return fit, stored


def test_a_video_fit_inverts_the_back_views_tm_abduction_again_and_maps_it_better(tmp_path):
    """The whole default script. The stored TM abduction labels lean on the prompt's flexion;
    the fit takes them again at the prompt's and its map's flexion weighed together, then
    fits again: the TM abduction map held out (300 random poses of the subject) is at most
    0.7 of the map fitted on the stored labels (measured 3.26° → 1.66°; seed 8: 1.44° →
    0.79°). The flexion's map learned from two thumb motions, so how far it carries to the
    back view's motions can be told; the spread and the cupping hold the thumb's flexion, so
    the fit would learn the prompt's error there (the thumb's spread sweeps it)."""
    from handeyed.calibration.fit import fit_profile
    from handeyed.calibration.refit import VIDEO_MODELS
    from handeyed.evaluate import held_out_score
    from handeyed.profile.format import Profile

    fit, stored = _tm_abduction_fit(tmp_path, tuple(s.name for s in default_script()))
    step = fit.relabelled
    assert step.count >= 300 and step.moved_rad > 0
    assert {m.split("@")[0] for m in step.prompt_off_rad} == {"thumb_tm_flex"}
    plain = Profile.from_dict(fit_profile(stored, models=VIDEO_MODELS).profile, source="stored")
    subject = Subject.random(6)

    def held_out(profile):
        return held_out_score(profile, subject, GLOVE, 300, 1)["per_joint_deg"]["thumb_tm_abd"]

    assert held_out(fit.profile) <= 0.7 * held_out(plain), (held_out(plain), held_out(fit.profile))


def test_a_flexion_map_learned_from_one_motion_does_not_move_the_abduction_labels(tmp_path):
    """With one thumb motion, nothing tells how the flexion's map carries to the back view's
    motion: the vision's labels stand, and the session is fitted once."""
    fit, stored = _tm_abduction_fit(tmp_path, ("curl-radial", "thumb-spread", "thumb-circle"))
    k = JOINT_INDEX["thumb_tm_abd"]
    np.testing.assert_array_equal(fit.data.angles[:, k], stored.angles[:, k])
    assert fit.relabelled.count == 0


# --- bad frames ------------------------------------------------------------------------------


class _Frames(CameraSource):
    """A camera device's stand-in (none exists here): hands out prepared frames, and fails to
    deliver one now and then as a device does."""

    def __init__(self, frames, fail_every=0):
        self.frames, self.fail_every, self.reads = list(frames), fail_every, 0

    def read(self):
        self.reads += 1
        if self.fail_every and self.reads % self.fail_every == 0:
            raise VisionError("no frame (device busy)")
        if not self.frames:
            return Frame(image=np.zeros((4, 4, 3), np.uint8), t_ns=10**19, view=self.view)
        return self.frames.pop(0)


@pytest.fixture(scope="module")
def fault_frames():
    from handeyed.poses import spread_pose

    pose = spread_pose(0.8, 10)
    made = {}
    for fault in (None, "no_hand", "blur", "colours"):
        src = SyntheticVideoSource(lambda t: pose, view="back", seed=3, t0_ns=0,
                                   faults={fault: 1.0} if fault else None)  # fmt: skip
        made[fault] = [src.render(src.slot(k)) for k in (1, 2)]
    return pose, made


def test_bad_frames_are_skipped_with_their_reason(fault_frames):
    pose, made = fault_frames
    good = measure_frame(made[None][0], pose, keep_truth=True)
    assert good.skipped is None and set(good.angles) >= {"index_abd", "pinky_abd"}
    assert good.truth is not None
    for fault in ("no_hand", "blur", "colours"):
        label = measure_frame(made[fault][0], pose)
        assert label.skipped == "no_hand" and not label.angles, (fault, label)
        assert label.note


def test_a_segment_of_bad_frames_and_camera_errors_is_recorded_and_counted(fault_frames):
    pose, made = fault_frames
    order = [made[None][0], made["no_hand"][0], made["blur"][0], made[None][1],
             made["colours"][0], made["colours"][1]]  # fmt: skip
    frames = [Frame(image=f.image, t_ns=1000 + i, view="back") for i, f in enumerate(order)]
    segment = next(s for s in default_script() if s.name == "spread")
    recorder = LiveRecorder(_Frames(frames, fail_every=3), workers=2)
    assert recorder.latest() is None
    labels, counters, keys = recorder.run(segment, 1000, 1000 + len(frames), lambda: 0)
    assert [lab.t_ns for lab in labels] == [f.t_ns for f in frames]
    # what the console's preview shows: the newest frame of the segment (the one past its end
    # is not), with the animation's posture the vision was given for it
    newest, prompt = recorder.latest()
    assert newest is frames[-1]
    assert np.array_equal(prompt, prompt_for(segment, 1000)(newest.t_ns))
    assert [lab.skipped for lab in labels] == [None, "no_hand", "no_hand", None, "no_hand",
                                               "no_hand"]  # fmt: skip
    assert counters["frames"] == 6 and counters["camera_errors"] >= 2 and counters["behind"] == 0
    assert len(keys) == 2 and all(k.startswith(b"\x89PNG") for k in keys)


def test_a_slow_vision_drops_the_oldest_frames_and_counts_them(fault_frames):
    _, made = fault_frames
    frames = [Frame(image=made[None][0].image, t_ns=1000 + i, view="back") for i in range(12)]
    segment = next(s for s in default_script() if s.name == "spread")
    recorder = LiveRecorder(_Frames(frames), workers=1, queue_frames=2)
    labels, counters, _ = recorder.run(segment, 1000, 1000 + len(frames), lambda: 0)
    assert counters["frames"] == 12
    assert counters["behind"] == 12 - len(labels) and counters["behind"] > 0
    assert labels[-1].t_ns == frames[-1].t_ns  # the newest frames are kept


# --- storage ---------------------------------------------------------------------------------


def test_a_segment_is_stored_durably_and_a_damaged_one_is_named(tmp_path):
    session = _session(tmp_path)
    segment = default_script()[0]
    from handeyed.records import RawRecord

    records = [RawRecord(seq=i, t_ns=i * 10_000_000, sensors=tuple(range(22)))
               for i in range(50)]  # fmt: skip
    labels = [FrameLabel(i * 33_000_000, "side_radial", {"index_mcp": 0.1 * i},
                         {"index_mcp": 0.9}) for i in range(10)]  # fmt: skip
    labels.append(FrameLabel(340_000_000, "side_radial", {}, {}, "no_hand", "0 marker(s)"))
    path = store_take(session, SegmentTake(segment, 0, labels, records, {"frames": 11}, [b"png"]))
    again = Session.open(session.directory)
    assert again.is_video
    [stored] = again.segments()
    assert stored.segment["name"] == segment.name and len(stored.t_ns) == 50
    assert len(stored.frames) == 11 and stored.frames[-1]["skipped"] == "no_hand"
    assert stored.images[0].read_bytes() == b"png"
    assert not list(session.segments_dir.glob(".partial-*"))
    (path / "segment.json").write_text('{"index": 1, "samples": {"t_ns": [1], "seq": [1]}}')
    with pytest.raises(SessionError, match=r"segment\.json: unreadable segment"):
        again.segments()
    (path / "segment.json").write_text("{not json")
    with pytest.raises(SessionError, match=str(path / "segment.json")):
        again.segments()


# --- the command line ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["--poses", "10"], "--poses: only with --stills"),
        (["--segments", "0"], f"--segments: must be 1..{len(default_script())}"),
        (["--fps", "0"], "--fps: must be 1..60"),
        (["--rescore", "kept", "--seed", "3"], "--seed: not with --rescore"),
        (["--rescore", "kept", "--stills"], "--stills: not with --rescore"),
    ],
)
def test_evaluate_refuses_bad_options_naming_them(args, fragment):
    run = subprocess.run([sys.executable, "-m", "handeyed", "evaluate", *args],
                         capture_output=True, text=True, timeout=60)  # fmt: skip
    assert run.returncode == 2 and fragment in run.stderr, run.stderr
    assert "Traceback" not in run.stderr


@pytest.mark.slow
def test_evaluate_video_is_deterministic_and_writes_the_video_json(tmp_path):
    subject = tmp_path / "s.toml"
    subject.write_text(subprocess.run([sys.executable, "-m", "handeyed", "subject", "new",
                                       "--seed", "5"], capture_output=True, text=True,
                                      check=True).stdout)  # fmt: skip
    outs = []
    kept = tmp_path / "kept"
    for i in range(2):
        out = tmp_path / f"eval{i}.json"
        run = subprocess.run(
            [sys.executable, "-m", "handeyed", "evaluate", "--subject", str(subject), "--seed",
             "2", "--segments", "1", "--fps", "2", "--held-out", "20", "--json", str(out),
             *(["--session", str(kept)] if i else [])],
            capture_output=True, text=True, timeout=600,
        )  # fmt: skip
        assert run.returncode == 0, run.stderr
        outs.append(out.read_text())
    # the second run kept its session, which is the only difference
    first, second = json.loads(outs[0]), json.loads(outs[1])
    assert first.pop("session") == "" and second.pop("session") == str(kept)
    assert first == second
    # rescoring the kept session with the same code gives the run's JSON exactly
    rescored = tmp_path / "rescored.json"
    again = subprocess.run([sys.executable, "-m", "handeyed", "evaluate", "--rescore", str(kept),
                            "--json", str(rescored)], capture_output=True, text=True,
                           timeout=120)  # fmt: skip
    assert again.returncode == 0, again.stderr
    assert rescored.read_text() == outs[1]
    data = json.loads(outs[0])
    assert data["mode"] == "video" and 0 < data["user_time_s"] <= BUDGET_S
    assert set(data["latency_ms"]) >= {"true", "estimated"}
    assert (
        data["labels"]["index_mcp"]["count"] > 0 and data["labels"]["index_mcp"]["range_deg"] > 30
    )
    assert set(data["redo"]["rmse_deg"]) == {"flexion", "abduction", "thumb", "dip", "wrist", "all"}
    assert data["redo"]["user_time_s"] <= 10.0
    assert "latency" in run.stdout and "re-don" in run.stdout


def test_rescore_names_the_run_record_it_cannot_use(tmp_path):
    from handeyed.errors import ConfigError
    from handeyed.evaluate import RUN_FILE, rescore

    with pytest.raises(ConfigError, match=rf"{RUN_FILE}: not found: .* 'handeyed evaluate"):
        rescore(tmp_path)
    (tmp_path / RUN_FILE).write_text('{"run": {"seed": 1}}')
    with pytest.raises(ConfigError, match=rf"{RUN_FILE}: unreadable run record: KeyError"):
        rescore(tmp_path)
    (tmp_path / RUN_FILE).write_text("{not json")
    with pytest.raises(ConfigError, match=rf"{RUN_FILE}: unreadable run record"):
        rescore(tmp_path)
    run = {"seed": 1, "model": "cg9", "fps": 30.0, "stills": False}
    (tmp_path / RUN_FILE).write_text(json.dumps({"run": run, "result": {}}))
    with pytest.raises(ConfigError, match=rf"{RUN_FILE}: run.model: unknown glove model 'cg9'"):
        rescore(tmp_path)
    run["model"] = "cg2-22"  # a result without what the session measured
    (tmp_path / RUN_FILE).write_text(json.dumps({"run": run, "result": {"poses": 9}}))
    with pytest.raises(ConfigError, match=rf"{RUN_FILE}: unreadable run record: KeyError"):
        rescore(tmp_path)


@pytest.mark.slow
def test_a_video_calibration_on_a_running_daemon_keeps_the_stream_gap_free(zenoh_endpoint,
                                                                          tmp_path):  # fmt: skip
    from daemon_harness import calibrate_on_daemon, gap_free

    from handeyed.profile.format import Profile

    cal = calibrate_on_daemon(zenoh_endpoint, tmp_path, "vera")
    run, samples, status = cal.run, cal.samples, cal.status
    out = run.stdout
    assert "video calibration" in out and "frames labelled" in out and "camera latency:" in out
    # once the script was played, the guidance fitted it (off the event loop: the stream below
    # stays gap-free) and said what it found
    assert "guidance: the session so far fitted in" in out and "least certain" in out, out
    profile = Profile.load(tmp_path / "vera.json")
    assert status["calibration"]["id"] == profile.id
    # The camera, the vision workers, the disk and the fit never held up the stream.
    assert gap_free(samples)
    assert [s["calibration"] for s in samples][0] == "generic-cg2-22"
    stored = Session.open(next((tmp_path / "sessions").iterdir()))
    segments = stored.segments()
    assert stored.is_video and len(segments) >= len(default_script())
    assert sum(len(s.frames) for s in segments) > 50
    assert all(s.images for s in segments[:3])
    # every posture joint the glove senses has a map fitted from this session's labels, or
    # the generic one where no view measures it
    fitted = {j for j, e in profile.to_dict()["joints"].items()
              if e.get("fit", {}).get("source") != "generic-cg2-22"}  # fmt: skip
    assert {"index_mcp", "ring_pip", "pinky_abd", "thumb_ip", "thumb_tm_abd"} <= fitted
