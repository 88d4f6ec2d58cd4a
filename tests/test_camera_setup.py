"""Camera setup: lens intrinsics from checkerboard photos, the intrinsics file, [camera] keys,
the vision using them, ``camera check``, and a device source that drains its buffer.

The checkerboard photos are rendered from known intrinsics (with distortion), so a calibration
is scored against the truth. Only the camera device is a fake (none can exist here): it buffers
old frames like a webcam driver, on a fake clock.
"""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest

from handeyed import cli
from handeyed import config as cfgmod
from handeyed.errors import ConfigError, VisionError
from handeyed.hand import JOINT_INDEX
from handeyed.vision.intrinsics import NOMINAL, CameraSetup, Intrinsics
from handeyed.vision.sources import DeviceMode, OpenCVSource, grab_fresh

cv2 = pytest.importorskip("cv2")

from handeyed.synthetic.checkerboard import board_poses, render_board  # noqa: E402
from handeyed.vision.lens_calibration import BoardSpec  # noqa: E402

#: The camera the photos are taken with: not the nominal webcam, and a visibly distorting lens.
TRUE_LENS = Intrinsics(640, 480, 560.0, 556.0, 331.0, 236.0, (-0.14, 0.06, 0.0008, -0.0006, 0.0))
BOARD = BoardSpec(9, 6, 25.0)


@pytest.fixture(scope="module")
def board_photos(tmp_path_factory):
    """Twelve photos of the board by TRUE_LENS, and one that shows no board."""
    folder = tmp_path_factory.mktemp("boards")
    rng = np.random.default_rng(11)
    for i, (rvec, tvec) in enumerate(board_poses(TRUE_LENS, BOARD, 12, rng)):
        image = render_board(TRUE_LENS, BOARD, rvec, tvec, rng=rng, supersample=2)
        cv2.imwrite(str(folder / f"board-{i:02d}.png"), image)
    cv2.imwrite(str(folder / "zz-empty.png"), np.full((480, 640, 3), 120, np.uint8))
    return folder


def _within(got: Intrinsics, want: Intrinsics, percent: float) -> dict[str, float]:
    """Relative errors (%) of fx, fy, cx, cy that exceed ``percent``."""
    errors = {k: 100 * abs(getattr(got, k) - getattr(want, k)) / getattr(want, k)
              for k in ("fx", "fy", "cx", "cy")}  # fmt: skip
    return {k: e for k, e in errors.items() if e > percent}


@pytest.mark.slow
def test_camera_calibrate_recovers_the_intrinsics_that_took_the_photos(board_photos, tmp_path,
                                                                       capsys):  # fmt: skip
    out = tmp_path / "lens.json"
    argv = ["camera", "calibrate", str(board_photos), "--board", "9x6", "--square-mm", "25",
            "-o", str(out)]  # fmt: skip
    assert cli.main(argv) == 0
    text = capsys.readouterr().out
    assert "[13/13] " in text and "zz-empty.png: no board: skipped" in text
    lens = Intrinsics.load(out)
    assert (lens.width, lens.height) == (640, 480)
    assert _within(lens, TRUE_LENS, 1.0) == {}
    assert lens.distortion[0] == pytest.approx(TRUE_LENS.distortion[0], abs=0.02)
    assert lens.rms_px < 0.5
    record = json.loads(out.read_text())
    assert record["board"] == {"cols": 9, "rows": 6, "square_mm": 25.0} and record["photos"] == 12
    assert f'intrinsics = "{out.resolve()}"' in text


@pytest.mark.slow
def test_camera_calibrate_takes_photos_live_from_a_camera(board_photos, tmp_path, capsys):
    video = tmp_path / "waving.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (640, 480))
    if not writer.isOpened():
        pytest.skip("no MJPG writer in this OpenCV build")
    for path in sorted(board_photos.glob("*.png")):
        writer.write(cv2.imread(str(path)))
    writer.release()
    out, kept = tmp_path / "lens.json", tmp_path / "kept"
    argv = ["camera", "calibrate", "--source", str(video), "--count", "8", "--every", "0",
            "--square-mm", "25", "--save-photos", str(kept), "-o", str(out)]  # fmt: skip
    assert cli.main(argv) == 0
    assert "[8/8]" in capsys.readouterr().out
    assert len(list(kept.glob("*.png"))) == 8
    assert _within(Intrinsics.load(out), TRUE_LENS, 1.5) == {}  # MJPG's artefacts cost a little


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--board", "6x6"], "different counts"),
        (["--board", "nine"], "COLSxROWS"),
        (["--square-mm", "0"], "must be > 0"),
        (["-o", "lens.txt"], "name it .json"),
        ([], "give photos, or --count"),
    ],
)
def test_camera_calibrate_refuses_bad_arguments(tmp_path, capsys, extra, message):
    argv = ["camera", "calibrate", "--square-mm", "25", "-o", str(tmp_path / "l.json"), *extra]
    if "--square-mm" in extra:
        argv = ["camera", "calibrate", "-o", str(tmp_path / "l.json"), *extra]
    if extra and "-o" in extra:
        argv = ["camera", "calibrate", str(tmp_path), "--square-mm", "25", *extra]
    assert cli.main(argv) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "l.json").exists()


