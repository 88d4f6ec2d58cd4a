"""Camera sources: OpenCV capture (device index, URL, video file), an image folder, and the
synthetic camera tied to an emulated subject.

Every source yields :class:`~handeyed.records.Frame` objects whose ``t_ns`` is the host
wall clock (``time.time_ns()``) when the frame was read: the same clock as glove records, so a
frame can be paired with the glove samples of its hold. Sources are context managers; ``read()``
returns the next frame or raises :class:`~handeyed.errors.VisionError` (no more frames, device
gone). ``open_source(spec)`` picks one from a config value (DESIGN §4.3 ``[camera] source``).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from pathlib import Path
from types import TracebackType

import numpy as np

from handeyed.errors import VisionError
from handeyed.records import Frame
from handeyed.vision.synthetic import SyntheticCamera

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


class CameraSource:
    """A source of frames. Subclasses implement :meth:`read` and, if they hold a device,
    :meth:`close`."""

    view: str = "back"

    def read(self) -> Frame:
        raise NotImplementedError

    def close(self) -> None:
        """Release the device (idempotent)."""

    def __enter__(self) -> CameraSource:
        return self

    def __exit__(
        self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def __iter__(self) -> Iterator[Frame]:
        while True:
            try:
                yield self.read()
            except VisionError:
                return


class OpenCVSource(CameraSource):
    """A camera device index, a stream URL or a video file, through ``cv2.VideoCapture``."""

    def __init__(self, spec: int | str, *, view: str = "back", width: int | None = None,
                 height: int | None = None) -> None:  # fmt: skip
        import cv2

        self.spec = spec
        self.view = view
        self._cap: cv2.VideoCapture | None = cv2.VideoCapture(spec)
        if not self._cap.isOpened():
            self._cap.release()
            raise VisionError(f"camera {spec!r}: cannot open (no such device, URL or file)")
        if width:
            self._cap.set(cv2.CAP_PROP_FRAME_WIDTH, width)
        if height:
            self._cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height)

    def read(self) -> Frame:
        if self._cap is None:
            raise VisionError(f"camera {self.spec!r}: closed")
        ok, image = self._cap.read()
        t_ns = time.time_ns()
        if not ok or image is None:
            raise VisionError(f"camera {self.spec!r}: no frame (end of video or device lost)")
        return Frame(image=image, t_ns=t_ns, view=self.view)

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None


class FolderSource(CameraSource):
    """The images of a folder, in name order (PNG, JPEG, BMP, TIFF)."""

    def __init__(self, folder: str | Path, *, view: str = "back") -> None:
        self.folder = Path(folder)
        self.view = view
        if not self.folder.is_dir():
            raise VisionError(f"{self.folder}: not a folder of images")
        self.files = sorted(p for p in self.folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not self.files:
            raise VisionError(f"{self.folder}: no images ({', '.join(IMAGE_SUFFIXES)})")
        self._next = 0

    def read(self) -> Frame:
        import cv2

        if self._next >= len(self.files):
            raise VisionError(f"{self.folder}: no more images")
        path = self.files[self._next]
        self._next += 1
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        t_ns = time.time_ns()
        if image is None:
            raise VisionError(f"{path}: not a readable image")
        return Frame(image=image, t_ns=t_ns, view=self.view)


class SyntheticSource(CameraSource):
    """The synthetic camera watching an emulated subject.

    ``angles`` returns the subject's true joint angles (25, radians) at a wall-clock time in ns
    (e.g. the emulated glove's motion); each frame renders them in the current ``view``.
    ``finger_deg`` is the camera's own per-joint deviation from ``angles``; a closed loop whose
    glove already holds the user's imperfect pose passes 0, so glove and camera see one hand.
    """

    def __init__(self, angles: Callable[[int], np.ndarray], *, view: str = "back",
                 seed: int | None = None, width: int = 640, height: int = 480,
                 hand: str = "right", hand_length_mm: float = 185.0,
                 finger_deg: float = 3.0) -> None:  # fmt: skip
        self.angles = angles
        self.view = view
        self.hand = hand
        self.hand_length_mm = hand_length_mm
        self.camera = SyntheticCamera(seed, width, height, finger_deg=finger_deg)

    def read(self) -> Frame:
        t_ns = time.time_ns()
        return self.camera.capture(self.angles(t_ns), self.view, hand=self.hand,
                                   hand_length_mm=self.hand_length_mm, t_ns=t_ns)  # fmt: skip


def open_source(spec: str | int, *, view: str = "back",
                angles: Callable[[int], np.ndarray] | None = None, seed: int | None = None,
                ) -> CameraSource:  # fmt: skip
    """A source from a ``[camera] source`` value: ``"synthetic"``, a device index (``0``), an
    image folder, a video file or a URL. ``angles`` drives the synthetic camera."""
    if spec == "synthetic":
        if angles is None:
            raise VisionError("the synthetic camera needs a subject (angles over time)")
        return SyntheticSource(angles, view=view, seed=seed)
    if isinstance(spec, int) or (isinstance(spec, str) and spec.isdigit()):
        return OpenCVSource(int(spec), view=view)
    if Path(spec).is_dir():
        return FolderSource(spec, view=view)
    return OpenCVSource(spec, view=view)
