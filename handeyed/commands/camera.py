"""``handeyed camera board|calibrate|check``: set up the calibration camera.

``board`` writes the checkerboard to print (PDF or SVG, true size; no OpenCV needed).
``calibrate`` measures the lens (focal lengths, principal point, distortion) from photos of a
printed checkerboard, from files or taken live from the camera, and writes the intrinsics file
``[camera] intrinsics`` names. ``check`` shows what the vision sees in a frame from the camera,
a video file or an image: the markers found and missing, the angles it measures, as text and
as an overlay PNG; with ``--every`` it keeps checking live and rewrites the PNG each time.
Both read ``[camera]`` from the daemon's configuration (and ``HANDEYED_CAMERA_*``).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from handeyed.errors import ConfigError, VisionError

if TYPE_CHECKING:
    import numpy as np

    from handeyed.config import CameraConfig


def register(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "camera",
        help="print a checkerboard, calibrate the camera's lens, check what the vision sees",
        description=(
            "Set up the calibration camera: write a checkerboard to print (board), measure "
            "its lens from photos of it (calibrate), and check what the vision sees of the "
            "gloved hand (check)."
        ),
    )
    kinds = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    b = kinds.add_parser(
        "board",
        help="write a checkerboard to print for calibrate (PDF or SVG)",
        description=(
            "Write a checkerboard page for calibrate: (COLS+1)×(ROWS+1) squares at true size on "
            "A4 (landscape if that fits it better), a 50 mm scale bar and instructions. Print "
            "it at 100 % (no fit-to-page), measure a square and pass that as --square-mm to "
            "calibrate; glue it on something flat and stiff."
        ),
    )
    b.add_argument("-o", "--output", type=Path, required=True, metavar="FILE",
                   help="board.pdf or board.svg")  # fmt: skip
    b.add_argument("--board", default="9x6", metavar="COLSxROWS",
                   help="inner corners of the board, each way (default 9x6: a board of 10×7 "
                        "squares)")  # fmt: skip
    b.add_argument("--square-mm", type=float, default=25.0, metavar="MM",
                   help="side of one square as drawn (default 25 mm)")  # fmt: skip
    c = kinds.add_parser(
        "calibrate",
        help="lens intrinsics from checkerboard photos",
        description=(
            "Compute the camera's intrinsics (focal lengths, principal point, distortion) from "
            "10-20 photos of a flat printed checkerboard, tilted and placed all over the frame, "
            "and write them to FILE for [camera] intrinsics. Photos come from files and folders, "
            "or are taken live with --count (move the board between shots). Use the camera at "
            "the resolution calibration will use."
        ),
    )
    c.add_argument("photos", nargs="*", metavar="PHOTO", help="image files or folders of them")
    c.add_argument("--board", default="9x6", metavar="COLSxROWS",
                   help="inner corners of the board, each way (default 9x6: a board of 10×7 "
                        "squares)")  # fmt: skip
    c.add_argument("--square-mm", type=float, required=True, metavar="MM",
                   help="side of one printed square, measured on the print (mm)")  # fmt: skip
    c.add_argument("-o", "--output", type=Path, required=True, metavar="FILE.json")
    c.add_argument("--source", help="take the photos live from this camera (default: "
                                    "[camera] source) instead of PHOTO arguments")  # fmt: skip
    c.add_argument("--count", type=int, default=0, metavar="N",
                   help="live: photos with the board to take (15 is good)")  # fmt: skip
    c.add_argument("--every", type=float, default=1.5, metavar="S",
                   help="live: seconds between photos, to move the board (default 1.5)",
                   )  # fmt: skip
    c.add_argument("--save-photos", type=Path, metavar="DIR",
                   help="live: keep the photos taken in DIR")  # fmt: skip
    c.add_argument("--config", metavar="FILE", help="the daemon's TOML configuration")

    k = kinds.add_parser(
        "check",
        help="what the vision sees: markers found and missing, angles, an overlay PNG",
        description=(
            "Run the vision on a frame from the camera (default [camera] source), a video file "
            "or an image, for the view and pose a calibration prompt would ask for. Prints the "
            "markers expected, found and missing and the angles measured, and writes an overlay "
            "PNG. With --every S it keeps going on a live camera, rewriting the PNG every S "
            "seconds (open it in an image viewer that reloads), until --frames or Ctrl-C. Exit "
            "0 when a joint was measured, 1 when none was."
        ),
    )
    k.add_argument("--source", help="camera index or /dev/videoN, URL, video or image file "
                                    "(default: [camera] source)")  # fmt: skip
    k.add_argument("--view", default="back", help="camera view (back, side_radial, side_ulnar, "
                                                  "thumb, thumb_bent, side_wrist, back_wrist; "
                                                  "default back)")  # fmt: skip
    k.add_argument("--pose", default="flat",
                   help="the posture held: a named pose (flat, fist, …) or a calibration pose "
                        "name (it sets the view too); default flat")  # fmt: skip
    k.add_argument("--hand", choices=("right", "left"), default="right")
    k.add_argument("--hand-length", type=float, default=185.0, metavar="MM",
                   help="wrist crease to middle fingertip (default 185)")  # fmt: skip
    k.add_argument("--intrinsics", metavar="FILE", help="lens file (default [camera] intrinsics)")
    k.add_argument("--distance-mm", type=float, metavar="MM",
                   help="camera to back of hand (default [camera] distance_mm)")  # fmt: skip
    k.add_argument("-o", "--output", type=Path, default=Path("camera-check.png"),
                   metavar="FILE.png", help="overlay PNG (default camera-check.png)")  # fmt: skip
    k.add_argument("--every", type=float, default=0.0, metavar="S",
                   help="keep checking, one frame every S seconds")  # fmt: skip
    k.add_argument("--frames", type=int, default=0, metavar="N",
                   help="with --every: stop after N frames (default: until Ctrl-C)")  # fmt: skip
    k.add_argument("--json", action="store_true", help="print the result as JSON")
    k.add_argument("--config", metavar="FILE", help="the daemon's TOML configuration")
    return p


def _camera_config(args: argparse.Namespace) -> CameraConfig:
    from handeyed import config as cfgmod

    config = cfgmod.load(args.config)
    overrides = {}
    if getattr(args, "source", None):
        overrides["camera.source"] = args.source
    if getattr(args, "intrinsics", None):
        overrides["camera.intrinsics"] = args.intrinsics
    if getattr(args, "distance_mm", None) is not None:
        overrides["camera.distance_mm"] = args.distance_mm
    config = cfgmod.apply_overrides(config, overrides)
    return cfgmod.validate(config, source=args.config or "defaults").camera


def _open(cam: CameraConfig, *, view: str = "back") -> Any:
    from handeyed.vision.sources import DeviceMode, open_source

    if cam.source == "synthetic":
        raise ConfigError(
            "the synthetic camera has no frames of its own: give --source (a camera index such "
            "as 0, /dev/video0, a video or an image)", key="camera.source",
        )  # fmt: skip
    return open_source(cam.source, view=view,
                       mode=DeviceMode(cam.width, cam.height, cam.fps, cam.exposure))  # fmt: skip


def main(args: argparse.Namespace) -> int:
    from handeyed.vision import require_vision

    if args.action == "board":
        return _board(args)
    require_vision()
    if args.action == "calibrate":
        return _calibrate(args)
    return _check(args)


# --- board ------------------------------------------------------------------------------------


def _board(args: argparse.Namespace) -> int:
    from handeyed.files import write_atomic
    from handeyed.vision.board_sheet import board_pdf, board_svg
    from handeyed.vision.lens_calibration import BoardSpec

    suffix = args.output.suffix.lower()
    if suffix not in (".pdf", ".svg"):
        kind = f"suffix {args.output.suffix!r}" if suffix else "no suffix"
        raise ConfigError(f"{args.output}: cannot write a board with {kind}; name the file .pdf "
                          "or .svg", key="--output")  # fmt: skip
    if not 0.0 < args.square_mm < float("inf"):
        raise ConfigError(f"must be > 0 mm, got {args.square_mm:g}", key="--square-mm")
    try:
        board = BoardSpec.parse(args.board, args.square_mm)
    except ValueError as err:
        raise ConfigError(str(err), key="--board") from None
    try:  # the board is valid: what can still go wrong is that it does not fit the page
        data = board_pdf(board) if suffix == ".pdf" else board_svg(board).encode()
    except ValueError as err:
        raise ConfigError(str(err), key="--square-mm") from None
    try:
        write_atomic(args.output, data)
    except OSError as err:
        raise ConfigError(f"cannot write {args.output}: {err.strerror or err}",
                          key="--output") from err  # fmt: skip
    print(f"checkerboard {board.cols}x{board.rows} (inner corners), {board.square_mm:g} mm "
          f"squares, written to {args.output}: print at 100 % (check the 50 mm bar), measure "
          f"a square, then calibrate --board {board.cols}x{board.rows} --square-mm "
          "MEASURED")  # fmt: skip
    return 0


# --- calibrate --------------------------------------------------------------------------------


def _photo_files(paths: list[str]) -> list[Path]:
    from handeyed.vision.sources import is_image_path

    files: list[Path] = []
    for text in paths:
        path = Path(text)
        if path.is_dir():
            files.extend(sorted(p for p in path.iterdir() if is_image_path(p)))
        elif path.is_file():
            files.append(path)
        else:
            raise ConfigError(f"no such file or folder: {text}", key="PHOTO")
    if not files:
        raise ConfigError("no images among the photos given", key="PHOTO")
    return files


def _read_photos(files: list[Path]) -> Any:
    import cv2

    for path in files:
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if image is None:
            raise VisionError(f"{path}: not a readable image")
        yield str(path), image


def _live_photos(args: argparse.Namespace, board: Any) -> Any:
    """Photos with the board, from the camera, ``--every`` seconds apart, ``--count`` of them."""
    from handeyed.vision.lens_calibration import MIN_PHOTOS, find_board
    from handeyed.vision.render import save_png

    cam = _camera_config(args)
    if args.save_photos:
        args.save_photos.mkdir(parents=True, exist_ok=True)
    taken = 0
    with _open(cam) as source:
        print(f"taking {args.count} photos from {cam.source}: show the board, tilted, all over "
              "the frame; move it between shots (Ctrl-C to stop)", flush=True)  # fmt: skip
        last = 0.0
        while taken < args.count:
            try:
                frame = source.read()
            except VisionError as err:
                if taken < MIN_PHOTOS:
                    raise
                print(f"the camera stopped after {taken} photos ({err}): calibrating with those")
                return
            if time.monotonic() - last < args.every or find_board(frame.image, board) is None:
                continue
            last = time.monotonic()
            taken += 1
            name = f"live-{taken:02d}"
            if args.save_photos:
                name = str(save_png(args.save_photos / f"{name}.png", frame.image))
            yield name, frame.image


def _calibrate(args: argparse.Namespace) -> int:
    import datetime as dt

    from handeyed.vision.lens_calibration import BoardSpec, calibrate_lens

    try:
        board = BoardSpec.parse(args.board, args.square_mm)
    except ValueError as err:
        raise ConfigError(str(err), key="--board") from None
    if args.output.suffix.lower() != ".json":
        raise ConfigError(f"the intrinsics file is JSON: name it .json, got {args.output.name}",
                          key="--output")  # fmt: skip
    if args.photos and args.count:
        raise ConfigError("give photos or --count (live), not both", key="--count")
    if not args.photos and args.count < 3:
        raise ConfigError("give photos, or --count N (at least 3, 15 is good) to take them live",
                          key="--count")  # fmt: skip
    if args.photos:
        files = _photo_files(args.photos)
        total = len(files)
        photos = _read_photos(files)
    else:
        total = args.count
        photos = _live_photos(args, board)
    seen = 0

    def progress(name: str, found: bool) -> None:
        nonlocal seen
        seen += 1
        state = "board found" if found else "no board: skipped"
        print(f"  [{seen}/{total}] {name}: {state}", flush=True)

    extra: dict[str, object] = {
        "board": {"cols": board.cols, "rows": board.rows, "square_mm": board.square_mm},
        "created": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
    }
    cal = calibrate_lens(photos, board, progress=progress, extra=extra)
    lens = cal.intrinsics
    lens.save(args.output)
    print(f"{lens.width}×{lens.height}: fx {lens.fx:.1f} px, fy {lens.fy:.1f} px, "
          f"principal point ({lens.cx:.1f}, {lens.cy:.1f}) px, distortion "
          f"{', '.join(f'{c:+.4f}' for c in lens.distortion)}")  # fmt: skip
    print(f"reprojection error {lens.rms_px:.3f} px RMS over {len(cal.used)} photos "
          f"({len(cal.skipped)} skipped)")  # fmt: skip
    for name, px in cal.poor.items():
        print(f"  {name}: {px:.2f} px: blurred, or the board not flat? (take it again)")
    print(f"written to {args.output}; in the configuration:\n"
          f"  [camera]\n  intrinsics = \"{args.output.resolve()}\"")  # fmt: skip
    return 0


# --- check ------------------------------------------------------------------------------------


def _prompt(args: argparse.Namespace) -> tuple[np.ndarray, str]:
    """The posture held and the view: a named pose with ``--view``, or a calibration pose
    name, which has its own view."""

    from handeyed.hand import angles_vector
    from handeyed.poses import NAMED_POSES, named_pose, pose_set, redo_poses
    from handeyed.vision.views import VIEWS

    if args.view not in VIEWS:
        raise ConfigError(f"unknown view {args.view!r} (known: {', '.join(VIEWS)})", key="--view")
    if args.pose in NAMED_POSES:
        return named_pose(args.pose), args.view
    by_name = {p.name: p for p in [*pose_set(), *redo_poses()]}
    if args.pose not in by_name:
        raise ConfigError(f"unknown pose {args.pose!r}: a named pose ({', '.join(NAMED_POSES)}) "
                          "or a calibration pose name", key="--pose")  # fmt: skip
    pose = by_name[args.pose]
    return angles_vector(pose.target), pose.view


def _print_report(report: dict[str, Any], *, short: bool = False) -> None:
    import math

    found, expected = report["found"], report["expected"]
    angles = report["angles"]
    if short:
        text = ", ".join(f"{j} {math.degrees(a):.0f}°" for j, a in sorted(angles.items()))
        why = f"  ({report['error']})" if report["error"] else ""
        print(f"{time.strftime('%H:%M:%S')} {len(found)}/{len(expected)} markers, "
              f"{len(angles)} joints{': ' + text if text else ''}{why}", flush=True)  # fmt: skip
        return
    w, h = report["size"]
    print(f"{w}×{h} frame, view {report['view']}")
    print(f"markers: {len(found)} of {len(expected)} expected in sight found")
    if report["missing"]:
        print(f"  missing: {', '.join(report['missing'])}")
    if report["also_found"]:
        print(f"  also found (predicted hidden): {', '.join(report['also_found'])}")
    if report["error"]:
        print(f"the vision measured nothing: {report['error']}")
    for joint, angle in sorted(angles.items()):
        print(f"  {joint:16} {math.degrees(angle):7.1f}°")
    for joint, why in sorted(report["unmeasured"].items()):
        print(f"  {joint:16}       -  {why}")
    for note in report["notes"]:
        print(f"note: {note}")


def _write_png(path: Path, image: np.ndarray) -> None:
    from handeyed.files import write_atomic
    from handeyed.vision.render import encode_png

    try:
        write_atomic(path, encode_png(image))  # a viewer that reloads never sees half a file
    except OSError as err:
        raise VisionError(f"{path}: cannot write: {err.strerror or err}") from None


def _check(args: argparse.Namespace) -> int:
    from handeyed.vision.intrinsics import CameraSetup
    from handeyed.vision.overlay import check_frame

    if args.output.suffix.lower() != ".png":
        raise ConfigError(f"the overlay is a PNG: name it .png, got {args.output.name}",
                          key="--output")  # fmt: skip
    if args.every < 0 or args.frames < 0:
        raise ConfigError("--every and --frames must be >= 0", key="--every")
    if args.frames and not args.every:
        raise ConfigError("--frames goes with --every (a live check)", key="--frames")
    if not 120.0 <= args.hand_length <= 260.0:
        raise ConfigError(f"must be 120..260 mm, got {args.hand_length:g}", key="--hand-length")
    prompt, view = _prompt(args)
    cam = _camera_config(args)
    setup = CameraSetup.from_config(cam)
    report: dict[str, Any] = {}
    with _open(cam, view=view) as source:
        frames = 0
        while True:
            started = time.monotonic()
            try:
                frame = source.read()
            except VisionError:
                if frames:  # the end of a video or image list: the last frame is the result
                    break
                raise
            report, overlay = check_frame(
                frame.image,
                view,
                prompt=prompt,
                hand=args.hand,
                hand_length_mm=args.hand_length,
                setup=setup,
            )
            _write_png(args.output, overlay)
            frames += 1
            if not args.every:
                break
            if args.json:
                print(json.dumps(report, sort_keys=True), flush=True)
            else:
                _print_report(report, short=True)
            if args.frames and frames >= args.frames:
                break
            time.sleep(max(0.0, args.every - (time.monotonic() - started)))
    if not args.every:
        if args.json:
            print(json.dumps(report, indent=2, sort_keys=True))
        else:
            _print_report(report)
            print(f"overlay: {args.output}")
    return 0 if report.get("angles") else 1
