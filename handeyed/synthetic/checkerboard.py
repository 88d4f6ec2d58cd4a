"""Photos of a printed checkerboard as a known camera would take them, for ``camera calibrate``.

A :class:`~handeyed.vision.lens_calibration.BoardSpec` of ``cols``×``rows`` inner corners lies
in its own plane ``z = 0`` (millimetres, the first inner corner at the origin, so the squares
span ``-square .. cols·square``; a white margin of half a square around them); a pose
(``rvec``, ``tvec``: OpenCV's rotation
vector and translation, board → camera) puts it before a camera of known
:class:`~handeyed.vision.intrinsics.Intrinsics`. Each pixel is traced back onto the board plane
through the inverse homography (supersampled, so edges are anti-aliased like a real lens
would), then the lens distortion is applied, then blur and sensor noise. The truth is exact, so
a calibration from these photos can be scored against the intrinsics that made them.
"""

from __future__ import annotations

import numpy as np

from handeyed.vision.intrinsics import Intrinsics
from handeyed.vision.lens_calibration import BoardSpec

#: Board, margin and background brightness (8-bit grey).
_BLACK, _WHITE, _BACKGROUND = 25.0, 230.0, 120.0


def _rotation(rvec: np.ndarray) -> np.ndarray:
    import cv2

    r, _ = cv2.Rodrigues(np.asarray(rvec, float))
    return np.asarray(r)


def _extent_mm(board: BoardSpec) -> tuple[float, float, float, float]:
    """The squares' extent on the board plane: x0, y0, x1, y1 (mm)."""
    s = board.square_mm
    return -s, -s, board.cols * s, board.rows * s


def board_poses(lens: Intrinsics, board: BoardSpec, count: int, rng: np.random.Generator,
                *, max_tilt_deg: float = 40.0) -> list[tuple[np.ndarray, np.ndarray]]:  # fmt: skip
    """``count`` varied poses (rvec, tvec) that keep the whole board in the frame.

    Tilted up to ``max_tilt_deg`` about both axes (a calibration needs tilted views to separate
    focal length from distance), turned in the image plane, at distances where the board spans
    a third to two thirds of the frame, and spread over it.
    """
    x0, y0, x1, y1 = _extent_mm(board)
    m = board.square_mm / 2  # the paper's margin
    w_mm = x1 - x0
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    poses: list[tuple[np.ndarray, np.ndarray]] = []
    while len(poses) < count:
        tilt = np.radians(rng.uniform(-max_tilt_deg, max_tilt_deg, 2))
        roll = np.radians(rng.uniform(-25.0, 25.0))
        rot = _rotation(np.array([tilt[0], tilt[1], 0.0])) @ _rotation(np.array([0, 0, roll]))
        span = rng.uniform(0.35, 0.65)  # of the frame width
        z = lens.fx * w_mm / (span * lens.width)
        offset = rng.uniform(-0.25, 0.25, 2) * np.array([lens.width, lens.height]) * z / lens.fx
        tvec = np.array([offset[0], offset[1], z]) - rot @ centre
        rvec = _rodrigues(rot)
        outline = np.array([[x0 - m, y0 - m, 0], [x1 + m, y0 - m, 0], [x1 + m, y1 + m, 0],
                            [x0 - m, y1 + m, 0]], float)  # fmt: skip
        uv = _project(outline, rot, tvec, lens)
        margin = 10.0
        if (
            (uv.min(0) > margin).all()
            and (uv[:, 0] < lens.width - margin).all()
            and (uv[:, 1] < lens.height - margin).all()
        ):
            poses.append((rvec, tvec))
    return poses


def _rodrigues(rot: np.ndarray) -> np.ndarray:
    import cv2

    v, _ = cv2.Rodrigues(rot)
    return np.asarray(v).ravel()


def _project(points: np.ndarray, rot: np.ndarray, tvec: np.ndarray, lens: Intrinsics) -> np.ndarray:
    pc = points @ rot.T + tvec
    return np.column_stack([lens.fx * pc[:, 0] / pc[:, 2] + lens.cx,
                            lens.fy * pc[:, 1] / pc[:, 2] + lens.cy])  # fmt: skip


def render_board(lens: Intrinsics, board: BoardSpec, rvec: np.ndarray, tvec: np.ndarray, *,
                 rng: np.random.Generator, supersample: int = 3, noise: float = 2.0,
                 blur_px: float = 0.6) -> np.ndarray:  # fmt: skip
    """A BGR photo (``lens.height``×``lens.width``) of ``board`` at pose (``rvec``, ``tvec``)."""
    import cv2

    w, h, ss = lens.width, lens.height, supersample
    rot = _rotation(rvec)
    # Board plane (x, y, 1) → pixel: K [r1 r2 t]; its inverse takes pixels back onto the board.
    homography = lens.K @ np.column_stack([rot[:, 0], rot[:, 1], np.asarray(tvec, float)])
    inverse = np.linalg.inv(homography)
    # Supersampled pixel centres of the ideal (undistorted) image.
    u = (np.arange(w * ss) + 0.5) / ss - 0.5
    v = (np.arange(h * ss) + 0.5) / ss - 0.5
    uu, vv = np.meshgrid(u, v)
    q = inverse @ np.vstack([uu.ravel(), vv.ravel(), np.ones(uu.size)])
    bx, by = (q[0] / q[2]).reshape(uu.shape), (q[1] / q[2]).reshape(uu.shape)
    s = board.square_mm
    x0, y0, x1, y1 = _extent_mm(board)
    m = s / 2
    inside = (bx >= x0) & (bx < x1) & (by >= y0) & (by < y1)
    on_paper = (bx >= x0 - m) & (bx < x1 + m) & (by >= y0 - m) & (by < y1 + m)
    dark = ((np.floor(bx / s) + np.floor(by / s)) % 2 == 0) & inside
    grey = np.where(on_paper, _WHITE, _BACKGROUND)
    grey = np.where(dark, _BLACK, grey).astype(np.float32)
    ideal = grey.reshape(h, ss, w, ss).mean(axis=(1, 3))
    if lens.distorted:
        ideal = _distort(ideal, lens)
    if blur_px > 0:
        ideal = cv2.GaussianBlur(ideal, (0, 0), blur_px)
    ideal = ideal + rng.normal(0.0, noise, ideal.shape).astype(np.float32)
    image = np.clip(ideal + 0.5, 0, 255).astype(np.uint8)
    return np.repeat(image[:, :, None], 3, axis=2)


def _distort(ideal: np.ndarray, lens: Intrinsics) -> np.ndarray:
    """What the distorted lens records: each output pixel samples the ideal image where its
    undistorted position falls."""
    import cv2

    h, w = ideal.shape
    uu, vv = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    pts = np.column_stack([uu.ravel(), vv.ravel()]).reshape(-1, 1, 2)
    und = cv2.undistortPoints(pts, lens.K, np.asarray(lens.distortion, float), P=lens.K)
    und = und.reshape(h, w, 2).astype(np.float32)
    return np.asarray(cv2.remap(ideal, und[:, :, 0], und[:, :, 1], cv2.INTER_LINEAR))
