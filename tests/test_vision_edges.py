"""LoG edges (paper §6.3): kernel normalisation, zero crossings, hysteresis, segments."""

from __future__ import annotations

import numpy as np
import pytest

from handeyed.errors import VisionError
from handeyed.vision.edges import (
    edge_map,
    hysteresis,
    line_segments,
    log_kernel,
    log_response,
    zero_crossings,
)


@pytest.mark.parametrize("size", [3, 5, 7, 9, 11, 13, 15])
def test_kernel_positive_part_sums_to_one_negative_to_minus_one(size):
    k = log_kernel(size)
    assert k.shape == (size, size)
    assert k[k > 0].sum() == pytest.approx(1.0, abs=1e-5)
    assert k[k < 0].sum() == pytest.approx(-1.0, abs=1e-5)
    assert k.sum() == pytest.approx(0.0, abs=1e-5)
    c = size // 2
    assert k[c, c] == k.max() > 0  # centre-surround: positive centre
    np.testing.assert_allclose(k, k.T, atol=1e-7)  # radially symmetric
    np.testing.assert_allclose(k, k[::-1, ::-1], atol=1e-7)


def test_kernel_default_sigma_is_a_seventh_of_the_size():
    np.testing.assert_array_equal(log_kernel(9), log_kernel(9, 9 / 7))
    assert not np.allclose(log_kernel(9), log_kernel(9, 2.0))


@pytest.mark.parametrize("size", [1, 2, 4, 17, 9.0])
def test_kernel_rejects_sizes_outside_the_paper_range(size):
    with pytest.raises(ValueError, match="odd integer in 3..15"):
        log_kernel(size)


def test_flat_image_gives_zero_response_and_no_edges():
    img = np.full((40, 50), 117, np.uint8)
    assert np.abs(log_response(img, log_kernel(9))).max() < 1e-3
    assert not edge_map(img).edges.any()


def test_step_edge_is_found_on_the_step_and_nowhere_else():
    img = np.full((60, 80), 60, np.uint8)
    img[:, 40:] = 160
    em = edge_map(img)
    cols = np.nonzero(em.edges.any(axis=0))[0]
    assert set(cols) <= {39, 40}
    assert em.edges[:, 39:41].any(axis=1).all()  # one unbroken edge down the whole image


def test_zero_crossings_match_a_naive_reference():
    rng = np.random.default_rng(4)
    r = rng.normal(size=(23, 31)).astype(np.float32)
    got = zero_crossings(r)
    want = np.zeros_like(r)
    for y in range(r.shape[0]):
        for x in range(r.shape[1]):
            for dy, dx in ((0, 1), (1, 0)):
                yy, xx = y + dy, x + dx
                if yy >= r.shape[0] or xx >= r.shape[1]:
                    continue
                a, b = r[y, x], r[yy, xx]
                if (a < 0) != (b < 0):
                    jump = abs(a - b)
                    if abs(a) <= abs(b):
                        want[y, x] = max(want[y, x], jump)
                    else:
                        want[yy, xx] = max(want[yy, xx], jump)
    np.testing.assert_allclose(got, want, rtol=1e-6)


def test_noise_makes_crossings_that_hysteresis_removes():
    rng = np.random.default_rng(7)
    img = np.clip(128 + rng.normal(0, 3.0, (120, 160)), 0, 255).astype(np.uint8)
    em = edge_map(img)
    assert (em.strength > 0).sum() > 1000  # noise alone crosses zero everywhere …
    assert em.edges.sum() == 0  # … and none of it survives the thresholds


def test_hysteresis_keeps_weak_crossings_only_when_connected_to_a_strong_one():
    s = np.zeros((20, 40), np.float32)
    s[5, 2:30] = 3.0  # a weak line …
    s[5, 2] = 10.0  # … touching one strong crossing
    s[12, 2:30] = 3.0  # the same weak line, alone
    s[16, 30] = 10.0  # a lone strong crossing
    edges = hysteresis(s, low=2.0, high=8.0)
    assert edges[5, 2:30].all()
    assert not edges[12].any()
    assert edges[16, 30]
    assert edges.sum() == 28 + 1


def _fading_step(contrast: np.ndarray) -> np.ndarray:
    """A vertical step at column 60 whose height (grey levels) is ``contrast[row]``."""
    img = np.full((len(contrast), 120), 100.0)
    img[:, 60:] += contrast[:, None]
    return np.clip(img, 0, 255).astype(np.uint8)


def test_weak_edge_connected_to_a_strong_one_is_kept_on_images():
    # One edge fading from 100 grey levels (rows 0-29) to 12 (row 79): its weak end survives
    # because it is connected to its strong start; the same weak end alone does not.
    contrast = np.concatenate([np.full(30, 100.0), np.linspace(100.0, 12.0, 50)])
    strength = zero_crossings(log_response(_fading_step(contrast), log_kernel(9)))
    per_row = strength[:, 56:64].max(axis=1)
    high = float(per_row[45])  # rows below 45 are weak …
    low = 0.5 * float(per_row[5:75].min())  # … but all above low (the ends excepted)
    assert (per_row[46:] < high).all() and (per_row[:30] > high).all()
    kept = edge_map(_fading_step(contrast), low=low, high=high).edges
    assert kept[5:75, 56:64].any(axis=1).all()
    weak_only = np.minimum(contrast, contrast[50])  # nowhere as strong as rows 0-29
    gone = edge_map(_fading_step(weak_only), low=low, high=high).edges
    assert not gone.any()


def test_segments_approximate_a_straight_edge_with_one_long_line():
    img = np.full((100, 100), 50, np.uint8)
    img[:, 50:] = 200
    segs = edge_map(img).segments(min_length=30)
    assert len(segs) >= 1
    longest = max(segs, key=lambda s: np.hypot(s[2] - s[0], s[3] - s[1]))
    assert abs(longest[0] - longest[2]) <= 1  # vertical
    assert abs(longest[1] - longest[3]) >= 80
    assert line_segments(np.zeros((30, 30), bool)).shape == (0, 4)


def test_edge_map_rejects_non_images():
    with pytest.raises(VisionError):
        edge_map(np.zeros((0, 0), np.uint8))
    with pytest.raises(VisionError):
        edge_map(np.zeros((10, 10, 4), np.uint8))
