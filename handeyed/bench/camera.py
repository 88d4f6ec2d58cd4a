"""``handeyed bench camera``: what a calibrated lens is worth, on a camera of known truth.

Lens: ``camera calibrate``'s own path (:func:`~handeyed.vision.lens_calibration.calibrate_lens`)
on photos of the printed board rendered through a 1280×720 lens with distortion; the figure is
the largest error of fx, fy, cx, cy against the lens that took them, in percent. The baseline
is the error of assuming the nominal webcam instead (what the vision does without a lens file).

Vision: the same camera films the synthetic hand 420 mm away in the quick calibration poses;
the figure is the RMS error (degrees) of the labels the vision measures with the lens and
distance, the baseline the same with the nominal webcam assumed. The notes give how many
labels each produced (a wrong camera mostly finds fewer).
"""

from __future__ import annotations

import time

import numpy as np

from handeyed.bench import Figure, Report

#: The camera under test: not the nominal webcam (focal length, principal point, distortion).
LENS = dict(width=1280, height=720, fx=1050.0, fy=1046.0, cx=655.0, cy=350.0,
            distortion=(-0.12, 0.05, 0.001, -0.0005, 0.0))  # fmt: skip
DISTANCE_MM = 420.0
PHOTOS = 12
POSES = 12


def _percent_off(got: object, want: object) -> float:
    return max(100 * abs(getattr(got, k) - getattr(want, k)) / getattr(want, k)
               for k in ("fx", "fy", "cx", "cy"))  # fmt: skip


def _lens_figure(report: Report) -> Figure:
    from handeyed.synthetic.checkerboard import board_poses, render_board
    from handeyed.vision.intrinsics import Intrinsics
    from handeyed.vision.lens_calibration import BoardSpec, calibrate_lens

    lens = Intrinsics(**LENS)  # type: ignore[arg-type]
    board = BoardSpec(9, 6, 25.0)
    rng = np.random.default_rng(3)
    report(f"  camera: rendering {PHOTOS} board photos at {lens.width}×{lens.height} …")
    photos = [(f"p{i}", render_board(lens, board, rvec, tvec, rng=rng))
              for i, (rvec, tvec) in enumerate(board_poses(lens, board, PHOTOS, rng))]  # fmt: skip
    t0 = time.perf_counter()
    cal = calibrate_lens(photos, board)
    seconds = time.perf_counter() - t0
    ours = _percent_off(cal.intrinsics, lens)
    nominal = _percent_off(Intrinsics.nominal(lens.width, lens.height), lens)
    return Figure(ours, "%", nominal, target="<= 1 %",
                  note=f"largest fx/fy/cx/cy error, {len(cal.used)} photos, reprojection "
                       f"{cal.intrinsics.rms_px:.2f} px RMS, {seconds:.1f} s; baseline: the "
                       "nominal webcam assumed")  # fmt: skip


def _vision_figure(report: Report) -> Figure:
    from handeyed.errors import VisionError
    from handeyed.hand import JOINT_INDEX, angles_vector
    from handeyed.poses import pose_set
    from handeyed.vision.intrinsics import NOMINAL, CameraSetup, Intrinsics
    from handeyed.vision.pipeline import measure
    from handeyed.vision.synthetic import SyntheticCamera

    lens = Intrinsics(**LENS)  # type: ignore[arg-type]
    real = CameraSetup(lens, DISTANCE_MM)
    poses = pose_set(quick=True)[:POSES]
    report(f"  camera: measuring {len(poses)} poses with and without the lens …")
    scores = {}
    for name, assumed in (("lens", real), ("nominal", NOMINAL)):
        errors: list[float] = []
        for i, pose in enumerate(poses):
            frame = SyntheticCamera(i, lens.width, lens.height).capture(
                angles_vector(pose.target), pose.view, setup=real
            )
            try:
                result = measure(frame.image, pose.view, prompt=frame.prompt, setup=assumed)
            except VisionError:
                continue
            truth = frame.truth
            assert truth is not None  # a synthetic frame knows what it rendered
            errors += [float(np.degrees(a - truth[JOINT_INDEX[j]]))
                       for j, a in result.angles.items()]  # fmt: skip
        scores[name] = (len(errors), float(np.sqrt(np.mean(np.square(errors)))) if errors else 99.0)
    (n_ours, ours), (n_base, base) = scores["lens"], scores["nominal"]
    return Figure(ours, "deg RMS", base,
                  note=f"{n_ours} labels with the lens and distance, {n_base} with the nominal "
                       f"webcam assumed; {lens.width}×{lens.height}, f {lens.fx:.0f} px, "
                       f"{DISTANCE_MM:.0f} mm")  # fmt: skip


def run(report: Report) -> dict[str, Figure]:
    return {
        "lens_calibration_error": _lens_figure(report),
        "vision_labels_with_lens": _vision_figure(report),
    }
