"""Lens intrinsics from photos of a printed checkerboard (OpenCV's calibration, Zhang's method).

The person prints a checkerboard, measures a square, and shows it to the camera tilted every
which way (10-20 photos). Each photo's inner corners are found to a fraction of a pixel; the
focal lengths, principal point and distortion that best explain all of them at once are the
intrinsics. The residual (RMS reprojection error, px) says how well they do: well under a pixel
for a sharp board; a photo far above the others was blurred or the board was not flat.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np

from handeyed.errors import VisionError
from handeyed.vision.intrinsics import Intrinsics

#: Fewest photos with the board found that calibrate at all (more than 10 is recommended).
MIN_PHOTOS = 3
#: A photo whose own reprojection error is above this many px is named in the report.
POOR_PHOTO_PX = 1.0


@dataclass(frozen=True, slots=True)
class BoardSpec:
    """The printed board: ``cols``×``rows`` inner corners, ``square_mm`` per square."""

    cols: int
    rows: int
    square_mm: float

    def __post_init__(self) -> None:
        if self.cols < 3 or self.rows < 3 or self.cols == self.rows:
            raise ValueError(
                f"a board needs at least 3×3 inner corners and different counts each way (so "
                f"its orientation is unambiguous), got {self.cols}×{self.rows}"
            )
        if not self.square_mm > 0:
            raise ValueError(f"square size must be > 0 mm, got {self.square_mm}")

    @classmethod
    def parse(cls, text: str, square_mm: float) -> BoardSpec:
        """``"9x6"`` (inner corners) and a square size in mm; ``ValueError`` says what is wrong."""
        try:
            cols, rows = (int(x) for x in text.lower().replace("×", "x").split("x"))
        except ValueError:
            reason = f"board must be COLSxROWS inner corners like 9x6, got {text!r}"
            raise ValueError(reason) from None
        return cls(cols, rows, square_mm)

    def object_points(self) -> np.ndarray:
        """The inner corners on the board (N×3 float32, mm), in OpenCV's order."""
        xs, ys = np.meshgrid(np.arange(self.cols), np.arange(self.rows))
        grid = np.column_stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)])
        return (grid * self.square_mm).astype(np.float32)


@dataclass(slots=True)
class LensCalibration:
    """The result: ``intrinsics``, the photos used with their own RMS error (px), the photos
    skipped and why."""

    intrinsics: Intrinsics
    used: dict[str, float] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)

    @property
    def poor(self) -> dict[str, float]:
        return {name: e for name, e in self.used.items() if e > POOR_PHOTO_PX}


def find_board(image: np.ndarray, board: BoardSpec) -> np.ndarray | None:
    """The board's inner corners in ``image`` (N×1×2 float32 px, OpenCV's order), or None."""
    import cv2

    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
    found, corners = cv2.findChessboardCornersSB(
        grey, (board.cols, board.rows), flags=cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_ACCURACY
    )
    if not found or corners is None:
        return None
    return np.asarray(corners, np.float32).reshape(-1, 1, 2)


def calibrate_lens(
    photos: Iterable[tuple[str, np.ndarray]],
    board: BoardSpec,
    *,
    progress: Callable[[str, bool], None] | None = None,
    extra: dict[str, object] | None = None,
) -> LensCalibration:
    """Calibrate from ``photos`` (name, BGR image), all of one size.

    ``progress(name, found)`` is called per photo. ``VisionError`` when the sizes differ (names
    the photo) or fewer than :data:`MIN_PHOTOS` show the board. The third radial coefficient is
    held at 0: webcam lenses do not need it and a few photos overfit it.
    """
    import cv2

    names: list[str] = []
    image_points: list[np.ndarray] = []
    skipped: dict[str, str] = {}
    size: tuple[int, int] | None = None
    first = ""
    for name, image in photos:
        h, w = image.shape[:2]
        if size is None:
            size, first = (w, h), name
        elif (w, h) != size:
            raise VisionError(
                f"{name}: {w}×{h}, but {first} is {size[0]}×{size[1]}: calibrate one camera mode "
                "at a time"
            )
        corners = find_board(image, board)
        if progress is not None:
            progress(name, corners is not None)
        if corners is None:
            skipped[name] = f"no {board.cols}×{board.rows} board found"
            continue
        names.append(name)
        image_points.append(corners)
    if size is None:
        raise VisionError("no photos to calibrate from")
    if len(names) < MIN_PHOTOS:
        raise VisionError(
            f"only {len(names)} of {len(names) + len(skipped)} photos show the "
            f"{board.cols}×{board.rows} board (inner corners); at least {MIN_PHOTOS} are needed "
            "and 10-20 recommended: is --board the count of inner corners, is the whole board "
            "in view, sharp and evenly lit?"
        )
    obj = [board.object_points()] * len(names)
    rms, k, dist, rvecs, tvecs = cv2.calibrateCamera(
        obj, image_points, size, None, None, flags=cv2.CALIB_FIX_K3
    )
    per_photo = {}
    for name, o, uv, rv, tv in zip(names, obj, image_points, rvecs, tvecs, strict=True):
        proj, _ = cv2.projectPoints(o, rv, tv, k, dist)
        err = np.linalg.norm(proj.reshape(-1, 2) - uv.reshape(-1, 2), axis=1)
        per_photo[name] = float(math.sqrt(float(np.mean(err**2))))
    lens = Intrinsics(
        size[0], size[1], float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]),
        tuple(float(c) for c in np.ravel(dist)[:5]), float(rms),
        extra=(*(extra or {}).items(), ("photos", len(names))),
    )  # fmt: skip
    return LensCalibration(lens, per_photo, skipped)
