"""Capturing one prompted pose: wait for a still glove, pair a frame with the hold, store it.

The paper pairs each camera image with the glove data "recorded at the same times". Here a
capture is: the glove's raw records over a *hold window* in which every sensor stayed still
(so the hand really holds a pose, not passing through one), the camera frame taken inside that
window, the vision result of the frame, all written durably to the session before it is
acknowledged. Everything slow (rendering or grabbing the frame, vision, disk) runs in a worker
thread, so the live stream keeps flowing.
"""

from __future__ import annotations

import asyncio
import time
from collections import deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from handeyed.calibration.session import Session
from handeyed.errors import CalibrationError, VisionError
from handeyed.hand import JOINT_INDEX, JOINT_NAMES
from handeyed.records import CapturePose, RawRecord

if TYPE_CHECKING:  # the vision package (OpenCV) is only imported when a capture runs
    from handeyed.vision.sources import CameraSource

#: Hold window, seconds of glove records the capture pairs with the frame.
HOLD_S = 0.5
#: A sensor is still when its standard deviation over the window is at most this (8-bit counts;
#: ×16 for 12-bit records). A real static CG III capture shows ≤ 1.5 counts of 12 bits.
STILL_STD_COUNTS = 1.5


class RecordTap:
    """The recent raw records of the live stream (a bounded ring), for captures to read.

    ``push`` is called by the stream for every record; it is a deque append and an event set.
    """

    def __init__(self, capacity: int = 4096) -> None:
        self._records: deque[RawRecord] = deque(maxlen=capacity)
        self._event = asyncio.Event()

    def push(self, record: RawRecord) -> None:
        self._records.append(record)
        self._event.set()

    async def wait(self, timeout_s: float) -> bool:
        """Wait for the next record; False on timeout."""
        self._event.clear()
        try:
            await asyncio.wait_for(self._event.wait(), timeout_s)
        except TimeoutError:
            return False
        return True

    def window(self, seconds: float) -> list[RawRecord]:
        """The records of the last ``seconds`` (by their ``t_ns``)."""
        if not self._records:
            return []
        newest = self._records[-1].t_ns
        start = newest - int(seconds * 1e9)
        return [r for r in self._records if r.t_ns >= start]


def is_still(records: list[RawRecord], max_std_counts: float) -> bool:
    """True when no sensor's standard deviation over ``records`` exceeds ``max_std_counts``."""
    if len(records) < 3:
        return False
    counts = np.asarray([r.sensors for r in records], dtype=float)
    return bool(counts.std(axis=0).max() <= max_std_counts)


def _read_view(camera: CameraSource, view: str) -> Any:
    """One frame of ``view`` (a synthetic camera renders it; a real one is simply read)."""
    camera.view = view
    return camera.read()


@dataclass(frozen=True)
class CaptureOutcome:
    """What a capture acknowledges: where it is stored and what the camera could measure."""

    index: int
    pose: str
    view: str
    samples: int
    measured: dict[str, float]
    unmeasured: dict[str, str]
    vision_error: str | None
    path: str
    label_error_deg: dict[str, float] = field(default_factory=dict)  # synthetic captures only

    def as_json(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "pose": self.pose,
            "view": self.view,
            "samples": self.samples,
            "measured": self.measured,
            "unmeasured": self.unmeasured,
            "vision_error": self.vision_error,
            "path": self.path,
            "label_error_deg": self.label_error_deg,
        }


async def wait_still(
    tap: RecordTap, *, hold_s: float = HOLD_S, max_std_counts: float = STILL_STD_COUNTS,
    timeout_s: float = 15.0, min_rate_hz: float = 20.0,
) -> list[RawRecord]:  # fmt: skip
    """The records of the first hold window in which the glove is still.

    CalibrationError after ``timeout_s`` without one (the user never held still, or no records).
    """
    deadline = time.monotonic() + timeout_s
    needed = max(3, int(hold_s * min_rate_hz))
    while time.monotonic() < deadline:
        if not await tap.wait(min(1.0, max(0.01, deadline - time.monotonic()))):
            continue
        window = tap.window(hold_s)
        if len(window) >= needed and is_still(window, max_std_counts):
            return window
    raise CalibrationError(
        f"the glove was not still for {hold_s} s within {timeout_s} s (hold the pose steady)"
    )


