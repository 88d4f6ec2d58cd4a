"""A video frame's thumb TM labels, inverted again at the prompt's and the glove's reading of
the other TM angle weighed together (handeyed/calibration/relabel.py).

Stated, on frames of the synthetic renderer with the thumb 6° (σ) off the prompt in each TM
angle and the glove reading the true angles: the back view's abduction RMS falls to at most a
quarter (measured 6.1° → 0.8°, 14 frames labelled of 24), the thumb view's flexion to at most
70 % (measured 4.9° → 2.7°, 23 of 24; what remains is the view's own error, the metacarpal's
line back-projected at the prompt's depth). A recorded session is in tests/test_video.py.
"""

from __future__ import annotations

import numpy as np
import pytest
from thumb_poses import thumb_off_prompt

from handeyed import hand
from handeyed.calibration.fit import JointPosterior
from handeyed.calibration.pairing import no_observations
from handeyed.calibration.relabel import (
    GloveReading,
    Leaning,
    invert,
    leaned_on,
    learned_var,
    prompt_var,
    refit_with_relabelling,
    relabel,
    transfer_var,
)
from handeyed.vision.features import OUTSIDE_TM_ABD_CONFIDENCE
from handeyed.vision.pipeline import measure
from handeyed.vision.synthetic import SyntheticCamera

J = hand.JOINT_INDEX
VIEW_JOINT = {"back": "thumb_tm_abd", "thumb": "thumb_tm_flex"}


def _rms(e) -> float:
    return float(np.sqrt(np.mean(np.square(e))))


def _off_prompt_frames(view: str, n: int, seed: int):
    """``n`` poses whose thumb is off the prompt, measured in ``view``: the labels (n, 25),
    confidences, what they were inverted from (one motion), and the true angles."""
    camera = SyntheticCamera(seed=seed)
    rng = np.random.default_rng(seed)
    joint = VIEW_JOINT[view]
    angles, conf = np.full((n, 25), np.nan), np.zeros((n, 25))
    observations, prompts, truths = no_observations(n), np.zeros((n, 25)), np.zeros((n, 25))
    for i in range(n):
        prompt, truth = thumb_off_prompt(rng)
        truths[i], prompts[i] = truth, prompt
        result = measure(camera.capture(truth, view, exact=True).image, view, prompt=prompt)
        if joint in result.angles:
            angles[i, J[joint]] = result.angles[joint]
            conf[i, J[joint]] = result.confidence[joint]
            observations[i] = {joint: result.observations[joint]}
    return angles, conf, Leaning(observations, prompts, np.zeros(n, np.int64)), truths


def _exact(truth: np.ndarray) -> GloveReading:
    """A glove that reads the true angles, and knows it (variance 0)."""
    return GloveReading(truth, np.zeros_like(truth))


@pytest.mark.parametrize(("view", "at_most"), [("back", 0.25), ("thumb", 0.7)])
def test_a_tm_label_inverted_again_at_a_glove_that_reads_the_other_angle_is_closer(
    view, at_most
):
    joint = VIEW_JOINT[view]
    angles, conf, leaning, truth = _off_prompt_frames(view, 24, seed=41)
    measured = np.isfinite(angles[:, J[joint]])
    assert measured.sum() >= 12
    before = np.degrees(angles[measured, J[joint]] - truth[measured, J[joint]])
    step = relabel(angles, conf, leaning, _exact(truth))
    after = np.degrees(step.angles[measured, J[joint]] - truth[measured, J[joint]])
    assert _rms(after) <= at_most * _rms(before), (_rms(before), _rms(after))
    assert step.count == measured.sum() and step.moved_rad > 0
    # the prompt was found off by about the user's 6° of wander (the reading has variance 0)
    other = "thumb_tm_flex" if joint == "thumb_tm_abd" else "thumb_tm_abd"
    assert 3.0 <= np.degrees(step.prompt_off_rad[f"{other}@0"]) <= 9.0
    # the labels it does not lean on, and the input, are left as they were
    others = [k for k in range(25) if k != J[joint]]
    np.testing.assert_array_equal(step.angles[:, others], angles[:, others])
    assert np.isnan(angles[~measured, J[joint]]).all()


