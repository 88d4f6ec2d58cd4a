"""The calibration camera as the vision pipeline needs it: lens intrinsics and distance.

Without them the views assume a nominal webcam (focal length 620 px at 640 px width, the
principal point in the centre, no distortion) held about 1.6 hand lengths from the hand. A real
camera differs: ``handeyed camera calibrate`` measures its :class:`Intrinsics` from photos of a
checkerboard and writes them to a file (below), which ``[camera] intrinsics`` names, and
``[camera] distance_mm`` says how far the camera stands from the back of the hand.

The file is JSON::

    {"format": "handeyed-camera-intrinsics", "version": 1, "width": 1280, "height": 720,
     "fx": 905.1, "fy": 904.7, "cx": 641.2, "cy": 359.0,
     "distortion": [k1, k2, p1, p2, k3], "rms_px": 0.21, ...}

``fx, fy, cx, cy`` are pixels at ``width``×``height``; a frame of another size with the same
aspect ratio scales them (a webcam's modes are usually crops-free scalings). ``distortion`` is
OpenCV's (radial k1 k2 k3, tangential p1 p2). Other keys (the board, the photos) are kept for
the record and ignored here.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from handeyed.errors import ConfigError, VisionError

if TYPE_CHECKING:
    from handeyed.config import CameraConfig

FORMAT = "handeyed-camera-intrinsics"
VERSION = 1
#: The nominal webcam the views assume without intrinsics: focal length at 640 px width, px.
NOMINAL_FOCAL_PX_AT_640 = 620.0
#: Two aspect ratios closer than this are one (a 1280×720 calibration serves 640×360 frames).
_ASPECT_TOLERANCE = 0.01


@dataclass(frozen=True, slots=True)
class Intrinsics:
    """Focal lengths ``fx, fy`` and principal point ``cx, cy`` in pixels of a
    ``width``×``height`` frame, and OpenCV's ``distortion`` coefficients (empty: none).

    ``rms_px`` is the calibration's reprojection error (0 when not measured).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, ...] = ()
    rms_px: float = 0.0
    extra: tuple[tuple[str, Any], ...] = field(default=(), compare=False, repr=False)

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"frame size must be positive, got {self.width}×{self.height}")
        if not (self.fx > 0 and self.fy > 0 and math.isfinite(self.fx * self.fy)):
            raise ValueError(f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")
        if len(self.distortion) not in (0, 4, 5, 8, 12, 14):
            raise ValueError(f"distortion takes 4, 5, 8, 12 or 14 coefficients, "
                             f"got {len(self.distortion)}")  # fmt: skip

    @classmethod
    def nominal(cls, width: int = 640, height: int = 480) -> Intrinsics:
        """The webcam the views assume when none is given."""
        f = NOMINAL_FOCAL_PX_AT_640 * width / 640.0
        return cls(width, height, f, f, width / 2.0, height / 2.0)

    @property
    def K(self) -> np.ndarray:
        """The 3×3 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def distorted(self) -> bool:
        return any(abs(c) > 0.0 for c in self.distortion)

    def at(self, width: int, height: int) -> Intrinsics:
        """These intrinsics for a frame of ``width``×``height`` (a scaled camera mode).

        ``VisionError`` when the aspect ratio differs: a cropped mode has other intrinsics,
        calibrate the camera at the size it is used at.
        """
        if (width, height) == (self.width, self.height):
            return self
        if abs(width / height - self.width / self.height) > _ASPECT_TOLERANCE:
            raise VisionError(
                f"the camera was calibrated at {self.width}×{self.height} but the frame is "
                f"{width}×{height} (another aspect ratio): calibrate it at the size it runs at, "
                "or set [camera] width and height to the calibrated size"
            )
        sx, sy = width / self.width, height / self.height
        # Pixel centres: OpenCV's cx is in pixel units from the first pixel's centre.
        return Intrinsics(width, height, self.fx * sx, self.fy * sy, (self.cx + 0.5) * sx - 0.5,
                          (self.cy + 0.5) * sy - 0.5, self.distortion, self.rms_px)  # fmt: skip

    def undistort(self, image: np.ndarray) -> np.ndarray:
        """``image`` (of this size) with the lens distortion removed, same camera matrix."""
        if not self.distorted:
            return image
        import cv2

        h, w = image.shape[:2]
        lens = self.at(w, h)
        maps = _undistort_maps(lens)
        return cv2.remap(image, maps[0], maps[1], cv2.INTER_LINEAR)

    def to_json(self) -> dict[str, Any]:
        return {
            "format": FORMAT, "version": VERSION, "width": self.width, "height": self.height,
            "fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy,
            "distortion": list(self.distortion), "rms_px": self.rms_px, **dict(self.extra),
        }  # fmt: skip

    @classmethod
    def from_json(cls, data: Any, *, source: str = "intrinsics") -> Intrinsics:
        """Parse the file's JSON; ``ConfigError`` names ``source`` and the key at fault."""

        def fail(key: str, reason: str) -> ConfigError:
            return ConfigError(reason, source=source, key=key)

        if not isinstance(data, dict):
            raise fail("(file)", "expected a JSON object")
        if data.get("format") != FORMAT:
            raise fail("format", f"not a handeyed camera file (expected {FORMAT!r}, "
                                 f"got {data.get('format')!r})")  # fmt: skip
        if data.get("version") != VERSION:
            raise fail("version", f"version {data.get('version')!r} is not supported "
                                  f"(this handeyed reads {VERSION})")  # fmt: skip
        values: dict[str, Any] = {}
        for key, kind in (("width", int), ("height", int), ("fx", float), ("fy", float),
                          ("cx", float), ("cy", float)):  # fmt: skip
            v = data.get(key)
            if (
                isinstance(v, bool)
                or not isinstance(v, int | float)
                or (kind is int and not isinstance(v, int))
            ):
                raise fail(key, f"expected {'an integer' if kind is int else 'a number'}, "
                                f"got {v!r}")  # fmt: skip
            values[key] = kind(v)
        dist = data.get("distortion", [])
        if not isinstance(dist, list) or not all(
            isinstance(c, int | float) and not isinstance(c, bool) for c in dist
        ):
            raise fail("distortion", f"expected a list of numbers, got {dist!r}")
        rms = data.get("rms_px", 0.0)
        if isinstance(rms, bool) or not isinstance(rms, int | float):
            raise fail("rms_px", f"expected a number, got {rms!r}")
        known = {"format", "version", "distortion", "rms_px", *values}
        extra = tuple((k, v) for k, v in data.items() if k not in known)
        try:
            return cls(**values, distortion=tuple(float(c) for c in dist), rms_px=float(rms),
                       extra=extra)  # fmt: skip
        except ValueError as err:
            raise fail("(file)", str(err)) from None

    @classmethod
    def load(cls, path: str | Path) -> Intrinsics:
        """Read a file ``handeyed camera calibrate`` wrote; ``ConfigError`` naming it."""
        try:
            text = Path(path).read_text(encoding="utf-8")
        except OSError as err:
            raise ConfigError(f"cannot read: {err.strerror or err}", source=str(path)) from None
        try:
            data = json.loads(text)
        except json.JSONDecodeError as err:
            reason = f"not JSON (line {err.lineno}: {err.msg})"
            raise ConfigError(reason, source=str(path)) from None
        return cls.from_json(data, source=str(path))

    def save(self, path: str | Path) -> None:
        """Write the file atomically."""
        from handeyed.files import write_atomic

        write_atomic(path, (json.dumps(self.to_json(), indent=2) + "\n").encode())


@dataclass(frozen=True, slots=True)
class CameraSetup:
    """What the vision assumes of the camera: its ``intrinsics`` (None: the nominal webcam)
    and ``distance_mm`` from the back of the hand (0: 1.6 hand lengths, the views' own)."""

    intrinsics: Intrinsics | None = None
    distance_mm: float = 0.0

    @classmethod
    def from_config(cls, cam: CameraConfig) -> CameraSetup:
        """The setup ``[camera]`` describes (its intrinsics file is read now: a bad one is a
        ConfigError naming the file and the key at fault)."""
        lens = Intrinsics.load(Path(cam.intrinsics).expanduser()) if cam.intrinsics else None
        return cls(lens, cam.distance_mm)

    def undistorted(self, image: np.ndarray) -> tuple[np.ndarray, CameraSetup]:
        """``image`` as a distortion-free lens would have taken it, and the setup that
        describes that image (the same camera matrix, no distortion): what the views' pinhole
        model predicts. Without distortion, both come back as they are."""
        h, w = image.shape[:2]
        lens = self.intrinsics_at(w, h)
        if self.intrinsics is None or not lens.distorted:
            return image, self
        pinhole = Intrinsics(lens.width, lens.height, lens.fx, lens.fy, lens.cx, lens.cy)
        return lens.undistort(image), CameraSetup(pinhole, self.distance_mm)

    def intrinsics_at(self, width: int, height: int) -> Intrinsics:
        """The intrinsics for a frame of this size (the nominal webcam when none were given)."""
        if self.intrinsics is None:
            return Intrinsics.nominal(width, height)
        return self.intrinsics.at(width, height)


#: The setup the views assume: the nominal webcam at their own distance.
NOMINAL = CameraSetup()


@functools.lru_cache(maxsize=4)
def _undistort_maps(lens: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """The remap tables that undo ``lens``'s distortion (a full-frame computation, kept for
    the few lenses a process sees)."""
    import cv2

    maps = cv2.initUndistortRectifyMap(lens.K, np.asarray(lens.distortion, float), None, lens.K,
                                       (lens.width, lens.height), cv2.CV_32FC1)  # fmt: skip
    return maps[0], maps[1]