def _vision_json(result: Any) -> dict[str, Any]:
    import json

    return dict(json.loads(result.to_json()))


async def capture_pose(
    pose: CapturePose,
    *,
    tap: RecordTap,
    camera: CameraSource,
    session: Session,
    hand: str = "right",
    bits: int = 8,
    hold_s: float = HOLD_S,
    timeout_s: float = 15.0,
    keep_truth: bool = False,
) -> CaptureOutcome:
    """Wait for a still hold of ``pose``, grab the frame, measure it, store it durably.

    The returned outcome is only produced after the capture is on disk. A frame the vision
    cannot use is still stored (its glove samples are kept) with the reason, and measures
    nothing. ``keep_truth`` stores the synthetic frame's truth (evaluation and tests only).
    """
    from handeyed.vision.pipeline import measure
    from handeyed.vision.render import encode_png

    scale = 16.0 if bits == 12 else 1.0
    window = await wait_still(tap, hold_s=hold_s, max_std_counts=STILL_STD_COUNTS * scale,
                              timeout_s=timeout_s)  # fmt: skip
    frame = await asyncio.to_thread(_read_view, camera, pose.view)
    target = np.array([pose.target.get(j, 0.0) for j in JOINT_NAMES])
    vision_error = None
    try:
        result = await asyncio.to_thread(measure, frame.image, pose.view, hand=hand, prompt=target)
        vision = _vision_json(result)
    except VisionError as err:
        vision_error = str(err)
        vision = {"angles": {}, "confidence": {}, "unmeasured": {}, "error": vision_error}
    png = await asyncio.to_thread(encode_png, frame.image)
    truth = getattr(frame, "truth", None)
    truth_map = (
        dict(zip(JOINT_NAMES, np.asarray(truth, float).tolist(), strict=True))
        if keep_truth and truth is not None
        else None
    )
    sensors = np.asarray([r.sensors for r in window])
    path = await asyncio.to_thread(
        session.add_capture,
        pose=pose.name,
        view=pose.view,
        t_ns=[r.t_ns for r in window],
        seq=[r.seq for r in window],
        sensors=sensors,
        frame_t_ns=int(frame.t_ns),
        vision=vision,
        png=png,
        truth=truth_map,
    )
    label_err: dict[str, float] = {}
    if truth is not None:
        for joint, value in vision.get("angles", {}).items():
            if joint in JOINT_INDEX:
                label_err[joint] = float(np.degrees(value - truth[JOINT_INDEX[joint]]))
    return CaptureOutcome(
        index=int(path.name.split("-", 1)[0]),
        pose=pose.name,
        view=pose.view,
        samples=len(window),
        measured={k: float(v) for k, v in vision.get("angles", {}).items()},
        unmeasured=dict(vision.get("unmeasured", {})),
        vision_error=vision_error,
        path=str(path),
        label_error_deg=label_err,
    )


class Prompter(Protocol):
    """Whoever presents the prompts to the person calibrating (a screen, a console, or the
    simulated user of :mod:`handeyed.synthetic.user`, who then forms the pose itself)."""

    async def show(self, pose: CapturePose) -> None:
        """Present ``pose``; returns once the prompt is up (the capture then waits for a hold)."""

    def release(self) -> None:
        """The session is over: nothing is prompted any more."""


async def prompt_and_capture(
    pose: CapturePose, *, prompter: Prompter | None, **capture: Any
) -> CaptureOutcome:
    """:func:`capture_pose` after ``prompter`` has shown the prompt."""
    if prompter is not None:
        await prompter.show(pose)
    return await capture_pose(pose, **capture)
