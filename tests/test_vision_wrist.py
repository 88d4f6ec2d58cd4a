"""The wrist: the cuff bent with the wrist's pitch and yaw, its two markers, and the labels the
vision measures from them (handeyed/hand.py forearm_frame, vision/layout.py, identify.py
find_cuff, features.py, wrist.py; the views side_wrist and back_wrist).

Stated, on frames of the synthetic renderer over a grid across each angle's range of motion
(pitch −70…60° every 20° exact and every 10° held, yaw −20…30° every 10° exact and every 5°
held; the other wrist angle −10° or 15° off level when exact):

* rendered exactly: pitch (side_wrist) and yaw (back_wrist) within 0.5° (measured: pitch
  median 0.16°, max 0.23°; yaw median 0.02°, max 0.06°);
* held by the synthetic user (2.5° hand turn per axis, 4 mm, 3° per joint): pitch median
  <= 1.5°, max <= 4.5° (measured median 0.72°, max 2.06°; on 80 random pitches, median
  0.77°, max 4.2°: a forearm turned sideways looks like a little pitch from a view leaning
  toward the back of the hand); yaw median <= 0.8°, max <= 2.5° (measured median 0.12°, max
  0.94°); at least 85% of the frames labelled (measured all);
* the cuff markers are found with the prompt 30° away from the truth (a user lagging a wrist
  bend), and frames with them hidden are skipped with the reason.
"""

from __future__ import annotations

import numpy as np
import pytest

from handeyed import hand
from handeyed.calibration.video import measure_frame
from handeyed.vision.layout import CUFF_MARKER_AT, CUFF_MARKERS, MARKER_NAMES, hand_geometry
from handeyed.vision.pipeline import measure
from handeyed.vision.render import MARKER_ID0
from handeyed.vision.synthetic import GLOVE_ALBEDO, SyntheticCamera
from handeyed.vision.views import VIEWS

J = hand.JOINT_INDEX
#: (view, the wrist joint it measures)
WRIST_VIEWS = (("side_wrist", "wrist_pitch"), ("back_wrist", "wrist_yaw"))


def _wrist(pitch_deg: float, yaw_deg: float) -> np.ndarray:
    a = np.zeros(len(hand.JOINT_NAMES))
    a[J["wrist_pitch"]], a[J["wrist_yaw"]] = np.radians([pitch_deg, yaw_deg])
    return a


def _pose(joint: str, along: float, across: float) -> np.ndarray:
    return _wrist(along, across) if joint == "wrist_pitch" else _wrist(across, along)


def _grid(joint: str, step: float) -> np.ndarray:
    j = hand.JOINT_BY_NAME[joint]
    return np.arange(np.degrees(j.lower), np.degrees(j.upper) + 1e-9, step)


@pytest.fixture(scope="module")
def sweeps():
    """Per view: (errors of the exact renders, errors of the held ones, held frames), degrees."""
    out = {}
    for k, (view, joint) in enumerate(WRIST_VIEWS):
        camera = SyntheticCamera(seed=70 + k)
        step = 20.0 if joint == "wrist_pitch" else 10.0
        exact = []
        for i, along in enumerate(_grid(joint, step)):
            across = (-10.0, 15.0)[i % 2]
            frame = camera.capture(_pose(joint, along, across), view, exact=True)
            result = camera.measure(frame)
            exact.append(np.degrees(result.angles[joint] - frame.truth[J[joint]]))
        held, frames = [], 0
        for along in _grid(joint, step / 2):
            frame = camera.capture(_pose(joint, along, 0.0), view)
            frames += 1
            result = camera.measure(frame)
            if joint in result.angles:
                held.append(np.degrees(result.angles[joint] - frame.truth[J[joint]]))
                assert 0.2 < result.confidence[joint] <= 1.0
            else:
                assert result.unmeasured[joint]  # never without a reason
        out[view] = (np.abs(exact), np.abs(held), frames)
    return out


def test_the_forearm_frame_follows_the_angle_conventions():
    assert np.allclose(hand.forearm_frame(0.0, 0.0), np.eye(3))
    # flexion: the palm bends toward the forearm's front, so in the hand's frame the forearm
    # (toward the elbow, -y) comes out of the palm's side (-z); yaw toward the thumb (+x) puts
    # the forearm on the thumb's side behind the wrist
    assert (-hand.forearm_frame(np.radians(40.0), 0.0)[:, 1])[2] < -0.6
    assert (-hand.forearm_frame(0.0, np.radians(20.0))[:, 1])[0] > 0.3
    pitch, yaw = np.meshgrid(
        np.radians(_grid("wrist_pitch", 10.0)), np.radians(_grid("wrist_yaw", 10.0))
    )
    frames = hand.forearm_frame(pitch, yaw)
    assert frames.shape == (*pitch.shape, 3, 3)
    assert np.allclose(frames @ np.swapaxes(frames, -1, -2), np.eye(3))
    for p, y, f in zip(pitch.ravel(), yaw.ravel(), frames.reshape(-1, 3, 3), strict=True):
        assert np.allclose(hand.wrist_angles(f[:, 1]), (p, y))


