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

Margins rather than absolute levels keep the rule working under dim, shaded lighting. Each
mask is split into connected blobs (specks below ``min_area`` are noise), and blobs are kept
when their area and shape fit a marker (size between ``min_area`` and ``max_area`` pixels,
filling at least ``min_fill`` of their bounding box, elongation at most ``max_aspect``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handeyed.errors import VisionError
from handeyed.vision.result import Marker


@dataclass(frozen=True, slots=True)
class ColourThresholds:
    """Colour and blob thresholds: 8-bit counts, and areas in pixels at 640×480 (scaled to
    the frame's size)."""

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
    """Per marker colour, a uint8 mask (1 where the pixel is that colour) of the BGR ``image``."""
    image = check_image(image)
    (x, y), boxed = _masks_in_box(image, thresholds)
    masks = {}
    for colour, mask in boxed.items():
        masks[colour] = np.zeros(image.shape[:2], np.uint8)
        masks[colour][y : y + mask.shape[0], x : x + mask.shape[1]] = mask
    return masks


def _masks_in_box(image: np.ndarray, thresholds: ColourThresholds,
                  ) -> tuple[tuple[int, int], dict[str, np.ndarray]]:  # fmt: skip
    """The colour masks of :func:`colour_masks` within the box of the frame outside which
    none can be set, and the box's top-left corner (x, y): every colour's rule needs the
    pixel's brightest plane at least ``level`` and ``margin`` above its darkest, which a
    frame's background mostly is not (the masks' and the contours' cost is the box's area)."""
    import cv2

    # Into planes allocated here: without them cv2.split takes a path 5× slower (≈ 0.2 ms).
    planes = cv2.split(image, [np.empty(image.shape[:2], np.uint8) for _ in range(3)])
    m, lvl = thresholds.margin, thresholds.level
    hi = cv2.max(cv2.max(planes[0], planes[1]), planes[2])
    lo = cv2.min(cv2.min(planes[0], planes[1]), planes[2])
    x, y, w, h = cv2.boundingRect(((cv2.subtract(hi, lo) >= m) & (hi >= lvl)).view(np.uint8))
    # One pixel more each side, inside the frame: a blob never touches the box's edge. (No
    # pixel passes: the box is the first pixel, where no colour's rule holds either.)
    w, h = max(w, 1), max(h, 1)
    x0, y0 = max(0, x - 1), max(0, y - 1)
    x1, y1 = min(image.shape[1], x + w + 1), min(image.shape[0], y + h + 1)
    b, g, r = (p[y0:y1, x0:x1] for p in planes)

    def dominant(main: np.ndarray, o1: np.ndarray, o2: np.ndarray) -> np.ndarray:
        diff = cv2.subtract(main, cv2.max(o1, o2))  # saturating: never negative
        return ((diff >= m) & (main >= lvl)).view(np.uint8)  # 0/1 masks

    low_rg = cv2.min(r, g)
    yellow = (
        (cv2.subtract(low_rg, b) >= m) & (low_rg >= lvl)
        & (cv2.absdiff(r, g) <= thresholds.yellow_rg)
    ).view(np.uint8)  # fmt: skip
    return (x0, y0), {
        "red": dominant(r, g, b),
        "green": dominant(g, r, b),
        "blue": dominant(b, r, g),
        "yellow": yellow,
    }


def _split_pair(mask: np.ndarray, x: int, y: int) -> list[tuple[float, float, float]] | None:
    """Two touching markers in one blob → two (cx, cy, area), split across its long axis."""
    ys, xs = np.nonzero(mask)
    pts = np.column_stack([xs, ys]).astype(float)
    mean = pts.mean(0)
    evals, evecs = np.linalg.eigh(np.cov((pts - mean).T))
    if evals[1] < 1.8 * max(evals[0], 1e-9):
        return None  # round: one big marker, not two
    side = (pts - mean) @ evecs[:, 1] > 0
    out = []
    for part in (pts[side], pts[~side]):
        c = part.mean(0)
        out.append((x + float(c[0]), y + float(c[1]), float(len(part))))
    return out


def find_markers(
    image: np.ndarray,
    thresholds: ColourThresholds = DEFAULT_THRESHOLDS,
    *,
    marker_area: float | None = None,
) -> tuple[list[Marker], list[str]]:
    """Marker blobs in ``image`` (BGR uint8): the blobs that pass, and why others were dropped.

    Centroids are the mean pixel position of each blob (paper §6.2), sub-pixel. When the
    expected ``marker_area`` (pixels) is known, an elongated blob of about twice that area is
    taken as two touching markers and split across its long axis.
    """
    import cv2

    scale = image.shape[0] * image.shape[1] / (640.0 * 480.0)
    lo, hi = thresholds.min_area * scale, thresholds.max_area * scale
    found: list[Marker] = []
    rejected: list[str] = []
    (ox, oy), masks = _masks_in_box(check_image(image), thresholds)
    for colour, boxed in masks.items():
        # Outer contours find the blobs (fast on a sparse mask); the pixel moments of each
        # blob's box give its exact area and centroid. Contours and boxes are in the frame's
        # pixels, the mask ``boxed`` starts at (ox, oy).
        contours, _ = cv2.findContours(boxed, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE,
                                       offset=(ox, oy))  # fmt: skip
        for contour in contours:
            x, y, w, h = cv2.boundingRect(contour)
            if w * h < lo:
                continue  # specks: noise, not worth a note
            blob = boxed[y - oy : y - oy + h, x - ox : x - ox + w]
            mom = cv2.moments(blob, binaryImage=True)
            area = float(mom["m00"])
            if area < lo:
                continue
            cx, cy = x + mom["m10"] / area, y + mom["m01"] / area
            if area > hi:
                rejected.append(f"{colour} blob at ({cx:.0f}, {cy:.0f}) too large ({area:.0f} px)")
                continue
            fill = area / float(w * h)
            aspect = max(w, h) / max(1.0, min(w, h))
            if fill < thresholds.min_fill or aspect > thresholds.max_aspect:
                rejected.append(f"{colour} blob at ({cx:.0f}, {cy:.0f}) not marker-shaped")
                continue
            if marker_area and 1.6 * marker_area < area < 3.5 * marker_area:
                pair = _split_pair(blob, x, y)
                if pair is not None:
                    found.extend(Marker(colour, px, py, a) for px, py, a in pair)
                    continue
            found.append(Marker(colour, float(cx), float(cy), area))
    return found, rejected
