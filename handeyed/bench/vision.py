"""``handeyed bench vision``: pipeline speed per 640×480 frame and the labels' own error.

Speed: marker detection + features (the whole ``measure`` call, fingertip edges included) and
the full-frame LoG edge map, each beside OpenCV's own ``GaussianBlur`` + ``Laplacian`` on the
same frame; on curled side views also the outline stage (:mod:`handeyed.vision.links`).
Label error: per joint, RMS (degrees) of the measured angle against the truth the synthetic
camera rendered, over a few hundred synthetic captures of well-presented poses; the baseline
is the error of taking the prompt itself as the label (what the user was asked to do, not what
the hand did). Curled postures (MCP ≥ 45°, fists) are scored apart, markers alone (before the
outline stage) against markers with outlines, and the two-view thumb TM angles against each
view alone.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from handeyed.bench import Figure, Report, median

if TYPE_CHECKING:
    from handeyed.records import Frame
    from handeyed.vision.synthetic import SyntheticCamera

CAPTURES_PER_VIEW = 75
#: Labels at or above this confidence are the ones a fit should use (and are scored per joint).
CONFIDENT = 0.3
TIMING_REPEATS = 40
#: Poses timed per view (each ``SPEED_REPEATS`` times, its median taken): one frame alone
#: says more about its pose than about the view (which fingers need the outline stage).
SPEED_POSES = 6
SPEED_REPEATS = 12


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
    # Its own camera and poses: the label error below stays on the same captures.
    full, markers_only = _view_speed(SyntheticCamera(2028), np.random.default_rng(2028))
    slowest = max(full, key=full.__getitem__)
    figures["markers_features_ms"] = Figure(
        full[slowest], "ms", baseline, "<= 5 ms",
        f"slowest view, median over {SPEED_POSES} poses; per view " + ", ".join(
            f"{v} {full[v]:.2f}" for v in VIEWS
        ) + f"; without the outline stage {markers_only[slowest]:.2f} ms in {slowest}, at most "
        f"{max(markers_only.values()):.2f} ms ({max(markers_only, key=markers_only.__getitem__)})"
        "; baseline: cv2 GaussianBlur+Laplacian",
    )  # fmt: skip
    figures.update(_curled_speed(camera, baseline))
    figures["log_edges_ms"] = Figure(
        _time_ms(lambda: edge_map(frames[0].image), TIMING_REPEATS), "ms", baseline, "<= 15 ms",
        "LoG 9×9 + zero crossings + hysteresis, full frame; baseline: cv2 GaussianBlur+Laplacian",
    )  # fmt: skip
    kernel = log_kernel(9)
    figures["log_convolution_ms"] = Figure(
        _time_ms(lambda: log_response(frames[0].image, kernel), TIMING_REPEATS), "ms", baseline,
        None, "the paper's kernel via cv2.filter2D alone",
    )  # fmt: skip
    report(
        f"  speed: measure {full[slowest]:.2f} ms ({slowest}), cv2 LoG baseline {baseline:.2f} ms"
    )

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
        "wrist": [j for j in errors if j.startswith("wrist")],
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
    figures.update(_curled_labels(report))
    figures.update(_two_view_tm(report))
    return figures


#: Curled postures (MCP°, PIP°) for the outline stage; with the fist and the power grasp.
CURLED = ((45, 55), (60, 70), (75, 85), (90, 100), (60, 0), (90, 0), (0, 60), (0, 90), (45, 100))
CURLED_REPEATS = 3


def _view_speed(camera: SyntheticCamera, rng: np.random.Generator,
                ) -> tuple[dict[str, float], dict[str, float]]:  # fmt: skip
    """Per view, the median ``measure`` time (ms) over :data:`SPEED_POSES` well-presented
    poses, with the outline stage and without it."""
    from handeyed.poses import well_presented
    from handeyed.vision.pipeline import measure
    from handeyed.vision.views import VIEWS

    full: dict[str, float] = {}
    markers_only: dict[str, float] = {}
    for view in VIEWS:
        times: dict[bool, list[float]] = {True: [], False: []}
        for _ in range(SPEED_POSES):
            f = camera.capture(well_presented(view, rng), view)
            for outlines in (True, False):

                def measure_frame(f: Frame = f, outlines: bool = outlines) -> object:
                    return measure(f.image, f.view, prompt=f.prompt, outlines=outlines)

                times[outlines].append(_time_ms(measure_frame, SPEED_REPEATS))
        full[view], markers_only[view] = median(times[True]), median(times[False])
    return full, markers_only


def _curled_frames(camera: SyntheticCamera, repeats: int) -> list[Frame]:
    from handeyed.poses import flexion_pose, named_pose

    poses = [flexion_pose(m, p) for m, p in CURLED]
    poses += [named_pose("fist"), named_pose("power_grasp")]
    return [camera.capture(pose, view) for _ in range(repeats) for pose in poses
            for view in ("side_radial", "side_ulnar")]  # fmt: skip


def _curled_speed(camera: SyntheticCamera, baseline: float) -> dict[str, Figure]:
    """The outline stage's cost on curled side views (where it runs)."""
    from handeyed.vision.links import outline_map
    from handeyed.vision.pipeline import measure

    frames = _curled_frames(camera, 1)[:8]
    with_outlines, without, edges = [], [], []
    for f in frames:

        def full(f: Frame = f) -> object:
            return measure(f.image, f.view, prompt=f.prompt)

        def markers(f: Frame = f) -> object:
            return measure(f.image, f.view, prompt=f.prompt, outlines=False)

        def outline(f: Frame = f) -> object:
            return outline_map(f.image, (0, 0, f.image.shape[1], f.image.shape[0]))

        with_outlines.append(_time_ms(full, 10))
        without.append(_time_ms(markers, 10))
        edges.append(_time_ms(outline, 10))
    return {
        "curled_markers_features_ms": Figure(
            median(without), "ms", baseline, "<= 5 ms",
            "curled side views, markers only (outlines=False), median of 8 frames",
        ),
        "curled_with_outlines_ms": Figure(
            median(with_outlines), "ms", median(without), None,
            f"the same frames with the outline stage; slowest {max(with_outlines):.2f} ms; "
            "baseline: markers only",
        ),
        "outline_edges_ms": Figure(
            median(edges), "ms", baseline, "<= 15 ms",
            "outline edge map (LoG at the outline thresholds + the pixels near an edge), full "
            "frame; the pipeline computes it on each chained finger's box only",
        ),
    }  # fmt: skip