def test_the_cuff_bends_with_the_wrist_and_carries_its_markers():
    flat = hand_geometry(_wrist(0, 0), side="right")
    bent = hand_geometry(_wrist(45, -15), side="right")
    cuff = flat.cap_part.index("cuff")
    axis = bent.cap_b[cuff] - bent.cap_a[cuff]
    assert np.allclose(
        axis / np.linalg.norm(axis), -hand.forearm_frame(np.radians(45), np.radians(-15))[:, 1]
    )
    # the hand itself does not move: the hand frame moves with the hand
    assert np.allclose(np.delete(flat.cap_a, cuff, 0), np.delete(bent.cap_a, cuff, 0))
    pos = {n: flat.marker_pos[MARKER_NAMES.index(n)] for n in CUFF_MARKERS}
    behind = [-pos[n][1] / 185.0 for n in CUFF_MARKERS]
    assert behind == pytest.approx(list(CUFF_MARKER_AT), abs=1e-9)
    assert all(pos[n][0] > 0 and pos[n][2] > 0 for n in CUFF_MARKERS)  # back, toward the thumb
    left = hand_geometry(_wrist(45, -15), side="left")
    assert np.allclose(left.marker_pos, bent.marker_pos * [-1.0, 1.0, 1.0])


def test_the_views_measure_the_wrist():
    # the wrist alone: the fingers' labels of a fast-bending wrist biased the latency estimate
    assert VIEWS["side_wrist"].measures == ("wrist_pitch",)
    assert VIEWS["back_wrist"].measures == ("wrist_yaw",)
    # the fingers' views do not: their cuff markers are seen too obliquely or not at all
    assert not {"wrist_pitch", "wrist_yaw"} & {j for v in ("back", "side_radial", "side_ulnar")
                                               for j in VIEWS[v].measures}  # fmt: skip


@pytest.mark.parametrize(
    ("view", "median", "worst"), [("side_wrist", 1.5, 4.5), ("back_wrist", 0.8, 2.5)]
)
def test_wrist_angles_are_within_the_stated_errors(sweeps, view, median, worst):
    exact, held, frames = sweeps[view]
    assert exact.max() <= 0.5, exact
    assert np.median(held) <= median and held.max() <= worst, held
    assert len(held) >= 0.85 * frames


@pytest.mark.parametrize(("view", "joint"), WRIST_VIEWS)
def test_the_cuff_is_found_when_the_user_lags_the_prompt(view, joint):
    camera = SyntheticCamera(seed=5)
    truth = _pose(joint, 25.0 if joint == "wrist_yaw" else 40.0, 0.0)
    frame = camera.capture(truth, view, exact=True)
    for lag in (-30.0, 30.0):
        prompt = truth.copy()
        prompt[J[joint]] += np.radians(lag)
        result = measure(frame.image, view, prompt=prompt)
        assert np.degrees(abs(result.angles[joint] - truth[J[joint]])) < 1.0


@pytest.mark.parametrize(("view", "joint"), WRIST_VIEWS)
def test_a_left_hand_measures_the_same_angles(view, joint):
    camera = SyntheticCamera(seed=6)
    truth = _pose(joint, -20.0, 5.0)
    frame = camera.capture(truth, view, hand="left", exact=True)
    result = measure(frame.image, view, hand="left", prompt=frame.prompt)
    assert np.degrees(abs(result.angles[joint] - truth[J[joint]])) < 0.5


def _without_cuff_markers(frame) -> np.ndarray:
    """The frame with the cuff's markers painted over in the cuff's fabric colour."""
    import cv2

    ids = frame.render.ids
    hidden = np.zeros(ids.shape, np.uint8)
    for name in CUFF_MARKERS:
        hidden |= (ids == MARKER_ID0 + MARKER_NAMES.index(name)).astype(np.uint8)
    hidden = cv2.dilate(hidden, np.ones((5, 5), np.uint8)).astype(bool)
    image = frame.image.copy()
    image[hidden] = GLOVE_ALBEDO["cuff"]
    return image


@pytest.mark.parametrize(("view", "joint"), WRIST_VIEWS)
def test_frames_with_the_cuff_markers_hidden_are_skipped_with_the_reason(view, joint):
    from dataclasses import replace

    camera = SyntheticCamera(seed=8)
    frame = camera.capture(_pose(joint, 10.0, 0.0), view)
    covered = replace(frame, image=_without_cuff_markers(frame))
    result = measure(covered.image, view, prompt=frame.prompt)
    assert joint not in result.angles
    assert "cuff_distal" in result.unmeasured[joint] and "not found" in result.unmeasured[joint]
    # in a video session the frame keeps its other labels (side_wrist: the fingers') and says
    # why the wrist has none; a frame of a view that measures the wrist alone is skipped and
    # counted as unmeasured
    label = measure_frame(covered, frame.prompt)
    assert joint not in label.angles and "cuff_distal" in label.unmeasured[joint]
    if VIEWS[view].measures == (joint,):
        assert label.skipped == "unmeasured" and not label.angles
    else:
        assert label.skipped is None and label.angles
    # the same frame with the markers in place is a label
    assert joint in measure_frame(frame, frame.prompt).angles
