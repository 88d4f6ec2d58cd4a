"""The synthetic camera, the camera sources and ``handeyed render``."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest

from handeyed import cli, hand
from handeyed.errors import VisionError
from handeyed.poses import named_pose
from handeyed.vision.layout import MARKER_NAMES
from handeyed.vision.render import MARKER_ID0
from handeyed.vision.sources import FolderSource, OpenCVSource, SyntheticSource, open_source
from handeyed.vision.synthetic import SyntheticCamera


def test_capture_is_a_640x480_bgr_frame_stamped_on_the_glove_clock():
    before = time.time_ns()
    frame = SyntheticCamera(1).capture(np.zeros(25), "back")
    assert frame.image.shape == (480, 640, 3) and frame.image.dtype == np.uint8
    assert before <= frame.t_ns <= time.time_ns()
    assert SyntheticCamera(1).capture(np.zeros(25), "back", t_ns=123).t_ns == 123
    assert SyntheticCamera(1, 320, 240).capture(np.zeros(25), "thumb").image.shape == (240, 320, 3)


def test_the_same_seed_gives_the_same_capture_and_another_seed_does_not():
    a = SyntheticCamera(7).capture(named_pose("pinch"), "side_radial")
    b = SyntheticCamera(7).capture(named_pose("pinch"), "side_radial")
    c = SyntheticCamera(8).capture(named_pose("pinch"), "side_radial")
    np.testing.assert_array_equal(a.image, b.image)
    np.testing.assert_array_equal(a.truth, b.truth)
    assert not np.array_equal(a.image, c.image)


def test_truth_is_what_the_hand_did_not_the_prompt():
    camera = SyntheticCamera(3)
    prompt = named_pose("point")
    devs = []
    for _ in range(5):
        frame = camera.capture(prompt, "back")
        np.testing.assert_array_equal(frame.prompt, prompt)
        assert np.all(frame.truth >= hand.JOINT_LOWER - 1e-12)
        assert np.all(frame.truth <= hand.JOINT_UPPER + 1e-12)
        devs.append(np.degrees(frame.truth - prompt))
    devs = np.concatenate(devs)
    assert 1.0 < np.std(devs) < 5.0  # a few degrees off, as a person holds a pose
    exact = camera.capture(prompt, "back", exact=True)
    np.testing.assert_array_equal(exact.truth, prompt)


def test_fingers_overlapping_hide_markers():
    frame = SyntheticCamera(4).capture(named_pose("fist"), "side_ulnar")
    flat = SyntheticCamera(4).capture(np.zeros(25), "back")

    def visible(f):  # marker indices with at least one pixel on screen
        return [k for k in range(len(MARKER_NAMES)) if (f.render.ids == MARKER_ID0 + k).any()]

    assert len(visible(frame)) < len(visible(flat))


def test_unknown_view_names_the_known_ones():
    with pytest.raises(KeyError, match="side_radial"):
        SyntheticCamera(0).capture(np.zeros(25), "top")


def test_folder_source_reads_images_in_name_order(tmp_path):
    for i, level in enumerate((10, 200, 90)):
        cv2.imwrite(str(tmp_path / f"f{i}.png"), np.full((48, 64, 3), level, np.uint8))
    (tmp_path / "notes.txt").write_text("not an image")
    with FolderSource(tmp_path, view="thumb") as src:
        frames = list(src)
    assert [int(f.image[0, 0, 0]) for f in frames] == [10, 200, 90]
    assert all(f.view == "thumb" for f in frames)
    assert frames[0].t_ns <= frames[1].t_ns <= frames[2].t_ns
    with pytest.raises(VisionError, match="not an image or a folder"):
        FolderSource(tmp_path / "nope")
    with open_source(str(tmp_path / "f1.png"), view="back") as one:  # a single image
        assert [int(f.image[0, 0, 0]) for f in one] == [200]
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(VisionError, match="no images"):
        FolderSource(empty)


def test_opencv_source_plays_a_video_file_and_fails_clearly(tmp_path):
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 48))
    if not writer.isOpened():
        pytest.skip("no MJPG writer in this OpenCV build")
    for level in (30, 220):
        writer.write(np.full((48, 64, 3), level, np.uint8))
    writer.release()
    with open_source(str(path)) as src:
        assert isinstance(src, OpenCVSource)
        frames = list(src)
    assert len(frames) == 2 and frames[1].image.mean() > frames[0].image.mean()
    assert not src.live  # a file is read frame by frame, nothing to drain
    with pytest.raises(VisionError, match="cannot open"):
        OpenCVSource(str(tmp_path / "missing.avi"))
    with pytest.raises(VisionError, match="no such device or file"):
        open_source("/dev/video-unplugged")


def test_synthetic_source_renders_the_subject_at_the_frame_time():
    seen = []

    def subject(t_ns: int) -> np.ndarray:
        seen.append(t_ns)
        return named_pose("spread")

    with open_source("synthetic", view="back", angles=subject, seed=1) as src:
        assert isinstance(src, SyntheticSource)
        frame = src.read()
    assert frame.t_ns == seen[0]
    assert frame.truth is not None
    with pytest.raises(VisionError, match="needs a subject"):
        open_source("synthetic")


def test_render_command_writes_prompt_and_capture_pngs(tmp_path, capsys):
    prompt = tmp_path / "prompt.png"
    assert cli.main(["render", "prompt", "--pose", "fist", "--view", "side_radial",
                     "-o", str(prompt)]) == 0  # fmt: skip
    assert cv2.imread(str(prompt)).shape == (480, 640, 3)
    capture = tmp_path / "capture.png"
    assert cli.main(["render", "capture", "--pose", "spread", "--view", "back", "--seed", "2",
                     "-o", str(capture), "--measure"]) == 0  # fmt: skip
    out = capsys.readouterr().out
    assert cv2.imread(str(capture)).shape == (480, 640, 3)
    assert "index_abd" in out and "measured" in out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--pose", "flat", "--view", "top"], "unknown view"),
        (["--pose", "wave", "--view", "back"], "unknown pose"),
        (["--pose", "flat", "--view", "back", "--size", "big"], "WIDTHxHEIGHT"),
    ],
)
def test_render_command_bad_input_exits_2_naming_the_option(tmp_path, capsys, argv, message):
    assert cli.main(["render", "prompt", *argv, "-o", str(tmp_path / "x.png")]) == 2
    assert message in capsys.readouterr().err
