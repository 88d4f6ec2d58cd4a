"""Capturing one prompted pose: wait for the person to form it, pair a frame with the hold,
store it.

The paper pairs each camera image with the glove data "recorded at the same times". Here a
capture is: the glove's raw records over a *hold window* in which every sensor stayed still
(so the hand really holds a pose, not passing through one), the camera frame taken inside that
hold, the vision result of the frame, all written durably to the session before it is
acknowledged. Everything slow (rendering or grabbing the frame, vision, disk) runs in a worker
thread, so the live stream keeps flowing.

People are not the simulated user. So a hold only counts once the hand has *moved away* from the
previous capture's pose (someone still holding pose N is not captured as N+1), and when the
daemon's current map says the held pose is not even near the prompt it is not taken either. The
frame must be newer than the hold's start (a webcam's buffer hands out old frames) and the glove
still still when it was taken. A frame whose vision measured too little is stored but marked
unusable, and the reply asks for the pose again with the reason.

Waits and deadlines are on the event loop's clock, so on a virtual-time loop (the virtual
glove, :mod:`handeyed.clock`) a capture is exact whatever the machine's load.
"""

from __future__ import annotations

import asyncio
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from handeyed.calibration.session import Session
from handeyed.errors import CalibrationError, VisionError
from handeyed.hand import JOINT_INDEX, JOINT_NAMES, angles_vector
from handeyed.records import CapturePose, RawRecord
from handeyed.vision.intrinsics import NOMINAL, CameraSetup

if TYPE_CHECKING:  # the vision package (OpenCV) is only imported when a capture runs
    from handeyed.vision.sources import CameraSource

#: Hold window, seconds of glove records the capture pairs with the frame.
HOLD_S = 0.5
#: A sensor is still when its standard deviation over the window is at most this (8-bit counts;
#: ×16 for 12-bit records). A real static CG III capture shows ≤ 1.5 counts of 12 bits.
STILL_STD_COUNTS = 1.5
#: Before a hold counts, some sensor must have moved this far from the previous capture's mean
#: (8-bit counts, about 6° of a finger joint; ×16 for 12-bit). Consecutive prompts differ by at
#: least 15° on some joint.
MOVE_COUNTS = 8.0
#: A hold is refused when the daemon's current map puts it further than this from the prompt,
#: RMS over the joints the view measures, degrees. Loose on purpose: an uncalibrated map is up
#: to ~26° off on unusual hands (measured on 12 random subjects); this only catches a person
#: holding something else entirely.
MATCH_DEG = 40.0
#: Frames read, at most, to get one newer than the hold's start (a webcam buffers a few).
FRAME_TRIES = 8
#: Fewer markers than this in a frame that measured no joint means the hand was not seen.
MIN_MARKERS_IN_VIEW = 4
#: A hand already this close to the first prompt (RMS degrees by the current map) need not move
#: first: someone asked for a flat hand who holds one is ready.
READY_DEG = 15.0


def counts_scale(bits: int) -> float:
    """How many counts of a ``bits``-bit record make one 8-bit count: the thresholds here are
    in 8-bit counts."""
    return 16.0 if bits == 12 else 1.0


class HoldBroken(CalibrationError):
    """The hold ended before a frame inside it was taken (the hand moved, or the camera gave
    only older frames): the capture waits for the next hold, until its deadline."""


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
        """Wait for the next record; False on timeout.

        ``asyncio.timeout``, not ``wait_for``: on Python 3.11 ``wait_for`` can swallow a
        cancellation that arrives as the event is set, which at 100 records/s is often, and a
        cancelled capture would run on.
        """
        self._event.clear()
        try:
            async with asyncio.timeout(timeout_s):
                await self._event.wait()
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

    def since(self, t_ns: int) -> list[RawRecord]:
        """The records whose ``t_ns`` is ``t_ns`` or later."""
        return [r for r in self._records if r.t_ns >= t_ns]

    @property
    def newest_ns(self) -> int:
        """``t_ns`` of the newest record (0 before the first)."""
        return self._records[-1].t_ns if self._records else 0


def is_still(records: list[RawRecord], max_std_counts: float) -> bool:
    """True when no sensor's standard deviation over ``records`` exceeds ``max_std_counts``."""
    if len(records) < 3:
        return False
    counts = np.asarray([r.sensors for r in records], dtype=float)
    return bool(counts.std(axis=0).max() <= max_std_counts)


#: One camera read at a time: a session's capture and the console's preview share the camera,
#: and a synthetic camera's view is set just before it is read.
_CAMERA_READS = threading.Lock()


def read_view(camera: CameraSource, view: str) -> Any:
    """One frame of ``view`` (a synthetic camera renders it; a real one is simply read).
    Blocking: call it on a worker thread."""
    with _CAMERA_READS:
        camera.view = view
        return camera.read()


def _mean_counts(records: list[RawRecord]) -> np.ndarray:
    return np.asarray([r.sensors for r in records], dtype=float).mean(axis=0)


