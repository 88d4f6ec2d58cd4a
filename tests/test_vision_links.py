"""Labels over the whole range: curled fingers from their outlines, the palm arch, thumb TM
from two views, and bad frames (handeyed/vision/links.py, features.py, thumb_tm.py).

Stated, on frames of the synthetic renderer:

* outline link directions (two parallel outline edges, paper §6.3) on curled fingers (MCP 90°,
  PIP 100°, both, a fist; side views, rendered exactly, links whose outline the prompt shows
  ≥ 60%): at least 75% of the links found, median 2-D direction error <= 1.5° and >= 85%
  of them within 3° (measured: 27 of 28 found, median 0.9°, 85% within 3°, the worst 7.1°);
* outline MCP labels of curled fingers (MCP >= 60°) where the markers give none: RMS <= 3.5°
  rendered exactly (measured 2.8°), <= 5.5° held by the synthetic user (2.5° hand turn per
  axis, 3° per joint; measured 4.0°: the turned hand tilts the flexion plane the outline is
  back-projected onto);
* a hooked finger (MCP 5°, PIP 95°, side_ulnar, rendered exactly), whose DIP marker is hidden
  so its PIP centre is placed from the PIP marker: ring PIP and DIP from the outlines within
  3° (measured +1.3° and -1.1°; +9.0° and -9.4° when the middle phalanx was searched from the
  centre placed with the proximal link alone, 6 mm off);
* palm arch (ring and pinky CMC against the middle metacarpal, side_ulnar): RMS <= 1° rendered
  exactly (measured 0.4°), <= 3° held (measured 2.0°);
* thumb TM abduction from the back and thumb views together: RMS at least 25% lower than the
  back view alone when the thumb is 6° (σ) off the prompt (measured 8.2° → 5.5°); TM flexion
  within 0.5° of the thumb view alone (measured 3.9° → 4.1°: the gain is the abduction's);
* coverage, a sweep from flat to fist in both side views (held): MCP labels over >= 90% of
  0..90° for every long finger, PIP over >= 80% of 0..100° for ring and pinky (>= 40% for
  index and middle, which the thumb hides in side_radial), DIP over >= 25% of 0..80°; the
  outlines add PIP range the markers alone do not reach.
"""

from __future__ import annotations

import numpy as np
import pytest
from thumb_poses import thumb_off_prompt

from handeyed import hand
from handeyed.errors import VisionError
from handeyed.poses import FLEXION_LEVELS, named_pose
from handeyed.vision import links
from handeyed.vision.identify import expected_layout
from handeyed.vision.pipeline import measure
from handeyed.vision.result import VisionResult
from handeyed.vision.synthetic import SyntheticCamera
from handeyed.vision.thumb_tm import combine_thumb_tm
from handeyed.vision.views import VIEWS

J = hand.JOINT_INDEX
CONFIDENT = 0.3
SIDES = ("side_radial", "side_ulnar")


def _flexion(mcp: float, pip: float) -> np.ndarray:
    """All four fingers curled (degrees), DIP 2/3 PIP, the palm arch and thumb as the
    calibration's flexion prompts have them."""
    from handeyed.poses import flexion_pose

    return flexion_pose(mcp, pip)


CURLED = (("mcp90", _flexion(90, 0)), ("pip100", _flexion(0, 100)),
          ("fist", named_pose("fist")), ("mcp90_pip100", _flexion(90, 100)))  # fmt: skip


def _rms(e) -> float:
    return float(np.sqrt(np.mean(np.square(e))))


def _label_errors(result: VisionResult, truth: np.ndarray, joints) -> dict[str, float]:
    return {j: float(np.degrees(result.angles[j] - truth[J[j]])) for j in joints
            if j in result.angles and result.confidence[j] >= CONFIDENT}  # fmt: skip


# --- parallel outline edges -----------------------------------------------------------------


