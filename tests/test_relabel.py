"""A video frame's thumb TM labels, inverted again at the glove's reading of the other TM angle
(handeyed/calibration/relabel.py).

Stated, on frames of the synthetic renderer with the thumb 6° (σ) off the prompt in each TM
angle and the glove reading the true angles: the back view's abduction RMS falls to at most a
quarter (measured 6.1° → 0.8°, 14 frames labelled of 24), the thumb view's flexion to at most
70 % (measured 4.9° → 2.7°, 23 of 24; what remains is the view's own error, the metacarpal's
line back-projected at the prompt's depth).
"""

from __future__ import annotations

import numpy as np
import pytest

from handeyed import hand
from handeyed.calibration.pairing import no_observations
from handeyed.calibration.relabel import (
    OUTSIDE_CONFIDENCE,
    invert,
    refit_with_relabelling,
    relabel,
)
from handeyed.vision.pipeline import measure
from handeyed.vision.synthetic import SyntheticCamera

J = hand.JOINT_INDEX
VIEW_JOINT = {"back": "thumb_tm_abd", "thumb": "thumb_tm_flex"}


def _rms(e) -> float:
    return float(np.sqrt(np.mean(np.square(e))))


def _off_prompt_frames(view: str, n: int, seed: int):
    """``n`` poses whose thumb is off the prompt, measured in ``view``: the labels (n, 25),
    confidences, observations, and the true angles."""
    camera = SyntheticCamera(seed=seed)
    rng = np.random.default_rng(seed)
    joint = VIEW_JOINT[view]
    angles, conf = np.full((n, 25), np.nan), np.zeros((n, 25))
    observations, truths = no_observations(n), np.zeros((n, 25))
    for i in range(n):
        prompt = np.zeros(25)
        prompt[J["thumb_tm_flex"]] = np.radians(rng.uniform(0, 40))
        prompt[J["thumb_tm_abd"]] = np.radians(rng.uniform(10, 50))
        prompt[J["thumb_mcp"]] = np.radians(rng.uniform(0, 30))
        prompt[J["thumb_ip"]] = np.radians(rng.uniform(0, 30))
        truth = prompt.copy()
        truth[J["thumb_tm_flex"]] += np.radians(rng.normal(0, 6))
        truth[J["thumb_tm_abd"]] += np.radians(rng.normal(0, 6))
        truths[i] = truth = hand.clip_to_range(truth)
        result = measure(camera.capture(truth, view, exact=True).image, view, prompt=prompt)
        if joint in result.angles:
            angles[i, J[joint]] = result.angles[joint]
            conf[i, J[joint]] = result.confidence[joint]
            observations[i] = {joint: result.observations[joint]}
    return angles, conf, observations, truths


@pytest.mark.parametrize(("view", "at_most"), [("back", 0.25), ("thumb", 0.7)])
def test_a_tm_label_inverted_again_at_the_glove_reading_of_the_other_angle_is_closer(
    view, at_most
):
    joint = VIEW_JOINT[view]
    angles, conf, observations, truth = _off_prompt_frames(view, 24, seed=41)
    measured = np.isfinite(angles[:, J[joint]])
    assert measured.sum() >= 12
    before = np.degrees(angles[measured, J[joint]] - truth[measured, J[joint]])
    step = relabel(angles, conf, observations, glove_rad=truth)
    after = np.degrees(step.angles[measured, J[joint]] - truth[measured, J[joint]])
    assert _rms(after) <= at_most * _rms(before), (_rms(before), _rms(after))
    assert step.count == measured.sum() and step.moved_rad > 0
    # the labels it does not lean on, and the input, are left as they were
    others = [k for k in range(25) if k != J[joint]]
    np.testing.assert_array_equal(step.angles[:, others], angles[:, others])
    assert np.isnan(angles[~measured, J[joint]]).all()


def test_relabel_leaves_rows_without_an_observation_and_keeps_the_glove_reading_in_range():
    angles, conf, observations, truth = _off_prompt_frames("back", 3, seed=42)
    observations[1] = {}  # a frame stored before observations were kept
    angles[2, J["thumb_tm_abd"]] = np.nan  # an observation without a label is not one
    wild = truth.copy()
    wild[:, J["thumb_tm_flex"]] = 40.0  # a map far outside the joint's range (radians)
    step = relabel(angles, conf, observations, glove_rad=wild)
    upper = hand.JOINT_BY_NAME["thumb_tm_flex"].upper
    if np.isfinite(angles[0, J["thumb_tm_abd"]]):
        expected, _ = invert("thumb_tm_abd", observations[0]["thumb_tm_abd"], upper)
        assert step.angles[0, J["thumb_tm_abd"]] == pytest.approx(expected)
    assert step.angles[1, J["thumb_tm_abd"]] == angles[1, J["thumb_tm_abd"]]
    assert np.isnan(step.angles[2, J["thumb_tm_abd"]])


def test_an_abduction_the_hand_cannot_show_at_the_glove_flexion_loses_its_confidence():
    angles = np.full((1, 25), np.nan)
    angles[0, J["thumb_tm_abd"]] = 0.5
    conf = np.zeros((1, 25))
    conf[0, J["thumb_tm_abd"]] = 0.9
    observations = no_observations(1)
    observations[0] = {"thumb_tm_abd": [3.0]}  # 172° between the metacarpals: no hand shows it
    step = relabel(angles, conf, observations, glove_rad=np.zeros((1, 25)))
    assert step.confidence[0, J["thumb_tm_abd"]] == OUTSIDE_CONFIDENCE
    assert conf[0, J["thumb_tm_abd"]] == 0.9  # the input is not changed


def test_the_session_is_fitted_again_once_after_the_relabelling():
    angles, conf, observations, truth = _off_prompt_frames("back", 4, seed=43)
    seen = []

    def fit(a, c):
        seen.append(a.copy())
        return len(seen)

    result, step = refit_with_relabelling(angles, conf, observations, fit,
                                          glove_of=lambda _: truth)  # fmt: skip
    assert result == 2 and step is not None and step.count >= 1
    np.testing.assert_array_equal(seen[0], angles)
    np.testing.assert_array_equal(seen[1], step.angles)
    # no observation to invert again: fitted once
    seen.clear()
    result, step = refit_with_relabelling(angles, conf, no_observations(4), fit,
                                          glove_of=lambda _: truth)  # fmt: skip
    assert result == 1 and step is None
