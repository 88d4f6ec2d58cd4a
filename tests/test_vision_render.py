"""The pinhole camera, the views, the capsule renderer (prompt, live view, PNG files)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from handeyed import hand
from handeyed.errors import VisionError
from handeyed.vision.camera import PinholeCamera
from handeyed.vision.layout import MARKER_NAMES, hand_geometry
from handeyed.vision.render import render_geometry, render_live, render_prompt, save_png
from handeyed.vision.views import VIEWS, camera_for


def test_look_at_projects_the_target_to_the_image_centre_and_back():
    cam = PinholeCamera.look_at(np.array([0.0, 0.0, 500.0]), np.zeros(3), np.array([0, 1.0, 0]))
    uv, z = cam.project(np.zeros((1, 3)))
    np.testing.assert_allclose(uv[0], [320, 240])
    assert z[0] == pytest.approx(500)
    # +y (up in the world) is up in the image (smaller row)
    assert cam.project(np.array([[0.0, 10.0, 0.0]]))[0][0, 1] < 240
    pts = np.array([[10.0, -20.0, 5.0], [-30.0, 12.0, -8.0]])
    uv, _ = cam.project(pts)
    back = cam.backproject_to_plane(uv, np.array([0, 0, 1.0]), pts[0])
    np.testing.assert_allclose(back[0], pts[0], atol=1e-9)
    with pytest.raises(ValueError):
        PinholeCamera.look_at(np.zeros(3), np.array([0, 1.0, 0]), np.array([0, 1.0, 0]))


def test_every_view_sees_the_whole_palm():
    for name in VIEWS:
        cam = camera_for(name)
        pts = hand.forward_kinematics(np.zeros(25), hand_length=185.0)
        uv, z = cam.project(np.array([pts[p] for p in ("wrist", "index_mcp", "pinky_mcp")]))
        assert (z > 0).all()
        assert ((uv >= 0) & (uv < [640, 480])).all(), name


def test_id_buffer_centroids_sit_on_the_projected_markers():
    geom = hand_geometry(np.zeros(25))
    cam = camera_for("back")
    out = render_geometry(geom, cam, albedo=(90, 90, 90), background=(160, 160, 160))
    uv, _ = cam.project(geom.marker_pos)
    seen = 0
    for k, name in enumerate(MARKER_NAMES):
        px = out.marker_pixels(name)
        if len(px) > 60:
            seen += 1
            assert np.hypot(*(px.mean(0) - uv[k])) < 1.0, name
    assert seen >= 18  # the flat hand from the back shows nearly every marker


def test_prompt_is_an_image_of_the_pose():
    flat = render_prompt(np.zeros(25), "side_radial")
    fist = render_prompt(hand.clip_to_range(np.radians(np.full(25, 80.0))), "side_radial")
    assert flat.shape == (480, 640, 3) and flat.dtype == np.uint8
    background = np.all(flat == flat[0, 0], axis=2)
    assert 0.03 < 1 - background.mean() < 0.6  # a hand, not an empty or full frame
    assert (np.any(flat != fist, axis=2)).mean() > 0.02


def test_left_hand_is_the_mirror_image_of_the_right():
    a = np.radians(np.linspace(0, 40, 25))
    right = render_prompt(a, "back", hand="right")
    left = render_prompt(a, "back", hand="left")
    same = np.all(np.abs(left.astype(int) - right[:, ::-1].astype(int)) <= 12, axis=2)
    assert same.mean() > 0.97


def test_live_view_puts_the_skeleton_beside_the_frame():
    frame = np.full((240, 320, 3), 90, np.uint8)
    out = render_live(frame, np.zeros(25), "back")
    assert out.shape == (240, 640, 3)
    np.testing.assert_array_equal(out[:, :320], frame)
    with pytest.raises(VisionError):
        render_live(np.zeros((0, 0, 3), np.uint8), np.zeros(25), "back")


def test_png_round_trip_and_clear_error(tmp_path):
    img = render_prompt(np.zeros(25), "thumb", width=320, height=240)
    path = save_png(tmp_path / "p.png", img)
    np.testing.assert_array_equal(cv2.imread(str(path)), img)
    with pytest.raises(VisionError, match="cannot write PNG"):
        save_png(tmp_path / "missing" / "p.png", img)