def test_parallel_outlines_give_the_link_direction_on_curled_fingers():
    camera = SyntheticCamera(seed=21)
    rng = np.random.default_rng(1)
    errors, tried = [], 0
    for _, pose in CURLED:
        for view in SIDES:
            frame = camera.capture(pose, view, exact=True)
            layout = expected_layout(view, prompt=frame.prompt)
            geom, cam = layout.geometry, layout.camera
            visible = links.outline_visibility(geom, cam)
            outline = links.outline_map(frame.image, (0, 0, 640, 480))
            for i, part in enumerate(geom.cap_part):
                if part.startswith("thumb") or part.endswith("_0") or visible.get(part, 0) < 0.6:
                    continue
                a, b, r = geom.cap_a[i], geom.cap_b[i], float(geom.cap_r[i])
                along = (b - a) / np.linalg.norm(b - a)
                length = float(np.linalg.norm(b - a))
                uv, z = cam.project(np.vstack([a + (0.1 * length + 0.5 * r) * along,
                                               a + 0.9 * length * along]))  # fmt: skip
                true_dir = (uv[1] - uv[0]) / np.linalg.norm(uv[1] - uv[0])
                # Candidates start off the truth: turned by up to 8°, shifted by up to 3 px.
                base = np.arctan2(true_dir[1], true_dir[0]) + np.radians(rng.uniform(-8, 8))
                turns = base + np.radians(np.arange(-20.0, 20.1, 1.5))
                normal = np.array([-true_dir[1], true_dir[0]])
                start = uv[0] + rng.uniform(-3, 3) * normal
                span = float(np.linalg.norm(uv[1] - uv[0]))
                ends = start + span * np.column_stack([np.cos(turns), np.sin(turns)])
                cands = np.stack([np.repeat(start[None], len(turns), 0), ends], axis=1)
                radius_px = np.full(len(turns), cam.fx * r / float(z.mean()))
                tried += 1
                found = links.find_link(outline, cands, radius_px)
                if found is None:
                    continue
                link = found[1]
                assert 0.0 <= link.confidence <= 1.0
                assert abs(link.width_px - 2 * radius_px[0]) <= links.WIDTH_TOL * 2 * radius_px[0]
                cos = abs(float(link.direction_uv @ true_dir))
                errors.append(float(np.degrees(np.arccos(min(1.0, cos)))))
    errors = np.array(errors)
    assert tried >= 20
    assert len(errors) >= 0.75 * tried, f"{len(errors)} of {tried} links found"
    assert np.median(errors) <= 1.5, np.round(errors, 2)
    assert np.mean(errors <= 3.0) >= 0.85, np.round(errors, 2)


def test_outline_visibility_follows_occlusion():
    # From the little-finger side, curled: the pinky's proximal outline shows, the index's
    # (behind three fingers) does not.
    layout = expected_layout("side_ulnar", prompt=_flexion(90, 100))
    visible = links.outline_visibility(layout.geometry, layout.camera)
    assert visible["pinky_1"] >= 0.8
    assert visible["index_1"] <= 0.2
    flat = expected_layout("back", prompt=np.zeros(25))
    seen = links.outline_visibility(flat.geometry, flat.camera)
    # (the proximal phalanges touch their neighbours' knuckles: only partly free)
    assert all(seen[f"{f}_{k}"] >= 0.8 for f in hand.LONG_FINGERS for k in (2, 3))


def _curled_mcp_errors(camera: SyntheticCamera, exact: bool) -> list[float]:
    errs: list[float] = []
    for mcp, pip in ((60, 70), (75, 85), (90, 100), (70, 0), (90, 0), (80, 40), (65, 100)):
        for view in SIDES:
            frame = camera.capture(_flexion(mcp, pip), view, exact=exact)
            markers = measure(frame.image, view, prompt=frame.prompt, outlines=False)
            both = measure(frame.image, view, prompt=frame.prompt)
            new = [j for j in both.angles if j not in markers.angles and j.endswith("_mcp")]
            errs += _label_errors(both, frame.truth, new).values()
    return errs


def test_outlines_label_curled_mcp_joints_the_markers_cannot():
    exact = _curled_mcp_errors(SyntheticCamera(seed=41), exact=True)
    held = _curled_mcp_errors(SyntheticCamera(seed=41), exact=False)
    assert len(exact) >= 6 and len(held) >= 6
    assert _rms(exact) <= 3.5, np.round(exact, 1)
    assert _rms(held) <= 5.5, np.round(held, 1)


