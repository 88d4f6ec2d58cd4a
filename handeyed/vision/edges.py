"""Edge detection (paper §6.3): Laplacian of Gaussian, zero crossings, hysteresis, segments.

The kernel is the paper's centre-surround function ``(1 − r²/2σ²)·exp(−r²/2σ²)`` sampled on a
``size × size`` grid (size odd, 3..15, σ ≈ size/7 by default), weighted so that its positive
part sums to +1 and its negative part to −1: a flat patch gives exactly 0 and a step of height
``h`` gives a response proportional to ``h``. Convolving the grey image with it gives the
"gradient map"; its sign changes between neighbouring pixels are the zero crossings, and each
crossing's *strength* is the jump of the response across it (grey levels). Hysteresis keeps a
crossing when its strength reaches ``high``, or when it reaches ``low`` and is 8-connected,
through crossings that all reach ``low``, to one that reaches ``high`` (connected components,
not a flood fill in Python). The kept crossings are the edge map; edges are approximated as line
segments with a probabilistic Hough transform.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from handeyed.errors import VisionError

#: Default hysteresis thresholds (grey levels of response jump across a crossing) for size 9.
LOW = 2.5
HIGH = 7.0


def log_kernel(size: int = 9, sigma: float | None = None) -> np.ndarray:
    """The paper's normalised LoG kernel (float32, ``size × size``, read-only), positive centre.

    ``size`` must be odd and in 3..15; ``sigma`` defaults to ``size / 7`` (pixels).
    """
    if not isinstance(size, int) or isinstance(size, bool) or size % 2 == 0 or not 3 <= size <= 15:
        raise ValueError(f"LoG kernel size must be an odd integer in 3..15, got {size!r}")
    return _log_kernel(size, None if sigma is None else float(sigma))


@functools.lru_cache(maxsize=32)
def _log_kernel(size: int, sigma: float | None) -> np.ndarray:
    if not isinstance(size, int) or size % 2 == 0 or not 3 <= size <= 15:
        raise ValueError(f"LoG kernel size must be an odd integer in 3..15, got {size!r}")
    s = float(size) / 7.0 if sigma is None else float(sigma)
    if s <= 0:
        raise ValueError(f"LoG sigma must be positive, got {sigma!r}")
    half = size // 2
    y, x = np.mgrid[-half : half + 1, -half : half + 1].astype(float)
    q = (x * x + y * y) / (2.0 * s * s)
    k = (1.0 - q) * np.exp(-q)
    pos, neg = k > 0, k < 0
    if not pos.any() or not neg.any():
        raise ValueError(f"LoG kernel of size {size} with sigma {s:.3g} has no surround")
    out = np.zeros_like(k)
    out[pos] = k[pos] / k[pos].sum()
    out[neg] = k[neg] / -k[neg].sum()
    kernel = out.astype(np.float32)
    kernel.flags.writeable = False  # cached and shared
    return kernel


def to_grey(image: np.ndarray) -> np.ndarray:
    """A float32 grey image from a BGR (H×W×3) or grey (H×W) uint8/float image."""
    import cv2

    if not isinstance(image, np.ndarray) or image.size == 0:
        raise VisionError("edge detection needs a non-empty image array")
    if image.ndim == 3 and image.shape[2] == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY).astype(np.float32)
    if image.ndim == 2:
        return image.astype(np.float32, copy=False)
    raise VisionError(f"edge detection needs an H×W or H×W×3 image, got shape {image.shape}")


def log_response(image: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """The image convolved with ``kernel`` (float32, same size; borders reflected)."""
    import cv2

    return cv2.filter2D(to_grey(image), cv2.CV_32F, kernel, borderType=cv2.BORDER_REFLECT)


def zero_crossings(response: np.ndarray) -> np.ndarray:
    """Crossing strength per pixel (float32, 0 where no crossing), from a LoG response.

    A crossing lies between two 4-neighbours of opposite sign; it is marked on the one nearer to
    zero, with strength ``|a − b|``, the response's jump across it.
    """
    r = np.asarray(response, np.float32)
    mag = np.abs(r)
    neg = r < 0
    strength = np.zeros_like(r)
    for a, b in ((np.s_[:, :-1], np.s_[:, 1:]), (np.s_[:-1, :], np.s_[1:, :])):
        # Across a sign change |a − b| is |a| + |b|, and the float sum rounds the same way.
        jump = mag[a] + mag[b]
        jump *= neg[a] != neg[b]
        on_a = jump * (mag[a] <= mag[b])
        jump -= on_a  # what is left goes to b (exact: either all of it or none)
        np.maximum(strength[a], on_a, out=strength[a])
        np.maximum(strength[b], jump, out=strength[b])
    return strength


def hysteresis(strength: np.ndarray, low: float, high: float) -> np.ndarray:
    """Boolean edge map: crossings ≥ ``low`` that are 8-connected to one ≥ ``high``."""
    import cv2

    if not 0 <= low <= high:
        raise ValueError(f"hysteresis needs 0 <= low <= high, got low={low}, high={high}")
    weak = strength >= low if low > 0 else (strength >= low) & (strength > 0)
    # Wu's scan (SAUF): a fifth faster than the default here; components are components.
    n, found = cv2.connectedComponentsWithAlgorithm(weak.view(np.uint8), 8, cv2.CV_32S,
                                                    cv2.CCL_SAUF)  # fmt: skip
    labels: np.ndarray = np.asarray(found)
    keep = np.zeros(n, bool)
    keep[labels[strength >= high]] = True
    keep[0] = False  # label 0 is "not a crossing"
    return keep.take(labels)  # a third of fancy indexing's cost


@dataclass(frozen=True, slots=True, eq=False)
class EdgeMap:
    """``edges`` (bool H×W), ``strength`` of every zero crossing, the LoG ``response``."""

    edges: np.ndarray
    strength: np.ndarray
    response: np.ndarray

    def segments(self, min_length: float = 8.0, max_gap: float = 2.0) -> np.ndarray:
        """The edges as line segments, N×4 float (x0, y0, x1, y1), pixels."""
        return line_segments(self.edges, min_length=min_length, max_gap=max_gap)


def edge_map(
    image: np.ndarray,
    *,
    size: int = 9,
    sigma: float | None = None,
    low: float = LOW,
    high: float = HIGH,
) -> EdgeMap:
    """The paper's edge map of ``image`` (BGR or grey): LoG, zero crossings, hysteresis."""
    response = log_response(image, log_kernel(size, sigma))
    strength = zero_crossings(response)
    return EdgeMap(hysteresis(strength, low, high), strength, response)


def line_segments(
    edges: np.ndarray, *, min_length: float = 8.0, max_gap: float = 2.0
) -> np.ndarray:
    """Line segments (N×4 float: x0, y0, x1, y1, pixels) approximating a boolean edge map."""
    import cv2

    lines = cv2.HoughLinesP(edges.astype(np.uint8), 1, np.pi / 180.0, threshold=8,
                            minLineLength=min_length, maxLineGap=max_gap)  # fmt: skip
    if lines is None:
        return np.zeros((0, 4))
    return lines.reshape(-1, 4).astype(float)