@dataclass(frozen=True)
class HoldCheck:
    """What a hold must be besides still: away from the previous capture, near the prompt.

    ``moved_from`` is the previous capture's mean counts; without one and with ``from_prompt``,
    the hand must move from where it was when the prompt appeared (so a hand resting in some
    other still pose is not taken); neither: no movement needed (a ``manual`` capture, or the
    same pose in another view). ``angles_of(counts)`` maps mean counts with the daemon's
    current profile (radians, 25); ``target`` the prompt's angles; ``joints`` the indices
    compared.
    """

    moved_from: np.ndarray | None = None
    from_prompt: bool = False
    move_counts: float = MOVE_COUNTS
    angles_of: Callable[[np.ndarray], np.ndarray] | None = None
    target: np.ndarray | None = None
    joints: tuple[int, ...] = ()
    match_deg: float = MATCH_DEG
    #: No hold counts until this long after the prompt (s): time to turn the hand to a view.
    not_before_s: float = 0.0

    def for_pose(self, pose: CapturePose, bits: int) -> HoldCheck:
        """This check for ``pose``: its angles, the joints its view measures, the movement
        threshold at the record resolution (``bits``)."""
        from handeyed.vision.views import get_view

        if self.target is not None:
            return self
        target = angles_vector(pose.target)
        joints = tuple(JOINT_INDEX[j] for j in get_view(pose.view).measures)
        return replace(self, target=target, joints=joints,
                       move_counts=self.move_counts * counts_scale(bits))  # fmt: skip

    def moved(self, counts: np.ndarray) -> bool:
        if self.moved_from is None or len(self.moved_from) != len(counts):
            return True
        return bool(np.abs(counts - self.moved_from).max() >= self.move_counts)

    def off_prompt_deg(self, counts: np.ndarray) -> float:
        """RMS distance of the held pose from the prompt, degrees (0 when not checked)."""
        if self.angles_of is None or self.target is None or not self.joints:
            return 0.0
        idx = list(self.joints)
        diff = self.angles_of(counts)[idx] - self.target[idx]
        return float(np.degrees(np.sqrt(np.mean(diff**2))))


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
    #: Why the pose must be captured again (the capture is kept but not counted), or None.
    retake: str | None = None
    #: Mean counts of the hold (the next capture waits for the hand to move away from them).
    counts: np.ndarray | None = field(default=None, repr=False)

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
            "retake": self.retake,
        }


async def wait_still(
    tap: RecordTap, *, hold_s: float = HOLD_S, max_std_counts: float = STILL_STD_COUNTS,
    timeout_s: float = 15.0, min_rate_hz: float = 20.0, check: HoldCheck | None = None,
) -> list[RawRecord]:  # fmt: skip
    """The records of the first hold window in which the glove is still and which ``check``
    accepts: after the hand moved away from the previous capture, near the prompt.

    CalibrationError after ``timeout_s`` without one, saying what was missing (no records, the
    hand never moved, never held still, or held something far from the prompt).
    """
    check = check or HoldCheck()
    now = asyncio.get_running_loop().time  # the loop's clock: virtual on a virtual-time loop
    started = now()
    deadline = started + timeout_s
    needed = max(3, int(hold_s * min_rate_hz))
    moved = False
    why = "no glove records arrived"
    while now() < deadline:
        if not await tap.wait(min(1.0, max(0.01, deadline - now()))):
            continue
        if now() - started < check.not_before_s:
            why = "the hand was not turned to the view in time"
            continue
        if not moved:
            moved = check.moved(_mean_counts(tap.window(0.1)))
            why = "the hand did not move away from the last pose (form the new one)"
            if not moved:
                continue
        window = tap.window(hold_s)
        if len(window) < needed or not is_still(window, max_std_counts):
            why = f"the glove was not still for {hold_s} s (hold the pose steady)"
            continue
        off = check.off_prompt_deg(_mean_counts(window))
        if off > check.match_deg:
            why = (f"the held pose is {off:.0f}° from the prompt by the current map "
                   "(form the pose shown)")  # fmt: skip
            continue
        return window
    raise CalibrationError(f"no capture within {timeout_s:g} s: {why}")


