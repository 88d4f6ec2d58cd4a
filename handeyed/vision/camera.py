"""A pinhole camera: intrinsics (focal lengths and principal point, pixels) and a pose.

The pose maps hand-frame points (millimetres, :mod:`handeyed.hand` frame) into the camera frame:
``X_cam = R @ X + t``; the camera looks along its ``+z``, image ``x`` right and ``y`` down (the
OpenCV convention), so a projected point is ``(fx·X/Z + cx, fy·Y/Z + cy)`` in pixels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True, eq=False)
class PinholeCamera:
    """Intrinsics in pixels, pose as rotation ``R`` (3×3) and translation ``t`` (mm)."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    R: np.ndarray
    t: np.ndarray

    @classmethod
    def look_at(
        cls,
        eye: np.ndarray,
        target: np.ndarray,
        up: np.ndarray,
        *,
        width: int = 640,
        height: int = 480,
        focal_px: float = 620.0,
    ) -> PinholeCamera:
        """A camera at ``eye`` (mm, hand frame) looking at ``target``, ``up`` toward image top.

        The hand frame is left-handed for a right hand (``+x`` to the thumb, ``+y`` distal,
        ``+z`` dorsal: :mod:`handeyed.hand`), while the world a real camera films is not: a
        real right hand seen from its back with the fingers up has its thumb on the image's
        left. So image right is ``up × z`` here, not ``z × up``: the camera's rows are a
        reflection (``det R = -1``), and every image drawn or measured through it is what a
        real camera would see of the hand.
        """
        eye = np.asarray(eye, float)
        z = np.asarray(target, float) - eye
        z /= np.linalg.norm(z)
        x = np.cross(np.asarray(up, float), z)  # image right
        norm = np.linalg.norm(x)
        if norm < 1e-9:
            raise ValueError("camera 'up' is parallel to the viewing direction")
        x /= norm
        y = np.cross(x, z)  # image down (toward -up)
        r = np.vstack([x, y, z])
        return cls(focal_px, focal_px, width / 2.0, height / 2.0, width, height, r, -r @ eye)

    @property
    def K(self) -> np.ndarray:
        """The 3×3 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def centre(self) -> np.ndarray:
        """The camera centre in the hand frame (mm)."""
        return -self.R.T @ self.t

    @property
    def axis(self) -> np.ndarray:
        """The viewing direction (unit vector) in the hand frame."""
        return self.R[2].copy()

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """Hand-frame points (N×3, mm) in the camera frame (N×3, mm)."""
        return np.asarray(points, float) @ self.R.T + self.t

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates (N×2) and depths (N, mm) of hand-frame points (N×3, mm)."""
        pc = self.to_camera(np.atleast_2d(points))
        z = pc[:, 2]
        uv = np.column_stack([self.fx * pc[:, 0] / z + self.cx, self.fy * pc[:, 1] / z + self.cy])
        return uv, z

    def rays(self, uv: np.ndarray) -> np.ndarray:
        """Unit viewing rays (N×3, hand frame) through pixels ``uv`` (N×2)."""
        uv = np.atleast_2d(np.asarray(uv, float))
        d = np.empty((len(uv), 3))
        d[:, 0] = (uv[:, 0] - self.cx) / self.fx
        d[:, 1] = (uv[:, 1] - self.cy) / self.fy
        d[:, 2] = 1.0
        d = d @ self.R  # camera → hand frame (R is orthonormal: R.T @ d per row)
        return d / np.sqrt(np.einsum("ij,ij->i", d, d))[:, None]

    def backproject_to_plane(
        self, uv: np.ndarray, normal: np.ndarray, point: np.ndarray
    ) -> np.ndarray:
        """Hand-frame points (N×3, mm) where the rays through ``uv`` meet a plane.

        The plane passes through ``point`` with ``normal`` (hand frame); ``point`` may also be
        one point per pixel (N×3 or 1×3), a plane each. Rays parallel to the plane give NaN.
        """
        d = self.rays(uv)
        c = self.centre
        n = np.asarray(normal, float)
        denom = d @ n
        s = np.full(len(d), np.nan)
        meets = np.abs(denom) > 1e-9
        along = (np.asarray(point, float) - c) @ n  # a number, or one per row (a plane each)
        s[meets] = (np.broadcast_to(along, denom.shape)[meets] if np.ndim(along) else along) \
            / denom[meets]  # fmt: skip
        return c + d * s[:, None]
