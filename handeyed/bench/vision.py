"""``handeyed bench vision``: pipeline speed per 640×480 frame and the labels' own error.

Speed: marker detection + features (the whole ``measure`` call, fingertip edges included) and
the full-frame LoG edge map, each beside OpenCV's own ``GaussianBlur`` + ``Laplacian`` on the
same frame. Label error: per joint, RMS (degrees) of the measured angle against the truth the
synthetic camera rendered, over a few hundred synthetic captures of well-presented poses; the
baseline is the error of taking the prompt itself as the label (what the user was asked to do,
not what the hand did).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from handeyed.bench import Figure, Report, median

CAPTURES_PER_VIEW = 75
#: Labels at or above this confidence are the ones a fit should use (and are scored per joint).
CONFIDENT = 0.3
TIMING_REPEATS = 40


def _time_ms(fn: Callable[[], object], repeats: int) -> float:
    fn()  # warm caches (layout prediction, kernels)
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter_ns()
        fn()
        samples.append((time.perf_counter_ns() - t0) / 1e6)
    return median(samples)


def run(report: Report) -> dict[str, Figure]:
    import cv2

    from handeyed import hand
    from handeyed.poses import well_presented
    from handeyed.records import Frame
    from handeyed.vision.edges import edge_map, log_kernel, log_response
    from handeyed.vision.pipeline import measure
    from handeyed.vision.synthetic import SyntheticCamera
    from handeyed.vision.views import VIEWS

    figures: dict[str, Figure] = {}
    camera = SyntheticCamera(2026)
    rng = np.random.default_rng(2026)

    # --- speed ---
    frames = [camera.capture(well_presented(v, rng), v) for v in VIEWS]
    grey = cv2.cvtColor(frames[0].image, cv2.COLOR_BGR2GRAY)

    def opencv_log() -> None:
        cv2.Laplacian(cv2.GaussianBlur(grey, (9, 9), 9 / 7), cv2.CV_32F)

    baseline = _time_ms(opencv_log, TIMING_REPEATS)
    per_view = []
    for f in frames:

        def measure_frame(f: Frame = f) -> object:
            return measure(f.image, f.view, prompt=f.prompt)

        per_view.append(_time_ms(measure_frame, TIMING_REPEATS))
    figures["markers_features_ms"] = Figure(
        max(per_view), "ms", baseline, "<= 5 ms",
        "slowest view; median per view " + ", ".join(
            f"{v} {t:.2f}" for v, t in zip(VIEWS, per_view, strict=True)
        ) + "; baseline: cv2 GaussianBlur+Laplacian",
    )  # fmt: skip
    figures["log_edges_ms"] = Figure(
        _time_ms(lambda: edge_map(frames[0].image), TIMING_REPEATS), "ms", baseline, "<= 15 ms",
        "LoG 9×9 + zero crossings + hysteresis, full frame; baseline: cv2 GaussianBlur+Laplacian",
    )  # fmt: skip
    kernel = log_kernel(9)
    figures["log_convolution_ms"] = Figure(
        _time_ms(lambda: log_response(frames[0].image, kernel), TIMING_REPEATS), "ms", baseline,
        None, "the paper's kernel via cv2.filter2D alone",
    )  # fmt: skip
    report(f"  speed: measure {max(per_view):.2f} ms, cv2 LoG baseline {baseline:.2f} ms")

    # --- label error ---
    errors: dict[str, list[float]] = {}
    prompt_errors: dict[str, list[float]] = {}
    all_errors: list[float] = []
    expected = 0
    for view in VIEWS:
        for _ in range(CAPTURES_PER_VIEW):
            frame = camera.capture(well_presented(view, rng), view)
            result = measure(frame.image, view, prompt=frame.prompt)
            assert frame.truth is not None and frame.prompt is not None
            expected += len(VIEWS[view].measures)
            for joint, value in result.angles.items():
                i = hand.JOINT_INDEX[joint]
                all_errors.append(float(np.degrees(value - frame.truth[i])))
                if result.confidence[joint] < CONFIDENT:
                    continue
                errors.setdefault(joint, []).append(float(np.degrees(value - frame.truth[i])))
                prompt_errors.setdefault(joint, []).append(
                    float(np.degrees(frame.prompt[i] - frame.truth[i]))
                )
        report(f"  labels: {view} done")

    def rms(values: list[float]) -> float:
        return float(np.sqrt(np.mean(np.square(values))))

    confident = sum(len(v) for v in errors.values())
    n_captures = CAPTURES_PER_VIEW * len(VIEWS)
    figures["label_coverage"] = Figure(len(all_errors) / expected, "fraction", None, None,
                                       f"joints measured of those the views ask for, "
                                       f"{n_captures} captures")  # fmt: skip
    figures["label_coverage_confident"] = Figure(confident / expected, "fraction", None, None,
                                                 f"… with confidence >= {CONFIDENT}")  # fmt: skip
    figures["label_rms_deg.all_labels"] = Figure(
        rms(all_errors), "deg", None, None, "every measured angle, any confidence"
    )
    groups = {
        "flexion": [j for j in errors if j.split("_")[1] in ("mcp", "pip") and j[:5] != "thumb"],
        "dip": [j for j in errors if j.endswith("_dip")],
        "abduction": [j for j in errors if j.endswith("_abd") and j[:5] != "thumb"],
        "thumb": [j for j in errors if j.startswith("thumb")],
    }
    for group, joints in groups.items():
        e = [x for j in joints for x in errors[j]]
        p = [x for j in joints for x in prompt_errors[j]]
        if e:
            note = f"confidence >= {CONFIDENT}; baseline: the prompt as the label"
            figures[f"label_rms_deg.{group}"] = Figure(rms(e), "deg", rms(p), None, note)
    for joint in hand.JOINT_NAMES:
        if joint in errors:
            figures[f"label_rms_deg.{joint}"] = Figure(
                rms(errors[joint]), "deg", rms(prompt_errors[joint]), None,
                f"n={len(errors[joint])}, p90 {np.percentile(np.abs(errors[joint]), 90):.2f}°",
            )  # fmt: skip
    return figures