async def frame_in_hold(
    camera: CameraSource, view: str, tap: RecordTap, window: list[RawRecord], *,
    max_std_counts: float = STILL_STD_COUNTS, tries: int = FRAME_TRIES,
    settle_s: float = 0.2,
) -> Any:  # fmt: skip
    """A frame taken inside the hold that ``window`` began: newer than its start (older ones,
    a webcam's buffer, are read past), and with the glove still still when it was taken.

    The age check holds for sources that stamp a frame when it was exposed; an OpenCV device
    stamps it when read, and makes that the same by grabbing past its driver's buffer first
    (:func:`~handeyed.vision.sources.grab_fresh`).

    CalibrationError when the camera gives only old frames, or the hand moved meanwhile.
    """
    start_ns = window[0].t_ns
    now = asyncio.get_running_loop().time
    stale = 0
    for _ in range(tries):
        try:
            frame = await asyncio.to_thread(read_view, camera, view)
        except VisionError as err:
            raise CalibrationError(f"the camera failed: {err}") from None
        if frame.t_ns < start_ns:
            stale += 1
            continue
        deadline = now() + settle_s  # records up to the frame's time may still come
        while tap.newest_ns < frame.t_ns and now() < deadline:
            await tap.wait(settle_s)
        held = [r for r in tap.since(start_ns) if r.t_ns <= max(frame.t_ns, window[-1].t_ns)]
        if not is_still(held, max_std_counts):
            raise HoldBroken("the hand moved while the frame was taken (hold still)")
        return frame
    raise HoldBroken(
        f"the camera gave {stale} frame(s) older than the hold and no newer one "
        "(a buffered or frozen camera?)"
    )


def _retake_reason(vision: dict[str, Any], error: str | None) -> str | None:
    """Why a capture must be taken again, or None: the frame was unusable, or it measured no
    joint and found hardly a marker (the hand out of view, the lens covered, the light wrong).

    A pose in which markers were found but no joint could be measured (a deep curl seen from
    the side, a fist) is not retaken: another try would not see more.
    """
    if error is not None:
        return f"the camera measured nothing: {error}"
    if vision.get("angles"):
        return None
    found = len(vision.get("markers", []))
    if found >= MIN_MARKERS_IN_VIEW:
        return None
    return (
        f"the camera measured no joint and found {found} marker(s): check that the hand "
        "is in view, the markers and the light"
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
    check: HoldCheck | None = None,
    setup: CameraSetup = NOMINAL,
    hand_length_mm: float = 185.0,
) -> CaptureOutcome:
    """Wait for a hold of ``pose`` (see :func:`wait_still`), take a frame inside it, measure
    it, store it durably.

    The returned outcome is only produced after the capture is on disk. A frame the vision
    cannot use, or in which it measured no joint although it expected markers in sight, is
    still stored (its glove samples are kept) but marked unusable, and the outcome says why
    (``retake``). ``keep_truth`` stores the synthetic frame's truth (evaluation and tests only).
    ``setup`` is the camera's lens and distance, ``hand_length_mm`` the user's hand, for the
    vision. A hold that breaks before its frame is taken (the hand moved, only old frames) is
    followed by the next one until ``timeout_s``.
    """
    from handeyed.vision.pipeline import measure
    from handeyed.vision.render import encode_png

    scale = counts_scale(bits)
    target = angles_vector(pose.target)
    if check is not None:
        check = check.for_pose(pose, bits)
    now = asyncio.get_running_loop().time
    deadline = now() + timeout_s
    while True:  # a hold broken before its frame (a twitch) is followed by the next one
        window = await wait_still(tap, hold_s=hold_s, max_std_counts=STILL_STD_COUNTS * scale,
                                  timeout_s=max(0.01, deadline - now()),
                                  check=check)  # fmt: skip
        try:
            frame = await frame_in_hold(camera, pose.view, tap, window,
                                        max_std_counts=STILL_STD_COUNTS * scale)  # fmt: skip
            break
        except HoldBroken:
            if now() >= deadline:
                raise
    h, w = frame.image.shape[:2]
    try:
        setup.intrinsics_at(w, h)  # the lens file must fit the frames (not a retake's matter)
    except VisionError as err:
        raise CalibrationError(str(err)) from None
    vision_error = None
    try:
        result = await asyncio.to_thread(measure, frame.image, pose.view, hand=hand, prompt=target,
                                         hand_length_mm=hand_length_mm, setup=setup)  # fmt: skip
        vision = _vision_json(result)
    except VisionError as err:
        vision_error = str(err)
        vision = {"angles": {}, "confidence": {}, "unmeasured": {}, "error": vision_error}
    retake = _retake_reason(vision, vision_error)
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
        usable=retake is None,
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
        retake=retake,
        counts=_mean_counts(window),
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
    """:func:`capture_pose` after ``prompter`` has shown the prompt (a check that asks for it
    first notes where the hand was when the prompt appeared)."""
    check: HoldCheck | None = capture.get("check")
    if check is not None and check.moved_from is None and check.from_prompt:
        tap: RecordTap = capture["tap"]
        check = check.for_pose(pose, capture.get("bits", 8))
        if not tap.newest_ns:  # a session just opened: its tap has seen no record yet
            await tap.wait(timeout_s=1.0)
        before = tap.window(0.1)
        # The hand must leave where it was, unless it already holds the prompt.
        if before:
            counts = _mean_counts(before)
            ready = check.angles_of is not None and check.off_prompt_deg(counts) <= READY_DEG
            if not ready:
                check = replace(check, moved_from=counts)
        capture["check"] = check
    if prompter is not None:
        await prompter.show(pose)
    return await capture_pose(pose, **capture)