def test_camera_calibrate_says_why_it_cannot(tmp_path, capsys):
    for i in range(2):
        cv2.imwrite(str(tmp_path / f"blank{i}.png"), np.full((480, 640, 3), 200, np.uint8))
    argv = ["camera", "calibrate", str(tmp_path), "--square-mm", "25", "-o", str(tmp_path / "l.json")]
    assert cli.main(argv) == 2
    assert "only 0 of 2 photos show the 9×6 board" in capsys.readouterr().err
    cv2.imwrite(str(tmp_path / "blank9.png"), np.full((240, 320, 3), 200, np.uint8))
    assert cli.main(argv) == 2
    assert "blank9.png: 320×240, but" in capsys.readouterr().err
    (tmp_path / "blank9.png").write_bytes(b"not a png")
    assert cli.main(argv) == 2
    assert "blank9.png: not a readable image" in capsys.readouterr().err
    assert cli.main([*argv[:2], str(tmp_path / "nope"), *argv[3:]]) == 2
    assert "no such file or folder" in capsys.readouterr().err
    assert not (tmp_path / "l.json").exists()


# --- the intrinsics file -----------------------------------------------------------------------


def test_the_intrinsics_file_round_trips_and_scales_to_other_modes(tmp_path):
    path = tmp_path / "lens.json"
    TRUE_LENS.save(path)
    lens = Intrinsics.load(path)
    assert lens == TRUE_LENS
    half = lens.at(320, 240)
    assert (half.fx, half.fy) == (280.0, 278.0)
    assert half.cx == pytest.approx((331.0 + 0.5) / 2 - 0.5)
    with pytest.raises(VisionError, match="another aspect ratio"):
        lens.at(640, 360)
    assert CameraSetup().intrinsics_at(1280, 720).fx == pytest.approx(1240.0)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("{", "not JSON (line 1"),
        ("[]", "expected a JSON object"),
        ('{"format": "other"}', "format: not a handeyed camera file"),
        ('{"format": "handeyed-camera-intrinsics", "version": 9}', "version: version 9"),
        ('{"format": "handeyed-camera-intrinsics", "version": 1, "width": 640, "height": 480, '
         '"fx": "600", "fy": 600, "cx": 320, "cy": 240}', "fx: expected a number"),
        ('{"format": "handeyed-camera-intrinsics", "version": 1, "width": 640.5, "height": 480, '
         '"fx": 600, "fy": 600, "cx": 320, "cy": 240}', "width: expected an integer"),
        ('{"format": "handeyed-camera-intrinsics", "version": 1, "width": 640, "height": 480, '
         '"fx": -1, "fy": 600, "cx": 320, "cy": 240}', "focal lengths must be positive"),
        ('{"format": "handeyed-camera-intrinsics", "version": 1, "width": 640, "height": 480, '
         '"fx": 600, "fy": 600, "cx": 320, "cy": 240, "distortion": [1, 2, 3]}', "4, 5, 8"),
    ],
)
def test_a_bad_intrinsics_file_is_refused_naming_it_and_the_key(tmp_path, text, message):
    path = tmp_path / "lens.json"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        Intrinsics.load(path)
    assert message in str(info.value) and str(path) in str(info.value)