def test_a_hooked_fingers_pip_and_dip_from_the_pip_centre_placed_with_both_links():
    camera = SyntheticCamera(seed=7)
    frame = camera.capture(_flexion(5, 95), "side_ulnar", exact=True)
    joints = ("ring_pip", "ring_dip")
    markers_only = measure(frame.image, "side_ulnar", prompt=frame.prompt, outlines=False)
    assert not set(joints) & set(markers_only.angles)  # the outlines' labels
    result = measure(frame.image, "side_ulnar", prompt=frame.prompt)
    errors = {j: float(np.degrees(result.angles[j] - frame.truth[J[j]]))
              for j in joints if j in result.angles}  # fmt: skip
    assert set(errors) == set(joints), result.unmeasured
    assert all(abs(e) <= 3.0 for e in errors.values()), errors


def test_outline_labels_say_why_when_they_cannot():
    camera = SyntheticCamera(seed=3)
    frame = camera.capture(named_pose("fist"), "side_radial")
    result = camera.measure(frame)
    for joint in VIEWS["side_radial"].measures:
        assert (joint in result.angles) != (joint in result.unmeasured), joint
    outline_reasons = [why for why in result.unmeasured.values() if "outline:" in why]
    assert outline_reasons  # the hidden curled links are explained, not guessed
    assert any("hidden" in why or "parallel" in why or "before it" in why
               for why in outline_reasons)  # fmt: skip


# --- palm arch ------------------------------------------------------------------------------


def _arched(mcp: float, pip: float, pinky_cmc: float) -> np.ndarray:
    a = _flexion(mcp, pip)
    for joint, weight in hand.ARCH_WEIGHTS.items():
        a[J[joint]] = np.radians(pinky_cmc) * weight
    return a


@pytest.mark.parametrize(("exact", "bound"), [(True, 1.0), (False, 3.0)])
def test_palm_arch_from_the_metacarpal_markers(exact, bound):
    camera = SyntheticCamera(seed=5)
    rng = np.random.default_rng(3)
    errs = []
    for mcp, pip in FLEXION_LEVELS[:5] * 2:
        frame = camera.capture(_arched(mcp, pip, rng.uniform(0, 25)), "side_ulnar", exact=exact)
        result = camera.measure(frame)
        errs += _label_errors(result, frame.truth, ("ring_cmc", "pinky_cmc")).values()
    assert len(errs) >= 12
    assert _rms(errs) <= bound, np.round(errs, 1)


def test_an_impossible_arch_is_not_a_label():
    # The pinky metacarpal marker taken from somewhere else: far outside the CMC's range.
    camera = SyntheticCamera(seed=6)
    frame = camera.capture(_arched(30, 40, 10), "side_ulnar", exact=True)
    good = camera.measure(frame)
    assert "pinky_cmc" in good.angles
    image = frame.image.copy()
    meta = next(m for m in good.markers if m.point == "pinky_meta")
    x, y = int(round(meta.x_px)), int(round(meta.y_px))
    patch = image[y - 6 : y + 7, x - 6 : x + 7].copy()
    image[y - 6 : y + 7, x - 6 : x + 7] = image[y - 6 + 40 : y + 7 + 40, x - 6 : x + 7]
    image[y - 6 + 14 : y + 7 + 14, x - 6 : x + 7] = patch  # the marker moved 14 px palmar
    moved = measure(image, "side_ulnar", prompt=frame.prompt)
    if "pinky_cmc" in moved.angles:
        assert abs(np.degrees(moved.angles["pinky_cmc"] - frame.truth[J["pinky_cmc"]])) > 5
        assert np.degrees(moved.angles["pinky_cmc"]) <= 25 + 8
    else:
        assert "pinky_cmc" in moved.unmeasured


# --- thumb TM from two views ----------------------------------------------------------------


