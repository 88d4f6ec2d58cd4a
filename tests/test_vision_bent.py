"""Bent thumbs: the ``thumb_bent`` view (carried with the prompted TM abduction) against the
fixed ``thumb`` view, on the calibration thumb grid (TM flexion × TM abduction × MCP/IP bends).

Stated, for marker labels (``outlines=False``) with confidence >= 0.3 over the grid below (synthetic user, 3° per joint):
``thumb_bent`` measures at least twice as many thumb MCP and IP labels as ``thumb`` (measured:
MCP 10 vs 4, IP 3 vs 1 of 18), with thumb MCP RMS <= 3° and IP RMS <= 3°, and TM flexion RMS
<= 6.5° (measured 5.9°: worse than ``thumb``, which keeps its 5° bound on well-presented
poses, see test_vision_pipeline.py). IP bent past 60° is still not measured in either view.
"""

from __future__ import annotations

import numpy as np
import pytest

from handeyed import hand
from handeyed.vision.pipeline import measure
from handeyed.vision.synthetic import SyntheticCamera
from handeyed.vision.views import VIEWS, view_geometry

CONFIDENT = 0.3
#: (TM flexion, TM abduction) and (MCP, IP) bends, degrees: the calibration thumb grid.
TM = ((0, 15), (0, 45), (25, 15), (25, 45), (45, 30), (15, 55))
BENDS = ((25, 30), (45, 60), (50, 80))
JOINTS = ("thumb_tm_flex", "thumb_mcp", "thumb_ip")


def _thumb(tm_flex: float, tm_abd: float, mcp: float, ip: float) -> np.ndarray:
    a = np.zeros(len(hand.JOINT_NAMES))
    for name, value in (("thumb_tm_flex", tm_flex), ("thumb_tm_abd", tm_abd),
                        ("thumb_mcp", mcp), ("thumb_ip", ip)):  # fmt: skip
        a[hand.JOINT_INDEX[name]] = np.radians(value)
    return a


@pytest.fixture(scope="module")
def grid():
    out = {}
    for view in ("thumb", "thumb_bent"):
        camera = SyntheticCamera(seed=77)
        errs: dict[str, list[float]] = {j: [] for j in JOINTS}
        for tm in TM:
            for bend in BENDS:
                frame = camera.capture(_thumb(*tm, *bend), view)
                # The views' marker labels (outline labels of curled links: test_vision_links)
                result = measure(frame.image, view, prompt=frame.prompt, outlines=False)
                for j in JOINTS:
                    if j in result.angles and result.confidence[j] >= CONFIDENT:
                        errs[j].append(
                            float(np.degrees(result.angles[j] - frame.truth[hand.JOINT_INDEX[j]]))
                        )
        out[view] = {j: np.array(e) for j, e in errs.items()}
    return out


def _rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(e**2)))


def test_the_bent_thumb_view_measures_more_mcp_and_ip_labels(grid):
    for j in ("thumb_mcp", "thumb_ip"):
        assert len(grid["thumb_bent"][j]) >= 2 * max(1, len(grid["thumb"][j])), j


@pytest.mark.parametrize(("joint", "bound"),
                         [("thumb_mcp", 3.0), ("thumb_ip", 3.0), ("thumb_tm_flex", 6.5)])  # fmt: skip
def test_bent_thumb_labels_are_within_the_stated_errors(grid, joint, bound):
    e = grid["thumb_bent"][joint]
    assert len(e) >= 3
    assert _rms(e) <= bound, f"{joint}: RMS {_rms(e):.2f}° > {bound}°"


def test_the_bent_view_turns_with_the_prompted_abduction_only():
    flat = np.zeros(len(hand.JOINT_NAMES))
    d0, _ = view_geometry("thumb_bent", flat)
    assert np.allclose(d0, VIEWS["thumb"].direction)
    d_abd, _ = view_geometry("thumb_bent", _thumb(0, 45, 0, 0))
    assert np.degrees(np.arccos(np.clip(d0 @ d_abd, -1, 1))) > 10.0
    d_flex, _ = view_geometry("thumb_bent", _thumb(0, 0, 45, 60))
    assert np.allclose(d_flex, d0)
    fixed, _ = view_geometry("thumb", _thumb(0, 45, 0, 0))
    assert np.allclose(fixed, VIEWS["thumb"].direction)
