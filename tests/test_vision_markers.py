"""Colour filtering (paper §6.2): masks, blobs, centroids, shape checks."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from handeyed.errors import VisionError
from handeyed.vision.layout import COLOURS
from handeyed.vision.markers import DEFAULT_THRESHOLDS, check_image, colour_masks, find_markers


def _disc(img: np.ndarray, x: float, y: float, r: float, bgr: tuple[int, int, int]) -> None:
    shift = 4  # sub-pixel centres: cv2 draws at 1/16 px
    cv2.circle(img, (round(x * 16), round(y * 16)), round(r * 16), bgr, -1, cv2.LINE_8, shift)


def _grey(h: int = 480, w: int = 640, level: int = 150) -> np.ndarray:
    return np.full((h, w, 3), level, np.uint8)


@pytest.mark.parametrize("colour", list(COLOURS))
def test_each_colour_mask_holds_only_its_own_marker(colour):
    img = _grey()
    for i, bgr in enumerate(COLOURS.values()):
        _disc(img, 40 + 70 * i, 60, 8, bgr)
        dim = tuple(int(c * 0.45) for c in bgr)  # the same sticker in shadow
        _disc(img, 40 + 70 * i, 160, 8, dim)  # type: ignore[arg-type]
    masks = colour_masks(img)
    i = list(COLOURS).index(colour)
    m = masks[colour] > 0
    assert m[60, 40 + 70 * i] and m[160, 40 + 70 * i]
    others = [40 + 70 * k for k in range(4) if k != i]
    assert not any(m[60, x] or m[160, x] for x in others)
    assert not m[5:30].any()  # grey background


def test_glove_and_background_greys_are_no_colour():
    rng = np.random.default_rng(1)
    img = np.clip(rng.normal(120, 30, (100, 100, 1)) + rng.uniform(-12, 12, 3), 0, 255)
    masks = colour_masks(img.astype(np.uint8))
    assert all(not m.any() for m in masks.values())


def test_centroids_are_sub_pixel_accurate():
    img = _grey()
    truth = [(50.3, 40.7, "red"), (120.6, 90.2, "green"), (200.1, 150.9, "blue"),
             (260.8, 60.4, "yellow")]  # fmt: skip
    for x, y, c in truth:
        _disc(img, x, y, 7.0, COLOURS[c])
    found, rejected = find_markers(img)
    assert not rejected
    assert sorted(m.colour for m in found) == sorted(c for _, _, c in truth)
    for x, y, c in truth:
        m = next(m for m in found if m.colour == c)
        assert np.hypot(m.x_px - x, m.y_px - y) < 0.15
        assert m.area_px == pytest.approx(np.pi * 49, rel=0.15)


def test_blobs_of_the_wrong_size_or_shape_are_rejected_with_a_reason():
    img = _grey()
    _disc(img, 60, 60, 30, COLOURS["red"])  # far too big
    cv2.line(img, (150, 20), (300, 40), COLOURS["green"], 3)  # a line, not a dot
    img[200, 200] = COLOURS["blue"]  # a speck: noise, silently ignored
    found, rejected = find_markers(img)
    assert found == []
    assert any("red" in r and "too large" in r for r in rejected)
    assert any("green" in r and "not marker-shaped" in r for r in rejected)


def test_two_touching_markers_are_split_when_the_marker_size_is_known():
    img = _grey()
    _disc(img, 100, 100, 7, COLOURS["yellow"])
    _disc(img, 113, 104, 7, COLOURS["yellow"])
    merged, _ = find_markers(img)
    assert len(merged) == 1
    split, _ = find_markers(img, marker_area=np.pi * 49)
    assert len(split) == 2
    xs = sorted(m.x_px for m in split)
    assert xs[0] == pytest.approx(100, abs=2.0) and xs[1] == pytest.approx(113, abs=2.0)


@pytest.mark.parametrize(
    ("image", "message"),
    [
        (np.zeros((0, 0, 3), np.uint8), "empty"),
        (np.zeros((40, 40), np.uint8), "H×W×3"),
        (np.zeros((40, 40, 4), np.uint8), "H×W×3"),
        (np.zeros((40, 40, 3), np.float32), "uint8"),
        (np.zeros((8, 8, 3), np.uint8), "too small"),
        ("frame.png", "numpy array"),
    ],
)
def test_bad_images_raise_vision_errors_that_say_why(image, message):
    with pytest.raises(VisionError, match=message):
        check_image(image)


def _rule_masks(img: np.ndarray) -> dict[str, np.ndarray]:
    """The module docstring's rules, pixel by pixel over the whole frame (the reference)."""
    b, g, r = (img[..., k].astype(int) for k in range(3))
    t = DEFAULT_THRESHOLDS
    m, lvl = t.margin, t.level

    def dominant(main: np.ndarray, o1: np.ndarray, o2: np.ndarray) -> np.ndarray:
        return (main - np.maximum(o1, o2) >= m) & (main >= lvl)

    low = np.minimum(r, g)
    yellow = (low - b >= m) & (low >= lvl) & (np.abs(r - g) <= t.yellow_rg)
    return {"red": dominant(r, g, b), "green": dominant(g, r, b), "blue": dominant(b, r, g),
            "yellow": yellow}  # fmt: skip


def test_masks_and_blobs_are_the_whole_frames_wherever_the_colours_lie():
    """The rules run only inside the box of pixels that can hold a colour: the masks are
    still the whole frame's, and blobs at the frame's corners and edges are found."""
    rng = np.random.default_rng(7)
    speckled = rng.integers(0, 256, (120, 160, 3)).astype(np.uint8)
    corners = _grey()  # cut by the frame's edges: a quarter of each disc shows
    for (x, y), colour in zip([(3, 3), (636, 3), (3, 476), (636, 476)], COLOURS, strict=True):
        _disc(corners, x, y, 7, COLOURS[colour])
    for img in (speckled, corners, _grey(60, 80)):
        masks, reference = colour_masks(img), _rule_masks(img)
        for colour in COLOURS:
            assert masks[colour].shape == img.shape[:2] and masks[colour].dtype == np.uint8
            assert np.array_equal(masks[colour] > 0, reference[colour]), colour
    found, _ = find_markers(corners)
    assert sorted(m.colour for m in found) == sorted(COLOURS)
    assert all(m.x_px < 6 or m.x_px > 634 for m in found)
    assert find_markers(_grey(60, 80)) == ([], [])