def test_two_views_of_one_pose_give_better_tm_angles():
    camera = SyntheticCamera(seed=31)
    rng = np.random.default_rng(31)
    single = {"thumb_tm_flex": [], "thumb_tm_abd": []}
    both = {"thumb_tm_flex": [], "thumb_tm_abd": []}
    for _ in range(16):
        prompt, truth = thumb_off_prompt(rng)
        back = measure(camera.capture(truth, "back", exact=True).image, "back", prompt=prompt)
        thumb = measure(camera.capture(truth, "thumb", exact=True).image, "thumb", prompt=prompt)
        try:
            tm = combine_thumb_tm(back, thumb)
        except VisionError as err:
            assert "did not measure" in str(err)
            continue
        for joint, value, result in (("thumb_tm_flex", tm.flex, thumb),
                                     ("thumb_tm_abd", tm.abd, back)):  # fmt: skip
            single[joint].append(np.degrees(result.angles[joint] - truth[J[joint]]))
            both[joint].append(np.degrees(value - truth[J[joint]]))
        assert 0 <= tm.flex_confidence <= 1 and 0 <= tm.abd_confidence <= 1
    assert len(both["thumb_tm_abd"]) >= 8
    assert _rms(both["thumb_tm_abd"]) <= 0.75 * _rms(single["thumb_tm_abd"])
    assert _rms(both["thumb_tm_flex"]) <= _rms(single["thumb_tm_flex"]) + 0.5


def test_two_view_combination_refuses_the_wrong_views():
    camera = SyntheticCamera(seed=32)
    frame = camera.capture(np.zeros(25), "back", exact=True)
    back = camera.measure(frame)
    with pytest.raises(VisionError, match="combine a 'back' and a 'thumb' view"):
        combine_thumb_tm(back, back)
    blind = VisionResult("thumb", [], {}, {}, {"thumb_tm_flex": "marker thumb_meta not found"})
    with pytest.raises(VisionError, match="did not measure thumb_tm_flex"):
        combine_thumb_tm(back, blind)


def test_observations_survive_json():
    camera = SyntheticCamera(seed=33)
    result = camera.measure(camera.capture(np.zeros(25), "back", exact=True))
    assert "thumb_tm_abd" in result.observations
    again = VisionResult.from_json(result.to_json())
    assert again.observations == result.observations


# --- coverage over the range of motion ------------------------------------------------------


@pytest.fixture(scope="module")
def sweep():
    """Flat to fist in both side views, held by the synthetic user: labels (confidence >=
    0.3) with and without the outlines, joint → list of true angles (degrees)."""
    camera = SyntheticCamera(seed=5)
    poses = [_flexion(m, p) for m, p in FLEXION_LEVELS]
    poses += [_flexion(m, 0) for m in (30, 60, 90)] + [_flexion(0, p) for p in (30, 60, 90)]
    poses += [named_pose("fist"), named_pose("power_grasp")]
    out: dict[bool, dict[str, list[float]]] = {True: {}, False: {}}
    for pose in poses:
        for view in SIDES:
            frame = camera.capture(pose, view)
            for outlines in (True, False):
                result = measure(frame.image, view, prompt=frame.prompt, outlines=outlines)
                for joint, conf in result.confidence.items():
                    if conf >= CONFIDENT:
                        out[outlines].setdefault(joint, []).append(
                            float(np.degrees(frame.truth[J[joint]]))
                        )
    return out


def _covered(values: list[float], joint: str) -> float:
    j = hand.JOINT_BY_NAME[joint]
    lo, hi = max(0.0, np.degrees(j.lower)), np.degrees(j.upper)
    return (min(max(values), hi) - max(min(values), lo)) / (hi - lo) if values else 0.0


@pytest.mark.parametrize(
    ("level", "fingers", "least"),
    [("mcp", hand.LONG_FINGERS, 0.9), ("pip", ("ring", "pinky"), 0.8),
     ("pip", ("index", "middle"), 0.4), ("dip", hand.LONG_FINGERS, 0.25)],
)  # fmt: skip
def test_labels_cover_the_range_of_motion(sweep, level, fingers, least):
    for finger in fingers:
        joint = f"{finger}_{level}"
        covered = _covered(sweep[True].get(joint, []), joint)
        assert covered >= least, f"{joint}: {covered:.0%} of its range"


def test_outlines_extend_the_pip_range(sweep):
    for joint in ("ring_pip", "pinky_pip"):
        assert _covered(sweep[True][joint], joint) >= _covered(sweep[False][joint], joint) + 0.2


# --- bad frames -----------------------------------------------------------------------------


