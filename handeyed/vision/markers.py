"""Colour filtering (paper §6.2): per-colour masks, blobs, centroids.

A pixel belongs to a marker colour when its dominant colour planes stand out from the others,
as the paper describes ("a peak in the green plane coinciding with lows in red and blue"):

=========  =====================================================================
colour     rule (8-bit B, G, R planes; thresholds in :class:`ColourThresholds`)
=========  =====================================================================
red        R − max(G, B) ≥ ``margin`` and R ≥ ``level``
green      G − max(R, B) ≥ ``margin`` and G ≥ ``level``
blue       B − max(R, G) ≥ ``margin`` and B ≥ ``level``
yellow     min(R, G) − B ≥ ``margin``, min(R, G) ≥ ``level``, |R − G| ≤ ``yellow_rg``
=========  =====================================================================

Margins rather than absolute levels keep the rule working under dim, shaded lighting. Each mask
is opened (3×3) against noise, split into connected blobs, and blobs are kept when their area
and shape fit a marker (size between ``min_area`` and ``max_area`` pixels, filling at least
``min_fill`` of their bounding box, elongation at most ``max_aspect``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handeyed.errors import VisionError
from handeyed.vision.result import Marker


@dataclass(frozen=True, slots=True)
class ColourThresholds:
    """Colour and blob thresholds (8-bit counts; areas in pixels at 640×480, scaled to the frame)."""

    margin: int = 45
    level: int = 60
    yellow_rg: int = 70
    min_area: float = 12.0
    max_area: float = 900.0
    min_fill: float = 0.35
    max_aspect: float = 6.0


DEFAULT_THRESHOLDS = ColourThresholds()


def check_image(image: object) -> np.ndarray:
    """``image`` as an H×W×3 uint8 BGR array, or :class:`VisionError` saying what is wrong."""
    if not isinstance(image, np.ndarray):
        raise VisionError(f"image must be a numpy array, got {type(image).__name__}")
    if image.size == 0:
        raise VisionError(f"image is empty (shape {image.shape})")
    if image.ndim != 3 or image.shape[2] != 3:
        raise VisionError(f"image must be H×W×3 BGR, got shape {image.shape}")
    if image.shape[0] < 16 or image.shape[1] < 16:
        raise VisionError(f"image is too small ({image.shape[1]}×{image.shape[0]} pixels)")
    if image.dtype != np.uint8:
        raise VisionError(f"image must be uint8, got {image.dtype}")
    return image


def colour_masks(
    image: np.ndarray, thresholds: ColourThresholds = DEFAULT_THRESHOLDS
) -> dict[str, np.ndarray]:
    """Per marker colour, a uint8 mask (255 where the pixel is that colour) of the BGR ``image``."""
    import cv2

    b, g, r = cv2.split(check_image(image))
    m, lvl = thresholds.margin, thresholds.level

    def dominant(main: np.ndarray, o1: np.ndarray, o2: np.ndarray) -> np.ndarray:
        diff = cv2.subtract(main, cv2.max(o1, o2))  # saturating: never negative
        return cv2.bitwise_and(cv2.compare(diff, m, cv2.CMP_GE), cv2.compare(main, lvl, cv2.CMP_GE))

    low_rg = cv2.min(r, g)
    yellow = cv2.bitwise_and(
        cv2.compare(cv2.subtract(low_rg, b), m, cv2.CMP_GE),
        cv2.bitwise_and(cv2.compare(low_rg, lvl, cv2.CMP_GE),
                        cv2.compare(cv2.absdiff(r, g), thresholds.yellow_rg, cv2.CMP_LE)),
    )  # fmt: skip
    return {
        "red": dominant(r, g, b),
        "green": dominant(g, r, b),
        "blue": dominant(b, r, g),
        "yellow": yellow,
    }


def find_markers(
    image: np.ndarray, thresholds: ColourThresholds = DEFAULT_THRESHOLDS
) -> tuple[list[Marker], list[str]]:
    """Marker blobs in ``image`` (BGR uint8): the blobs that pass, and why others were dropped.

    Centroids are the mean pixel position of each blob (paper §6.2), sub-pixel.
    """
    import cv2

    scale = image.shape[0] * image.shape[1] / (640.0 * 480.0)
    lo, hi = thresholds.min_area * scale, thresholds.max_area * scale
    kernel = np.ones((3, 3), np.uint8)
    found: list[Marker] = []
    rejected: list[str] = []
    for colour, mask in colour_masks(image, thresholds).items():
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, kernel)
        n, _, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
        for i in range(1, n):
            x, y, w, h, area = (int(v) for v in stats[i])
            cx, cy = float(centroids[i][0]), float(centroids[i][1])
            if area < lo:
                continue  # specks: noise, not worth a note
            if area > hi:
                rejected.append(f"{colour} blob at ({cx:.0f}, {cy:.0f}) too large ({area} px)")
                continue
            fill = area / float(w * h)
            aspect = max(w, h) / max(1.0, min(w, h))
            if fill < thresholds.min_fill or aspect > thresholds.max_aspect:
                rejected.append(f"{colour} blob at ({cx:.0f}, {cy:.0f}) not marker-shaped")
                continue
            found.append(Marker(colour, cx, cy, float(area)))
    return found, rejected