def test_relabel_leaves_what_it_cannot_weigh_and_keeps_the_glove_reading_in_range():
    angles, conf, leaning, truth = _off_prompt_frames("back", 6, seed=42)
    k = J["thumb_tm_abd"]
    labelled = [i for i in range(6) if np.isfinite(angles[i, k])]
    assert len(labelled) >= 3
    a, b, c = labelled[:3]
    leaning.observations[b] = {}  # a frame stored before observations were kept
    leaning.prompts[c] = np.nan  # ... or before prompts were
    glove = _exact(truth)
    glove.angles_rad[:, J["thumb_tm_flex"]] = 40.0  # a map far outside the joint's range (rad)
    step = relabel(angles, conf, leaning, glove)
    expected, _ = invert("thumb_tm_abd", leaning.observations[a]["thumb_tm_abd"],
                         hand.JOINT_BY_NAME["thumb_tm_flex"].upper)  # fmt: skip
    assert step.angles[a, k] == pytest.approx(expected)
    assert step.angles[b, k] == angles[b, k] and step.angles[c, k] == angles[c, k]
    # a reading whose variance nothing tells: the vision's labels stand
    unknown = GloveReading(truth, np.full_like(truth, np.inf))
    np.testing.assert_array_equal(relabel(angles, conf, leaning, unknown).angles, angles)


def test_an_abduction_the_hand_cannot_show_at_the_flexion_loses_its_confidence():
    angles = np.full((1, 25), np.nan)
    angles[0, J["thumb_tm_abd"]] = 0.5
    conf = np.zeros((1, 25))
    conf[0, J["thumb_tm_abd"]] = 0.9
    observations = no_observations(1)
    observations[0] = {"thumb_tm_abd": [3.0]}  # 172° between the metacarpals: no hand shows it
    leaning = Leaning(observations, np.zeros((1, 25)), np.zeros(1, np.int64))
    glove = np.zeros((1, 25))
    glove[0, J["thumb_tm_flex"]] = 0.3  # the glove reads the flexion off the prompt's 0
    step = relabel(angles, conf, leaning, _exact(glove))
    assert step.count == 1
    assert step.confidence[0, J["thumb_tm_abd"]] == OUTSIDE_TM_ABD_CONFIDENCE
    assert conf[0, J["thumb_tm_abd"]] == 0.9  # the input is not changed


def test_the_prompt_and_the_glove_are_weighed_by_inverse_variance():
    rng = np.random.default_rng(5)
    truth = rng.uniform(0, 1, 4000)
    prompt = truth + rng.normal(0, 0.08, truth.size)  # the user off the prompt by 0.08 rad
    glove = truth + rng.normal(0, 0.05, truth.size)  # the reading off by 0.05 rad, and it says so
    found = prompt_var(prompt, glove, np.full(truth.size, 0.05**2))
    assert np.sqrt(found) == pytest.approx(0.08, rel=0.05)
    fused = np.array([leaned_on(p, found, g, 0.05**2) for p, g in zip(prompt, glove, strict=True)])
    # better than either, as two independent estimates combined should be: 1/√(1/.08² + 1/.05²)
    assert _rms(fused - truth) == pytest.approx(0.0424, rel=0.05)
    # nothing off in the prompt, or a reading that knows nothing: the prompt
    assert leaned_on(0.3, 0.0, 0.5, 0.01) == 0.3
    assert prompt_var(prompt, prompt, np.full(truth.size, 0.01)) == 0.0


def test_a_fit_learns_the_wander_only_where_the_prompt_holds_the_angle_still():
    # a motion that holds the angle: the sensors see all of the wander
    assert learned_var(0.01, 0.0) == pytest.approx(0.01)
    # one that sweeps it 3× wider than the wander: a tenth of its variance is told apart
    assert learned_var(0.01, 0.09) == pytest.approx(0.001)
    assert learned_var(0.0, 0.0) == 0.0
    # measured: a wander regressed on the angle the sensors see over a sweeping prompt
    rng = np.random.default_rng(9)
    prompt = rng.uniform(-0.5, 0.5, 20000)
    wander = rng.normal(0, 0.1, prompt.size)
    seen = prompt + wander
    slope = np.cov(wander, seen)[0, 1] / np.var(seen)
    told = np.var(slope * (seen - seen.mean()))
    assert told == pytest.approx(learned_var(0.01, float(np.var(prompt))), rel=0.05)


def _posterior(x, y, w, precision):
    """A Gaussian posterior of a map ``x @ theta`` under the prior N(0, I)."""
    a = np.eye(x.shape[1]) + precision * (x * w[:, None]).T @ x
    cov = np.linalg.inv(a)
    return cov, cov @ (precision * x.T @ (w * y))


