"""Camera sources: OpenCV capture (device index, URL, video file), an image folder, and the
synthetic camera tied to an emulated subject.

Every source yields :class:`~handeyed.records.Frame` objects whose ``t_ns`` is the host
wall clock (``time.time_ns()``) when the frame was read: the same clock as glove records, so a
frame can be paired with the glove samples of its hold. Sources are context managers; ``read()``
returns the next frame or raises :class:`~handeyed.errors.VisionError` (no more frames, device
gone). ``open_source(spec)`` picks one from a config value (DESIGN §4.3 ``[camera] source``).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from handeyed.clock import SYSTEM_CLOCK, Clock
from handeyed.errors import VisionError
from handeyed.records import Frame
from handeyed.vision.synthetic import CameraTiming, SyntheticCamera

log = logging.getLogger(__name__)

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


@dataclass(frozen=True, slots=True)
class DeviceMode:
    """What to ask a camera device for (``[camera]``): ``width``×``height`` px and ``fps``
    (0: the device's default), ``exposure`` in the driver's units (V4L2: 100 µs; 0: auto)."""

    width: int = 0
    height: int = 0
    fps: float = 0.0
    exposure: float = 0.0


#: Grabs at most per read, to get past the frames a device's driver has buffered.
FLUSH_GRABS = 6
#: A device that does not report its rate is taken to run at this many frames/s.
DEFAULT_FPS = 30.0


def grab_fresh(grab: Callable[[], bool], *, frame_s: float, max_grabs: int = FLUSH_GRABS,
               clock: Callable[[], float] = time.monotonic) -> int:  # fmt: skip
    """Grab frames until one was waited for, so that it was exposed after this call began.

    A driver hands out its buffered frames at once; a grab that takes at least half a frame
    period (``frame_s``, seconds) waited for the sensor. Returns the grabs made (at most
    ``max_grabs``: a device that never makes one wait gives its newest after that many).
    ``VisionError`` when a grab fails (device lost).
    """
    for n in range(1, max_grabs + 1):
        t0 = clock()
        if not grab():
            raise VisionError("no frame (device lost)")
        if clock() - t0 >= frame_s / 2:
            return n
    return max_grabs


class OpenCVSource(CameraSource):
    """A camera device (index or ``/dev/videoN``), a stream URL or a video file, through
    ``cv2.VideoCapture``.

    A live source (a device or URL) is asked for ``mode`` and for a one-frame buffer, and each
    :meth:`read` grabs past the frames its driver buffered (:func:`grab_fresh`), so the frame is
    one exposed after the read began: a capture pairs it with the glove's hold. A video file is
    read frame by frame. ``open_capture`` stands in for ``cv2.VideoCapture`` and ``clock``
    (seconds) for the monotonic clock that times the grabs (tests).
    """

    def __init__(self, spec: int | str, *, view: str = "back", mode: DeviceMode = DeviceMode(),
                 open_capture: Callable[[int | str], Any] | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:  # fmt: skip
        import cv2

        self.spec = spec
        self.view = view
        self.clock = clock
        # A read runs on a worker thread; close() from the loop waits for it, never frees the
        # device under it.
        self._lock = threading.Lock()
        self.live = not (isinstance(spec, str) and Path(spec).is_file() and "://" not in spec)
        self._cap: Any = (open_capture or cv2.VideoCapture)(spec)
        if not self._cap.isOpened():
            self._cap.release()
            raise VisionError(
                f"camera {spec!r}: cannot open (no such device, URL or file; for a device: is "
                "it plugged in, and may this user open it? (the video group))"
            )
        self.frame_s = 1.0 / DEFAULT_FPS
        if self.live:
            self._apply(mode)

    def _apply(self, mode: DeviceMode) -> None:
        import cv2

        cap = self._cap
        cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)  # not every backend honours it: reads drain too
        if mode.width and mode.height:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, mode.width)
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, mode.height)
            got = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
            if got != (mode.width, mode.height):
                log.warning("camera %r: asked for %d×%d, the device gives %d×%d (camera.width, "
                            "camera.height)", self.spec, mode.width, mode.height, *got)  # fmt: skip
        if mode.fps:
            cap.set(cv2.CAP_PROP_FPS, mode.fps)
        if mode.exposure:
            cap.set(cv2.CAP_PROP_AUTO_EXPOSURE, 1)  # V4L2: 1 is manual, 3 aperture priority
            cap.set(cv2.CAP_PROP_EXPOSURE, mode.exposure)
        fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        self.frame_s = 1.0 / (fps if 1.0 <= fps <= 1000.0 else DEFAULT_FPS)

    def read(self) -> Frame:
        with self._lock:
            return self._read()

    def _read(self) -> Frame:
        if self._cap is None:
            raise VisionError(f"camera {self.spec!r}: closed")
        if self.live:
            try:
                grab_fresh(self._cap.grab, frame_s=self.frame_s, clock=self.clock)
            except VisionError as err:
                raise VisionError(f"camera {self.spec!r}: {err}") from None
            ok, image = self._cap.retrieve()
        else:
            ok, image = self._cap.read()
        t_ns = time.time_ns()
        if not ok or image is None:
            raise VisionError(f"camera {self.spec!r}: no frame (end of video or device lost)")
        return Frame(image=image, t_ns=t_ns, view=self.view)

    def close(self) -> None:
        with self._lock:
            if self._cap is not None:
                self._cap.release()
                self._cap = None


class FolderSource(CameraSource):
    """The images of a folder, in name order (PNG, JPEG, BMP, TIFF), or one image file."""

    def __init__(self, folder: str | Path, *, view: str = "back") -> None:
        self.folder = Path(folder)
        self.view = view
        if self.folder.is_file() and is_image_path(self.folder):
            self.files = [self.folder]
        elif not self.folder.is_dir():
            raise VisionError(f"{self.folder}: not an image or a folder of images")
        else:
            self.files = sorted(p for p in self.folder.iterdir() if is_image_path(p))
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
    Frames are stamped with ``clock``'s wall time (the glove's: a virtual glove's is virtual).
    """

    def __init__(self, angles: Callable[[int], np.ndarray], *, view: str = "back",
                 seed: int | None = None, width: int = 640, height: int = 480,
                 hand: str = "right", hand_length_mm: float = 185.0,
                 finger_deg: float = 3.0, clock: Clock = SYSTEM_CLOCK) -> None:  # fmt: skip
        self.angles = angles
        self.view = view
        self.hand = hand
        self.hand_length_mm = hand_length_mm
        self.camera = SyntheticCamera(seed, width, height, finger_deg=finger_deg)
        self.clock = clock

    def read(self) -> Frame:
        t_ns = self.clock.time_ns()
        return self.camera.capture(self.angles(t_ns), self.view, hand=self.hand,
                                   hand_length_mm=self.hand_length_mm, t_ns=t_ns)  # fmt: skip


#: Frame faults a synthetic video camera can be told to make (per-frame probability each):
#: the hand out of the picture, a frame smeared by a jolt, the white balance gone (no marker
#: colour left).
FRAME_FAULTS = ("no_hand", "blur", "colours")


@dataclass(frozen=True, slots=True)
class VideoSlot:
    """One frame a video camera exposes: its index ``k``, the true exposure mid-point and the
    stamp the host gets (``exposure_ns`` + latency, ns on the glove records' clock), and for
    the synthetic camera the hand then (``truth``, (25,) radians; ``speed_rad_s`` of its
    fastest joint) and the ``view``."""

    k: int
    exposure_ns: int
    stamp_ns: int
    view: str
    truth: np.ndarray | None = None
    speed_rad_s: float = 0.0


class SyntheticVideoSource(CameraSource):
    """The synthetic camera as a video camera: frames at ``timing.fps`` from ``t0_ns``, each
    rendered at its exposure mid-point with motion blur proportional to the hand's speed,
    stamped ``timing.latency_s`` late, a few dropped (see
    :class:`~handeyed.vision.synthetic.CameraTiming`).

    ``angles(t_ns)`` is the hand's true pose at a wall time (the emulated glove's); ``faults``
    maps :data:`FRAME_FAULTS` names to per-frame probabilities. Rendering is a pure function of
    ``(seed, k)`` and the slot, so frames may be rendered on any thread in any order
    (:meth:`slot` then :meth:`render`); :meth:`read` is the live camera (waits on ``clock``
    for the next frame; frames whose time passed while it rendered are lost, counted in
    :attr:`missed`).
    """

    def __init__(self, angles: Callable[[int], np.ndarray], *, view: str = "back",
                 seed: int = 0, width: int = 640, height: int = 480, hand: str = "right",
                 hand_length_mm: float = 185.0, timing: CameraTiming | None = None,
                 clock: Clock = SYSTEM_CLOCK, t0_ns: int | None = None,
                 faults: dict[str, float] | None = None) -> None:  # fmt: skip
        unknown = set(faults or {}) - set(FRAME_FAULTS)
        if unknown:
            raise VisionError(f"unknown frame fault(s) {sorted(unknown)} (known: "
                              f"{', '.join(FRAME_FAULTS)})")  # fmt: skip
        self.angles = angles
        self.view = view
        self.seed = int(seed)
        self.size = (width, height)
        self.hand = hand
        self.hand_length_mm = hand_length_mm
        self.timing = timing if timing is not None else CameraTiming.drawn(self.seed)
        self.clock = clock
        self.t0_ns = clock.time_ns() if t0_ns is None else int(t0_ns)
        self.faults = dict(faults or {})
        self.missed = 0
        self._next_k = 0

    def _rng(self, k: int, purpose: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, purpose, k])

    def dropped(self, k: int) -> bool:
        """Whether frame ``k`` never arrives (drawn by the seed)."""
        return bool(self._rng(k, 0xD0).random() < self.timing.drop_rate)

    def slot(self, k: int, view: str | None = None) -> VideoSlot:
        """Frame ``k``'s times and the hand at its exposure (call it at that time, or later
        while the hand's motion is unchanged)."""
        period = self.timing.period_ns
        exposure = self.t0_ns + k * period
        half = round(self.timing.exposure_s * 5e8)
        truth = np.asarray(self.angles(exposure), float)
        a, b = np.asarray(self.angles(exposure - half)), np.asarray(self.angles(exposure + half))
        speed = float(np.abs(b - a).max() / (2 * half * 1e-9))
        return VideoSlot(k, exposure, exposure + round(self.timing.latency_s * 1e9),
                         view or self.view, truth, speed)  # fmt: skip

    def render(self, slot: VideoSlot) -> Frame:
        """The frame of ``slot`` (pure: the same slot gives the same image)."""
        assert slot.truth is not None
        rng = self._rng(slot.k, 0xF4)
        camera = SyntheticCamera(None, *self.size, finger_deg=0.0)
        camera.rng = rng
        fault = next((f for f in FRAME_FAULTS if rng.random() < self.faults.get(f, 0.0)), None)
        blur = self.timing.blur_px(slot.speed_rad_s) + (9.0 if fault == "blur" else 0.0)
        frame = camera.capture(slot.truth, slot.view, hand=self.hand,
                               hand_length_mm=self.hand_length_mm, t_ns=slot.stamp_ns,
                               motion_blur_px=blur)  # fmt: skip
        if fault == "no_hand":
            image = np.clip(camera._background() + rng.normal(0, 2.5, (*frame.image.shape,)),
                            0, 255).astype(np.uint8)  # fmt: skip
            return Frame(image=image, t_ns=slot.stamp_ns, view=slot.view, hand=self.hand)
        if fault == "colours":
            grey = frame.image.mean(axis=2, keepdims=True)
            image = np.repeat(grey, 3, axis=2).astype(np.uint8)
            return Frame(image=image, t_ns=slot.stamp_ns, view=slot.view, hand=self.hand)
        return frame

    def read(self) -> Frame:
        """The next frame, live: waits (on the clock, sleeping) until it has been exposed and
        stamped; frames whose time already passed are lost (:attr:`missed`)."""
        period = self.timing.period_ns
        latency = round(self.timing.latency_s * 1e9)
        now = self.clock.time_ns()
        due_k = max(self._next_k, -(-(now - latency - self.t0_ns) // period))
        self.missed += due_k - self._next_k
        k = due_k
        while self.dropped(k):
            k += 1
        self._next_k = k + 1
        stamp = self.t0_ns + k * period + latency
        wait_s = (stamp - self.clock.time_ns()) / 1e9
        if wait_s > 0:
            time.sleep(wait_s)
        return self.render(self.slot(k))


def is_image_path(path: Path) -> bool:
    return path.suffix.lower() in IMAGE_SUFFIXES


def open_source(spec: str | int, *, view: str = "back",
                angles: Callable[[int], np.ndarray] | None = None, seed: int | None = None,
                mode: DeviceMode = DeviceMode()) -> CameraSource:  # fmt: skip
    """A source from a ``[camera] source`` value: ``"synthetic"``, a device index (``0``) or
    path (``/dev/video0``), an image or image folder, a video file or a URL. ``angles`` drives
    the synthetic camera; ``mode`` is asked of a device."""
    if spec == "synthetic":
        if angles is None:
            raise VisionError("the synthetic camera needs a subject (angles over time)")
        return SyntheticSource(angles, view=view, seed=seed)
    if isinstance(spec, int) or (isinstance(spec, str) and spec.isdigit()):
        return OpenCVSource(int(spec), view=view, mode=mode)
    path = Path(spec)
    if path.is_dir() or (path.is_file() and is_image_path(path)):
        return FolderSource(spec, view=view)
    if not path.exists() and "://" not in spec:
        raise VisionError(f"camera {spec!r}: no such device or file")
    return OpenCVSource(spec, view=view, mode=mode)