def _bad_frames():
    import cv2

    camera = SyntheticCamera(seed=51)
    frame = camera.capture(_flexion(75, 85), "side_ulnar")
    img = frame.image
    kernel = np.zeros((15, 15), np.float32)
    kernel[7, :] = 1.0 / 15  # 15 px horizontal motion blur
    yield "motion blur", cv2.filter2D(img, -1, kernel), frame.prompt
    yield (
        "white balance",
        np.clip(img * np.array([0.55, 1.0, 1.6]), 0, 255).astype(np.uint8),
        frame.prompt,
    )
    yield "colour channels swapped", img[:, :, ::-1].copy(), frame.prompt
    yield "all black", np.zeros_like(img), frame.prompt
    yield "all white", np.full_like(img, 255), frame.prompt
    yield "no hand", camera._background().astype(np.uint8), frame.prompt
    rng = np.random.default_rng(0)
    yield "noise", rng.integers(0, 256, img.shape, dtype=np.uint8), frame.prompt
    yield "wrong prompt", img, _flexion(0, 0)


@pytest.mark.parametrize(("kind", "image", "prompt"), list(_bad_frames()),
                         ids=lambda x: x if isinstance(x, str) else "")  # fmt: skip
def test_bad_frames_are_skipped_with_a_reason(kind, image, prompt):
    try:
        result = measure(image, "side_ulnar", prompt=prompt)
    except VisionError as err:
        assert str(err)  # the documented error, with its reason
        return
    for joint in VIEWS["side_ulnar"].measures:
        assert (joint in result.angles) != (joint in result.unmeasured), (kind, joint)
        if joint in result.unmeasured:
            assert result.unmeasured[joint]
    for joint, value in result.angles.items():
        assert np.isfinite(value) and 0.0 <= result.confidence[joint] <= 1.0, (kind, joint)


def test_the_outline_maps_near_edge_pixels_are_the_distance_transforms_within_on_edge_px() -> None:
    """The pixels near an edge (a dilation, for speed) are exactly those a distance transform
    puts within ON_EDGE_PX of one, on a rendered frame and on scattered specks."""
    import cv2

    camera = SyntheticCamera(5)
    frame = camera.capture(named_pose("fist"), "side_ulnar")
    h, w = frame.image.shape[:2]
    outline = links.outline_map(frame.image, (0, 0, w, h))
    specks = np.random.default_rng(5).random((120, 160)) < 0.02
    speck_map = links.outline_map(np.dstack([specks.astype(np.uint8) * 200] * 3), (0, 0, 160, 120))
    assert outline.edges.sum() > 500 and speck_map.edges.sum() > 50
    for om in (outline, speck_map):
        distance = cv2.distanceTransform((~om.edges).astype(np.uint8), cv2.DIST_L2, 5)
        assert np.array_equal(om.near, distance <= links.ON_EDGE_PX)


def test_edge_points_in_a_box_and_line_coverage_match_a_whole_map_search() -> None:
    """A side's edge pixels come from its box of the edge map, and samples off the map are
    off every edge: the same as testing every edge pixel and every sample (the reference)."""
    frame = SyntheticCamera(5).capture(named_pose("fist"), "side_radial")
    outline = links.outline_map(frame.image, (200, 150, 460, 400))
    pts = outline.points
    assert len(pts) > 500
    rng = np.random.default_rng(3)
    for _ in range(200):
        lo = rng.uniform(150, 480, 2)
        hi = lo + rng.uniform(0, 80, 2)
        inside = (pts[:, 0] >= lo[0]) & (pts[:, 0] <= hi[0]) & (pts[:, 1] >= lo[1])
        inside &= pts[:, 1] <= hi[1]
        assert np.array_equal(links._edge_points_in(outline, lo, hi), pts[inside])
    assert len(links._edge_points_in(outline, np.array([np.nan, 0.0]), np.ones(2))) == 0
    xs, ys = rng.uniform(150, 500, (2, 40, links.LINE_SAMPLES))  # partly off the map
    h, w = outline.near.shape
    col = np.round(xs - outline.origin[0]).astype(int)
    row = np.round(ys - outline.origin[1]).astype(int)
    on_map = (col >= 0) & (col < w) & (row >= 0) & (row < h)
    near = on_map & outline.near[row.clip(0, h - 1), col.clip(0, w - 1)]
    assert 0 < on_map.mean() < 1
    assert np.array_equal(links._coverage(outline, xs, ys), near.mean(axis=-1))