def test_camera_keys_are_checked_naming_the_key(tmp_path):
    def validated(**camera):
        config = cfgmod.apply_overrides(cfgmod.Config(), {f"camera.{k}": v for k, v in camera.items()})
        return cfgmod.validate(config, source="test.toml")

    good = validated(source="/dev/video0", width=1280, height=720, fps=30, exposure=156,
                     distance_mm=320)  # fmt: skip
    assert (good.camera.width, good.camera.fps, good.camera.distance_mm) == (1280, 30.0, 320.0)
    for kwargs, key in (
        ({"width": 1280}, "camera.width"),
        ({"width": 8, "height": 8}, "camera.width"),
        ({"fps": 500}, "camera.fps"),
        ({"exposure": -1}, "camera.exposure"),
        ({"distance_mm": 20}, "camera.distance_mm"),
        ({"intrinsics": str(tmp_path / "missing.json")}, "camera.intrinsics"),
        ({"source": ""}, "camera.source"),
    ):
        with pytest.raises(ConfigError, match=f"test.toml: {key}"):
            validated(**kwargs)
    with pytest.raises(ConfigError, match="camera.width: expected an integer"):
        validated(width="1280")
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    with pytest.raises(ConfigError, match="bad.json: format"):
        CameraSetup.from_config(validated(intrinsics=str(bad)).camera)


def test_a_daemon_with_a_bad_intrinsics_file_does_not_start(tmp_path):
    from handeyed.compose import calibration_factory

    bad = tmp_path / "lens.json"
    bad.write_text('{"format": "handeyed-camera-intrinsics", "version": 1}')
    config = cfgmod.apply_overrides(cfgmod.Config(), {"camera.source": "0",
                                                      "camera.intrinsics": str(bad)})  # fmt: skip
    with pytest.raises(ConfigError, match="lens.json: width"):
        calibration_factory(cfgmod.validate(config, source="t"), None)


# --- the vision uses the lens ------------------------------------------------------------------


@pytest.mark.slow
def test_the_vision_measures_with_the_given_lens_and_distance():
    """A 1280×720 camera with a long lens, 420 mm from the hand: with its intrinsics and
    distance the vision measures what it measures on the nominal webcam; assuming the nominal
    webcam instead it finds the markers in the wrong places."""
    from handeyed.poses import pose_set
    from handeyed.vision.pipeline import measure
    from handeyed.vision.synthetic import SyntheticCamera

    setup = CameraSetup(Intrinsics(1280, 720, 1050.0, 1046.0, 655.0, 350.0), 420.0)
    poses = [p for p in pose_set(quick=True) if p.view in ("back", "side_radial")][:4]
    scores = {}
    for name, assumed in (("given", setup), ("nominal", NOMINAL)):
        errors = []
        for i, pose in enumerate(poses):
            target = np.array([pose.target.get(j, 0.0) for j in JOINT_INDEX])
            frame = SyntheticCamera(i, 1280, 720).capture(target, pose.view, setup=setup)
            try:
                result = measure(frame.image, pose.view, prompt=frame.prompt, setup=assumed)
            except VisionError:
                continue
            errors += [np.degrees(a - frame.truth[JOINT_INDEX[j]]) for j, a in result.angles.items()]
        scores[name] = (len(errors), float(np.sqrt(np.mean(np.square(errors)))) if errors else 99.0)
    labels, rms = scores["given"]
    assert labels >= 20 and rms < 4.0
    assert scores["nominal"][0] < labels / 2 or scores["nominal"][1] > 2 * rms


def test_a_distorted_frame_is_undistorted_before_measuring():
    """A straight row of dots that the lens bent comes out straight: the undistortion keeps the
    lens' own camera matrix, so the views' pinhole model holds on the result."""
    lens = Intrinsics(640, 480, 500.0, 500.0, 320.0, 240.0, (-0.3, 0.1, 0.0, 0.0, 0.0))
    straight = np.array([[x, 60.0] for x in range(60, 600, 60)])
    rays = np.column_stack([(straight - [lens.cx, lens.cy]) / [lens.fx, lens.fy],
                            np.ones(len(straight))])  # fmt: skip
    bent, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), lens.K, np.asarray(lens.distortion))
    bent = bent.reshape(-1, 2)
    image = np.zeros((480, 640, 3), np.uint8)
    for u, v in bent:
        cv2.circle(image, (int(round(u)), int(round(v))), 4, (255, 255, 255), -1)
    n, _, _, centres = cv2.connectedComponentsWithStats((lens.undistort(image)[:, :, 0] > 128)
                                                        .astype(np.uint8))  # fmt: skip
    assert np.ptp(bent[:, 1]) > 10  # the lens bent the row …
    assert n - 1 == len(straight) and np.abs(centres[1:, 1] - 60.0).max() < 1.5  # … now straight


