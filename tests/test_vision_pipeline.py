"""The vision pipeline on synthetic captures with known truth (paper §6, DESIGN §5).

Stated errors, on well-presented views (:func:`handeyed.vision.poses.well_presented`) held
imperfectly by the synthetic user, for labels with confidence >= 0.3:

* marker centroids: within 1 px of the true centroid of the visible marker pixels;
* side views: PIP RMS <= 3°, MCP RMS <= 5°, DIP RMS <= 5°;
* back view: long-finger abduction RMS <= 1.5°, thumb TM abduction RMS <= 6°;
* thumb view: thumb MCP RMS <= 2°, IP RMS <= 3°, TM flexion RMS <= 5°.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from handeyed import hand
from handeyed.errors import VisionError
from handeyed.poses import named_pose, well_presented
from handeyed.vision.identify import expected_layout
from handeyed.vision.pipeline import measure
from handeyed.vision.render import MARKER_ID0
from handeyed.vision.result import VisionResult
from handeyed.vision.synthetic import SyntheticCamera
from handeyed.vision.views import VIEWS

CONFIDENT = 0.3
N_PER_VIEW = 12


@pytest.fixture(scope="module")
def captures():
    camera = SyntheticCamera(seed=404)
    rng = np.random.default_rng(404)
    out = []
    for view in VIEWS:
        for _ in range(N_PER_VIEW):
            frame = camera.capture(well_presented(view, rng), view)
            out.append((frame, camera.measure(frame)))
    return out


def _errors_deg(pairs, joints):
    errs = []
    for frame, result in pairs:
        for j in joints:
            if j in result.angles and result.confidence[j] >= CONFIDENT:
                errs.append(np.degrees(result.angles[j] - frame.truth[hand.JOINT_INDEX[j]]))
    return np.array(errs)


def _rms(e):
    return float(np.sqrt(np.mean(e**2)))


def test_marker_centroids_are_within_one_pixel(captures):
    checked = wrong = 0
    for frame, result in captures:
        layout = expected_layout(frame.view, prompt=frame.prompt)
        full = np.pi * layout.marker_px**2
        by_name = {m.point: m for m in result.markers}
        for name, m in by_name.items():
            px = frame.render.marker_pixels(name)
            if len(px) < 0.8 * full:
                continue  # partly hidden: its blob centroid is the visible part's
            checked += 1
            err = np.hypot(*(px.mean(0) - [m.x_px, m.y_px]))
            wrong += err > 1.0
    assert checked > 300
    assert wrong <= 0.01 * checked


@pytest.mark.parametrize(
    ("view", "joints", "bound"),
    [
        ("side", [f"{f}_pip" for f in hand.LONG_FINGERS], 3.0),
        ("side", [f"{f}_mcp" for f in hand.LONG_FINGERS], 5.0),
        ("side", [f"{f}_dip" for f in hand.LONG_FINGERS], 5.0),
        ("back", [f"{f}_abd" for f in hand.LONG_FINGERS], 1.5),
        ("back", ["thumb_tm_abd"], 6.0),
        ("thumb", ["thumb_mcp"], 2.0),
        ("thumb", ["thumb_ip"], 3.0),
        ("thumb", ["thumb_tm_flex"], 5.0),
    ],
)
def test_angles_are_within_the_stated_errors(captures, view, joints, bound):
    pairs = [(f, r) for f, r in captures if f.view == view or f.view.startswith(f"{view}_r")
             or f.view.startswith(f"{view}_u")]  # fmt: skip
    e = _errors_deg(pairs, joints)
    assert len(e) >= 0.5 * len(pairs) * len(joints) / (2 if view == "side" else 1)
    assert _rms(e) <= bound, f"{joints}: RMS {_rms(e):.2f}° > {bound}°"


def test_the_pipeline_beats_guessing_the_prompt_on_what_it_measures_best(captures):
    pairs = [(f, r) for f, r in captures if f.view == "back"]
    joints = [f"{f}_abd" for f in hand.LONG_FINGERS]
    vision = _errors_deg(pairs, joints)
    prompt = np.array([np.degrees(f.prompt - f.truth)[hand.JOINT_INDEX[j]]
                       for f, _ in pairs for j in joints])  # fmt: skip
    assert _rms(vision) < 0.6 * _rms(prompt)


def test_every_joint_of_the_view_is_measured_or_explained(captures):
    for frame, result in captures:
        wanted = set(VIEWS[frame.view].measures)
        assert set(result.angles) | set(result.unmeasured) == wanted
        assert not set(result.angles) & set(result.unmeasured)
        assert all(0.0 <= c <= 1.0 for c in result.confidence.values())
        assert all(isinstance(r, str) and r for r in result.unmeasured.values())


def test_a_perfectly_held_pose_is_measured_to_a_degree():
    camera = SyntheticCamera(seed=9)
    a = np.zeros(25)
    for f in hand.LONG_FINGERS:
        a[hand.JOINT_INDEX[f"{f}_mcp"]] = np.radians(25)
        a[hand.JOINT_INDEX[f"{f}_pip"]] = np.radians(35)
        a[hand.JOINT_INDEX[f"{f}_dip"]] = np.radians(20)
    frame = camera.capture(a, "side_radial", exact=True)
    result = camera.measure(frame)
    for joint in ("index_mcp", "index_pip", "index_dip", "middle_pip", "middle_dip"):
        assert np.degrees(abs(result.angles[joint] - a[hand.JOINT_INDEX[joint]])) < 1.0, joint


def test_link_lengths_and_fingertips_from_the_back_view():
    camera = SyntheticCamera(seed=5)
    frame = camera.capture(np.zeros(25), "back", exact=True)
    result = camera.measure(frame)
    for f in hand.LONG_FINGERS:
        links = np.array(hand.LINK_LENGTHS[f][1:])
        true = links / links.sum()
        got = np.array([result.link_lengths[f"{f}_{k}"] for k in ("proximal", "middle", "distal")])
        assert got.sum() == pytest.approx(1.0)
        assert np.abs(got - true).max() < 0.06, f
        assert f in result.fingertip
    # The tip found lies past the nail marker, on the finger's end.
    tip = np.array(result.fingertip["middle"])
    nail = next(m for m in result.markers if m.point == "middle_nail")
    assert tip[1] < nail.y_px - 5  # fingers point up in the back view


def test_occlusion_in_a_fist_is_reported_not_guessed():
    camera = SyntheticCamera(seed=3)
    frame = camera.capture(named_pose("power_grasp"), "side_radial")
    hidden = [n for n in range(19) if not (frame.render.ids == MARKER_ID0 + n).any()]
    assert hidden  # fingers hide markers in a fist
    result = camera.measure(frame)
    assert result.unmeasured
    assert all("marker" in why for why in result.unmeasured.values())
    assert len(result.angles) < len(VIEWS["side_radial"].measures)


def test_heavy_noise_and_blur_degrade_gracefully():
    camera = SyntheticCamera(seed=8, noise=9.0, blur=1.4)
    rng = np.random.default_rng(8)
    errs = []
    for _ in range(4):
        frame = camera.capture(well_presented("back", rng), "back")
        result = camera.measure(frame)
        errs += [np.degrees(result.angles[j] - frame.truth[hand.JOINT_INDEX[j]])
                 for j in result.angles if j != "thumb_tm_abd"]  # fmt: skip
    assert len(errs) >= 12
    assert _rms(np.array(errs)) < 4.0


def test_left_hand():
    camera = SyntheticCamera(seed=12)
    rng = np.random.default_rng(12)
    for view, joint in (("back", "index_abd"), ("side_radial", "index_pip")):
        frame = camera.capture(well_presented(view, rng), view, hand="left")
        result = camera.measure(frame)
        err = np.degrees(result.angles[joint] - frame.truth[hand.JOINT_INDEX[joint]])
        assert abs(err) < 4.0


def test_a_frame_without_a_hand_is_a_clear_error():
    camera = SyntheticCamera(seed=1)
    background = camera._background().astype(np.uint8)
    with pytest.raises(VisionError, match="no marker found"):
        measure(background, "back")


def test_markers_of_the_wrong_colours_are_a_clear_error():
    camera = SyntheticCamera(seed=2)
    frame = camera.capture(np.zeros(25), "back")
    image = frame.image.copy()
    image[frame.render.ids >= MARKER_ID0] = (200, 40, 200)  # magenta stickers
    with pytest.raises(VisionError, match="no marker found"):
        measure(image, "back")


def test_coloured_blobs_that_fit_no_layout_are_a_clear_error():
    import cv2

    image = np.full((480, 640, 3), 160, np.uint8)
    for x, y in ((20, 20), (620, 20), (20, 460), (620, 460)):
        cv2.circle(image, (x, y), 7, (40, 35, 215), -1)
    with pytest.raises(VisionError, match="none matches the marker layout"):
        measure(image, "back")


@pytest.mark.parametrize(
    ("image", "view", "message"),
    [
        (np.zeros((0, 0, 3), np.uint8), "back", "empty"),
        (np.zeros((480, 640), np.uint8), "back", "H×W×3"),
        (np.zeros((480, 640, 3), np.uint8), "front", "unknown view"),
    ],
)
def test_bad_input_is_a_clear_error(image, view, message):
    with pytest.raises(VisionError, match=message):
        measure(image, view)
    with pytest.raises(VisionError, match="right' or 'left"):
        measure(np.zeros((480, 640, 3), np.uint8), "back", hand="both")


def test_result_json_round_trip(captures):
    _, result = captures[0]
    text = result.to_json()
    assert json.loads(text)["view"] == result.view
    assert VisionResult.from_json(text) == result