def test_how_far_a_map_carries_is_told_by_holding_out_each_motion_exactly():
    rng = np.random.default_rng(7)
    n, noise, offset = 600, 0.02, 0.05
    motion = np.repeat([0, 1, 2], n // 3)
    x = np.c_[np.ones(n), rng.normal(size=(n, 2))]
    w = rng.uniform(0.3, 1.0, n)
    # a label of weight w has noise σ/√w, as the fit models it
    y = x @ np.array([0.3, 0.5, -0.2]) + rng.normal(0, noise, n) / np.sqrt(w)
    y[motion == 2] += offset  # the map does not carry to the third motion as between two
    precision = 1 / noise**2
    cov, theta = _posterior(x, y, w, precision)
    post = JointPosterior(x, np.arange(n), w, cov, precision, theta, noise)
    expected_sq, weight = 0.0, 0.0
    for k in range(3):
        keep = motion != k
        _, theta_k = _posterior(x[keep], y[keep], w[keep], precision)
        e = y[~keep] - x[~keep] @ theta_k
        expected_sq += float(w[~keep] @ (e * e))
        weight += float(w[~keep].sum())
    found = transfer_var(post, y, motion)
    assert found == pytest.approx((expected_sq - noise**2 * n) / weight)  # the exact update
    # the planted offset, seen from every side: held out, the third motion is off by all of
    # it (the map learned from the other two), each of the others by half (the map then
    # learned from one motion with it and one without)
    assert np.sqrt(found) == pytest.approx(offset * np.sqrt((1 + 1 / 4 + 1 / 4) / 3), rel=0.15)
    # ... and nothing planted, nothing found beyond the noise
    flat = y.copy()
    flat[motion == 2] -= offset
    cov0, theta0 = _posterior(x, flat, w, precision)
    post0 = JointPosterior(x, np.arange(n), w, cov0, precision, theta0, noise)
    assert np.sqrt(transfer_var(post0, flat, motion)) < 0.2 * offset
    # one motion alone tells nothing; nor does a posterior without its mean
    assert transfer_var(post, y, np.zeros(n, np.int64)) == np.inf
    bare = JointPosterior(x, np.arange(n), w, cov, precision)
    assert transfer_var(bare, y, motion) == np.inf


def test_a_malformed_observation_is_left_alone_not_a_crash():
    angles = np.full((5, 25), np.nan)
    angles[:, J["thumb_tm_flex"]] = 0.3
    conf = np.ones((5, 25))
    observations = no_observations(5)
    for i, bad in enumerate(([0.1, 0.2], [0.0, 1.0, 0.0, 0.5], [float("nan")] * 3, "abc",
                             [None, 1, 2])):  # fmt: skip
        observations[i] = {"thumb_tm_flex": bad}
    leaning = Leaning(observations, np.zeros((5, 25)), np.zeros(5, np.int64))
    assert not leaning.any()
    step = relabel(angles, conf, leaning, _exact(np.full((5, 25), 0.2)))
    assert step.count == 0
    np.testing.assert_array_equal(step.angles, angles)


def test_the_session_is_fitted_again_once_after_the_relabelling():
    angles, conf, leaning, truth = _off_prompt_frames("back", 4, seed=43)
    seen = []

    def fit(a, c):
        seen.append(a.copy())
        return len(seen)

    result, step = refit_with_relabelling(angles, conf, leaning, fit,
                                          glove_of=lambda _: _exact(truth))  # fmt: skip
    assert result == 2 and step is not None and step.count >= 1
    np.testing.assert_array_equal(seen[0], angles)
    np.testing.assert_array_equal(seen[1], step.angles)
    # no observation to invert again: fitted once
    seen.clear()
    bare = Leaning(no_observations(4), leaning.prompts, leaning.motion)
    result, step = refit_with_relabelling(angles, conf, bare, fit,
                                          glove_of=lambda _: _exact(truth))  # fmt: skip
    assert result == 1 and step is None


def test_a_video_frame_keeps_what_its_tm_label_was_inverted_from_on_disk():
    """The vision's observation and prompt travel with the frame's label into the session
    file and back into the fitter's rows."""
    from handeyed.calibration.video import labels_of, measure_frame

    camera = SyntheticCamera(seed=44)
    prompt = np.zeros(25)
    prompt[J["thumb_tm_abd"]] = np.radians(30)
    label = measure_frame(camera.capture(prompt, "back", t_ns=5, exact=True), prompt)
    assert label.skipped is None and "thumb_tm_abd" in label.observations
    assert label.prompt == tuple(prompt)
    read = labels_of([label.to_json()])
    assert read.observations[0] == label.observations
    np.testing.assert_array_equal(read.prompts[0], prompt)
    assert read.motion[0] == -1  # a motion is the session's to say (session_track)
    # a frame stored before these were kept reads as none
    old = {k: v for k, v in label.to_json().items() if k not in ("observations", "prompt")}
    again = labels_of([old])
    assert again.observations[0] == {} and np.isnan(again.prompts[0]).all()