# --- camera check -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def capture_png(tmp_path_factory):
    from handeyed.poses import named_pose
    from handeyed.vision.synthetic import SyntheticCamera

    path = tmp_path_factory.mktemp("check") / "flat-back.png"
    frame = SyntheticCamera(0).capture(named_pose("flat"), "back")
    cv2.imwrite(str(path), frame.image)
    return path


def test_camera_check_finds_the_markers_of_a_saved_capture(capture_png, tmp_path, capsys):
    # 25: the hand's 24 and the cuff's wrist-side marker, at the frame's bottom edge
    overlay = tmp_path / "check.png"
    assert cli.main(["camera", "check", "--source", str(capture_png), "-o", str(overlay)]) == 0
    text = capsys.readouterr().out
    assert "markers: 25 of 25 expected in sight found" in text and "index_abd" in text
    drawn = cv2.imread(str(overlay))
    assert drawn.shape == (480, 640, 3) and (drawn != cv2.imread(str(capture_png))).any()
    assert cli.main(["camera", "check", "--source", str(capture_png), "--json",
                     "-o", str(overlay)]) == 0  # fmt: skip
    report = json.loads(capsys.readouterr().out)
    assert len(report["found"]) == 25 and report["missing"] == [] and report["error"] is None
    assert set(report["angles"]) == {"index_abd", "middle_abd", "ring_abd", "pinky_abd",
                                     "thumb_tm_abd"}  # fmt: skip


def test_camera_check_names_what_it_cannot_see(capture_png, tmp_path, capsys):
    image = cv2.imread(str(capture_png))
    image[:240] = 128  # the fingers out of the picture
    half = tmp_path / "half.png"
    cv2.imwrite(str(half), image)
    overlay = tmp_path / "check.png"
    assert cli.main(["camera", "check", "--source", str(half), "--json", "-o", str(overlay)]) == 0
    report = json.loads(capsys.readouterr().out)
    assert "index_nail" in report["missing"] and "thumb_mcp" in report["found"]
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((480, 640, 3), 90, np.uint8))
    assert cli.main(["camera", "check", "--source", str(blank), "-o", str(overlay)]) == 1
    out = capsys.readouterr().out
    assert "markers: 0 of 25" in out and "no marker found" in out
    assert overlay.exists()


def test_camera_check_live_rewrites_the_overlay_every_frame(capture_png, tmp_path, capsys):
    video = tmp_path / "live.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (640, 480))
    if not writer.isOpened():
        pytest.skip("no MJPG writer in this OpenCV build")
    for _ in range(4):
        writer.write(cv2.imread(str(capture_png)))
    writer.release()
    overlay = tmp_path / "live.png"
    argv = ["camera", "check", "--source", str(video), "--every", "0.01", "--frames", "3",
            "-o", str(overlay)]  # fmt: skip
    assert cli.main(argv) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 3 and all("25/25 markers" in line for line in lines)
    assert overlay.exists() and not list(tmp_path.glob(".live.png.*"))  # no temporary left


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--source", "synthetic"], "give --source"),
        (["--view", "top"], "unknown view 'top'"),
        (["--pose", "wave"], "unknown pose 'wave'"),
        (["--hand-length", "40"], "--hand-length: must be 120..260"),
        (["-o", "x.jpg"], "name it .png"),
        (["--frames", "2"], "--frames goes with --every"),
        (["--source", "/dev/video-unplugged"], "no such device or file"),
    ],
)
def test_camera_check_refuses_bad_arguments(capture_png, tmp_path, capsys, argv, message):
    base = ["camera", "check", "--source", str(capture_png), "-o", str(tmp_path / "o.png")]
    assert cli.main([*base, *argv]) == 2
    assert message in capsys.readouterr().err


def test_camera_check_of_an_unreadable_image_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"\x89PNG but not really")
    assert cli.main(["camera", "check", "--source", str(bad), "-o", str(tmp_path / "o.png")]) == 2
    assert "bad.png: not a readable image" in capsys.readouterr().err


# --- a device that buffers frames ---------------------------------------------------------------


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