def _curled_labels(report: Report) -> dict[str, Figure]:
    """Label error and count on curled postures, markers alone (before) and with outlines."""
    from handeyed import hand
    from handeyed.vision.pipeline import measure
    from handeyed.vision.synthetic import SyntheticCamera

    camera = SyntheticCamera(2027)
    groups = {"mcp": "_mcp", "pip": "_pip", "dip": "_dip", "cmc": "_cmc"}
    err: dict[tuple[bool, str], list[float]] = {}
    prompt_err: dict[str, list[float]] = {}
    frames = _curled_frames(camera, CURLED_REPEATS)
    for f in frames:
        truth, prompt = f.truth, f.prompt
        assert truth is not None and prompt is not None
        for outlines in (False, True):
            result = measure(f.image, f.view, prompt=prompt, outlines=outlines)
            for joint, value in result.angles.items():
                if result.confidence[joint] < CONFIDENT or joint.startswith("thumb"):
                    continue
                group = next((g for g, end in groups.items() if joint.endswith(end)), None)
                if group is None:
                    continue
                i = hand.JOINT_INDEX[joint]
                err.setdefault((outlines, group), []).append(float(np.degrees(value - truth[i])))
                if outlines:
                    prompt_err.setdefault(group, []).append(float(np.degrees(prompt[i] - truth[i])))
    report(f"  curled: {len(frames)} side-view captures done")
    out: dict[str, Figure] = {}
    n_frames = len(frames)
    for group in groups:
        before, after = err.get((False, group), []), err.get((True, group), [])
        if not after:
            continue
        rms_before = float(np.sqrt(np.mean(np.square(before)))) if before else None
        out[f"curled_label_rms_deg.{group}"] = Figure(
            float(np.sqrt(np.mean(np.square(after)))), "deg", rms_before, None,
            f"{len(after)} labels with outlines vs {len(before)} from markers alone "
            f"(baseline) on {n_frames} curled captures; prompt as label "
            f"{np.sqrt(np.mean(np.square(prompt_err[group]))):.2f}°",
        )  # fmt: skip
        out[f"curled_labels.{group}"] = Figure(
            float(len(after)),
            "labels",
            float(len(before)),
            None,
            "confidence >= 0.3, with outlines; baseline: markers alone",
        )
    return out


def _two_view_tm(report: Report) -> dict[str, Figure]:
    """Thumb TM angles from the back and thumb views of one pose, against each view alone."""
    from handeyed import hand
    from handeyed.errors import VisionError
    from handeyed.vision.pipeline import measure
    from handeyed.vision.synthetic import SyntheticCamera
    from handeyed.vision.thumb_tm import combine_thumb_tm

    j = hand.JOINT_INDEX
    camera = SyntheticCamera(2028)
    rng = np.random.default_rng(2028)
    single: dict[str, list[float]] = {"flex": [], "abd": []}
    both: dict[str, list[float]] = {"flex": [], "abd": []}
    for _ in range(40):
        prompt = np.zeros(len(hand.JOINT_NAMES))
        for name, lo, hi in (("thumb_tm_flex", 0, 40), ("thumb_tm_abd", 10, 50),
                             ("thumb_mcp", 0, 30), ("thumb_ip", 0, 30)):  # fmt: skip
            prompt[j[name]] = np.radians(rng.uniform(lo, hi))
        truth = prompt.copy()
        for name in ("thumb_tm_flex", "thumb_tm_abd"):
            truth[j[name]] += np.radians(rng.normal(0.0, 6.0))
        truth = hand.clip_to_range(truth)
        try:
            back = measure(camera.capture(truth, "back").image, "back", prompt=prompt)
            thumb = measure(camera.capture(truth, "thumb").image, "thumb", prompt=prompt)
            tm = combine_thumb_tm(back, thumb)
        except VisionError:
            continue
        for key, joint, value, result in (("flex", "thumb_tm_flex", tm.flex, thumb),
                                          ("abd", "thumb_tm_abd", tm.abd, back)):  # fmt: skip
            single[key].append(float(np.degrees(result.angles[joint] - truth[j[joint]])))
            both[key].append(float(np.degrees(value - truth[j[joint]])))
    report(f"  two-view TM: {len(both['abd'])} poses")

    def rms(v: list[float]) -> float:
        return float(np.sqrt(np.mean(np.square(v))))

    return {
        f"two_view_tm_rms_deg.{key}": Figure(
            rms(both[key]), "deg", rms(single[key]), None,
            f"{len(both[key])} poses, thumb 6° (σ) off the prompt, held by the synthetic user; "
            "baseline: the one view alone",
        )
        for key in ("flex", "abd") if both[key]
    }  # fmt: skip