class BufferingDevice:
    """A webcam as OpenCV sees it: ``buffered`` old frames come at once, then each grab waits
    a frame period (on the fake clock). Frames are images filled with their number."""

    def __init__(self, clock: FakeClock, buffered: int, *, fps: float = 30.0,
                 gives: tuple[int, int] = (1280, 720)) -> None:  # fmt: skip
        self.clock, self.buffered, self.fps, self.gives = clock, buffered, fps, gives
        self.number = 0
        self.props: dict[int, float] = {}
        self.released = False

    def isOpened(self) -> bool:  # noqa: N802 (OpenCV's name)
        return True

    def set(self, prop: int, value: float) -> bool:
        self.props[prop] = value
        return True

    def get(self, prop: int) -> float:
        return {cv2.CAP_PROP_FRAME_WIDTH: self.gives[0], cv2.CAP_PROP_FRAME_HEIGHT: self.gives[1],
                cv2.CAP_PROP_FPS: self.fps}.get(prop, 0.0)  # fmt: skip

    def grab(self) -> bool:
        self.number += 1
        if self.buffered > 0:
            self.buffered -= 1
            self.clock.now += 0.0002
        else:
            self.clock.now += 1.0 / self.fps
        return True

    def retrieve(self) -> tuple[bool, np.ndarray]:
        return True, np.full((4, 4, 3), self.number, np.uint8)

    def release(self) -> None:
        self.released = True


def test_grab_fresh_stops_at_the_first_grab_that_waited():
    clock = FakeClock()
    device = BufferingDevice(clock, buffered=3)
    assert grab_fresh(device.grab, frame_s=1 / 30, clock=clock) == 4
    assert grab_fresh(device.grab, frame_s=1 / 30, clock=clock) == 1
    never_waits = BufferingDevice(clock, buffered=10**6)
    assert grab_fresh(never_waits.grab, frame_s=1 / 30, clock=clock, max_grabs=6) == 6
    with pytest.raises(VisionError, match="device lost"):
        grab_fresh(lambda: False, frame_s=1 / 30, clock=clock)


def test_a_device_source_reads_past_the_buffered_frames_and_applies_the_mode(caplog):
    clock = FakeClock()
    device = BufferingDevice(clock, buffered=4, gives=(640, 480))
    mode = DeviceMode(width=1280, height=720, fps=30, exposure=156)
    with caplog.at_level(logging.WARNING), OpenCVSource(
        0, mode=mode, open_capture=lambda spec: device, clock=clock
    ) as source:
        frame = source.read()
        assert int(frame.image[0, 0, 0]) == 5  # the four buffered frames were read past
        assert int(source.read().image[0, 0, 0]) == 6
    assert device.released
    assert device.props[cv2.CAP_PROP_BUFFERSIZE] == 1
    assert device.props[cv2.CAP_PROP_FPS] == 30 and device.props[cv2.CAP_PROP_EXPOSURE] == 156
    assert device.props[cv2.CAP_PROP_AUTO_EXPOSURE] == 1  # manual, so the exposure holds
    assert "asked for 1280×720, the device gives 640×480" in caplog.text


@pytest.mark.parametrize(("side", "thumb_on"), [("right", "left"), ("left", "right")])
def test_the_cameras_see_a_hand_as_a_real_camera_does(side, thumb_on):
    """A real right hand seen from its back with the fingers up has its thumb on the image's
    left (the hand frame is left-handed for a right hand, the world a webcam films is not):
    the vision's predictions and every render, prompts included, agree with a real camera."""
    from handeyed.vision.identify import expected_layout
    from handeyed.vision.layout import MARKER_NAMES
    from handeyed.vision.markers import find_markers
    from handeyed.vision.synthetic import SyntheticCamera

    layout = expected_layout("back", hand=side)
    u = dict(zip(MARKER_NAMES, layout.uv[:, 0], strict=True))
    assert (u["thumb_nail"] < u["middle_nail"] < u["pinky_nail"]) == (thumb_on == "left")
    assert (u["thumb_nail"] > u["middle_nail"] > u["pinky_nail"]) == (thumb_on == "right")
    assert np.linalg.det(layout.camera.R) == pytest.approx(-1.0)
    # What the synthetic camera renders is drawn through the same camera: the thumb's nail
    # marker is where the layout says, on that side.
    frame = SyntheticCamera(0).capture(np.zeros(25), "back", hand=side, exact=True)
    blobs, _ = find_markers(frame.image, marker_area=np.pi * layout.marker_px**2)
    nail = np.array([u["thumb_nail"], layout.uv[MARKER_NAMES.index("thumb_nail"), 1]])
    assert min(np.hypot(b.x_px - nail[0], b.y_px - nail[1]) for b in blobs if b.colour == "yellow") < 3
