"""Recording a video calibration: the camera runs through each guided segment, every frame is
measured, the glove's records are kept, and the segment is stored.

One segment (:class:`~handeyed.calibration.motion.Segment`) is played at a time. While it plays,
the camera is read continuously on its own thread and each frame goes through a bounded queue
to worker threads that run the same vision measurement a still capture runs
(:func:`handeyed.vision.pipeline.measure`), given the animation's pose of a moment before as the
prompt (people follow an animation :data:`REACTION_S` late). If the workers fall behind the
camera, the oldest waiting frame is dropped and counted (``behind``): the glove stream, which
only feeds the record tap, never waits for any of this. A frame the vision cannot use (no hand
in view, blurred, the wrong colours, nothing measurable) is skipped and counted by reason; it
never ends the segment.

What a segment produced (:class:`SegmentTake`) is stored durably in the session
(:meth:`~handeyed.calibration.session.Session.add_segment`): the glove records over the segment,
each frame's stamp and labels (or why it was skipped), a few keyframe images; not 30 images a
second. :func:`video_rows` turns a stored session into fitter rows: the latency estimated from
the data (:mod:`handeyed.calibration.latency`), each frame paired with the counts at its
exposure (:mod:`handeyed.calibration.pairing`).
"""

from __future__ import annotations

import threading
from collections import Counter, deque
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from handeyed.calibration.latency import LatencyEstimate, estimate_latency
from handeyed.calibration.motion import Segment, motion_of
from handeyed.calibration.pairing import (
    FrameLabels,
    GloveTrack,
    PairedRows,
    no_observations,
    pair,
)
from handeyed.calibration.session import Session
from handeyed.errors import VisionError
from handeyed.hand import JOINT_INDEX, JOINT_NAMES
from handeyed.records import Frame, RawRecord
from handeyed.vision.intrinsics import NOMINAL, CameraSetup

if TYPE_CHECKING:
    from handeyed.vision.sources import CameraSource

#: The vision's prompt for a frame is the animation this long before it (s): a person mirrors
#: an animation a fraction of a second late, and the prompt tells the colours apart by finger.
REACTION_S = 0.25
#: Frames waiting for a worker, at most; beyond it the oldest is dropped (``behind``).
QUEUE_FRAMES = 16
#: Worker threads measuring frames (the vision releases the GIL in OpenCV).
WORKERS = 2
#: Keyframe images kept per segment (evenly spaced usable frames).
KEYFRAMES = 3
#: Fewer markers than this in a frame that measured no joint: the hand was not in view.
MIN_MARKERS = 4

#: Why a frame was skipped, as counted: no hand (nothing marker-like: out of view, blurred,
#: the wrong colours), nothing measurable (markers but no joint), or the vision failed.
SKIP_REASONS = ("no_hand", "unmeasured", "vision_error")


@dataclass(frozen=True)
class FrameLabel:
    """One measured frame: its camera stamp ``t_ns``, ``view``, the joint ``angles`` (radians)
    and their ``confidence`` it measured, or ``skipped`` (one of :data:`SKIP_REASONS`) and
    ``note`` why; ``truth`` is the synthetic hand at its exposure (25 radians; evaluation).
    ``observations``: joint → the raw view measurement its angle was inverted from, for the
    labels that lean on an angle the view does not see (the thumb's TM angles), and, for a
    frame with such a label, ``prompt``: the pose (25 radians) the vision measured the frame
    against, which is where it took those angles from (see
    :mod:`handeyed.calibration.relabel`)."""

    t_ns: int
    view: str
    angles: dict[str, float]
    confidence: dict[str, float]
    skipped: str | None = None
    note: str = ""
    unmeasured: dict[str, str] = field(default_factory=dict)
    truth: tuple[float, ...] | None = None
    observations: dict[str, list[float]] = field(default_factory=dict)
    prompt: tuple[float, ...] | None = None

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"t_ns": int(self.t_ns), "view": self.view,
                               "angles": self.angles, "confidence": self.confidence,
                               "skipped": self.skipped, "unmeasured": self.unmeasured}  # fmt: skip
        if self.note:
            out["note"] = self.note
        if self.observations:
            out["observations"] = self.observations
        if self.prompt is not None:
            out["prompt"] = list(self.prompt)
        if self.truth is not None:
            out["truth"] = list(self.truth)
        return out


def measure_frame(
    frame: Frame, prompt: np.ndarray, *, hand: str = "right", hand_length_mm: float = 185.0,
    setup: CameraSetup = NOMINAL, keep_truth: bool = False,
) -> FrameLabel:  # fmt: skip
    """The vision measurement of one video frame (a still capture's, see
    :func:`handeyed.vision.pipeline.measure`), as a label or a skip with its reason."""
    from handeyed.vision.pipeline import measure

    truth = (tuple(float(x) for x in frame.truth)
             if keep_truth and frame.truth is not None else None)  # fmt: skip
    try:
        result = measure(frame.image, frame.view, hand=hand, prompt=prompt,
                         hand_length_mm=hand_length_mm, setup=setup)  # fmt: skip
    except VisionError as err:
        reason = "no_hand" if "no marker" in str(err) else "vision_error"
        return FrameLabel(frame.t_ns, frame.view, {}, {}, reason, str(err)[:200], truth=truth)
    angles = {k: float(v) for k, v in result.angles.items() if k in JOINT_INDEX}
    confidence = {k: float(result.confidence.get(k, 1.0)) for k in angles}
    unmeasured = {k: str(v) for k, v in result.unmeasured.items()}
    observations = {k: [float(x) for x in v] for k, v in result.observations.items()
                    if k in angles}  # fmt: skip
    if angles:
        # the prompt is what a leaning label was inverted at: kept where there is one
        kept = tuple(float(x) for x in prompt) if observations else None
        return FrameLabel(frame.t_ns, frame.view, angles, confidence, None, "", unmeasured, truth,
                          observations, kept)  # fmt: skip
    found = len(result.markers)
    reason = "no_hand" if found < MIN_MARKERS else "unmeasured"
    return FrameLabel(frame.t_ns, frame.view, {}, {}, reason, f"{found} marker(s) found",
                      unmeasured, truth)  # fmt: skip


@dataclass
class SegmentTake:
    """What playing one segment produced: the ``segment``, when it started (``start_ns``, the
    records' clock), its measured ``frames`` in stamp order, the glove ``records`` over it,
    the camera's counters (``frames`` read, ``behind``: dropped waiting for a worker,
    ``missed``: lost by the camera) and ``keyframes`` (PNG)."""

    segment: Segment
    start_ns: int
    frames: list[FrameLabel]
    records: list[RawRecord]
    camera: dict[str, int]
    keyframes: list[bytes] = field(default_factory=list)

    def skipped(self) -> dict[str, int]:
        """Skipped frames by reason."""
        return dict(Counter(f.skipped for f in self.frames if f.skipped))

    def summary(self) -> dict[str, Any]:
        used = [f for f in self.frames if f.skipped is None]
        per_joint = Counter(j for f in used for j in f.angles)
        return {"segment": self.segment.name, "view": self.segment.view,
                "frames": len(self.frames), "labelled": len(used), "skipped": self.skipped(),
                "camera": dict(self.camera), "records": len(self.records),
                "labels": dict(sorted(per_joint.items()))}  # fmt: skip


def prompt_for(segment: Segment, start_ns: int) -> Callable[[int], np.ndarray]:
    """The vision's prompt for a frame stamped ``t_ns`` of ``segment`` started at ``start_ns``:
    the animation :data:`REACTION_S` earlier."""
    return lambda t_ns: segment.target_at((t_ns - start_ns) / 1e9 - REACTION_S)


def measure_all(frames: Sequence[Frame], prompt: Callable[[int], np.ndarray], *,
                workers: int = WORKERS, **measure: Any) -> list[FrameLabel]:  # fmt: skip
    """:func:`measure_frame` of every frame on ``workers`` threads, in the frames' order (the
    result does not depend on which thread measured what)."""
    if workers <= 1:
        return [measure_frame(f, prompt(f.t_ns), **measure) for f in frames]
    with ThreadPoolExecutor(workers, thread_name_prefix="handeyed-video") as pool:
        return list(pool.map(lambda f: measure_frame(f, prompt(f.t_ns), **measure), frames))


def keyframe_pngs(frames: Sequence[Frame], labels: Sequence[FrameLabel],
                  count: int = KEYFRAMES) -> list[bytes]:  # fmt: skip
    """PNGs of ``count`` evenly spaced usable frames (the images a session keeps)."""
    from handeyed.vision.render import encode_png

    usable = [f for f, lab in zip(frames, labels, strict=True) if lab.skipped is None]
    if not usable:
        return []
    picks = sorted({round(i) for i in np.linspace(0, len(usable) - 1, min(count, len(usable)))})
    return [encode_png(usable[i].image) for i in picks]


class LiveRecorder:
    """Plays a segment against a live camera: a reader thread reads frames from ``camera``
    (for ``view``) until their stamp passes ``end_ns`` and puts them on a bounded queue;
    ``workers`` threads measure them. Blocking: run :meth:`run` on a worker thread (the
    controller does, through ``asyncio.to_thread``); :meth:`stop` ends it early."""

    def __init__(self, camera: CameraSource, *, workers: int = WORKERS,
                 queue_frames: int = QUEUE_FRAMES, **measure: Any) -> None:  # fmt: skip
        self.camera = camera
        self.workers = workers
        self.queue_frames = queue_frames
        self.measure = measure
        self._stop = threading.Event()
        self._newest: tuple[Frame, Callable[[int], np.ndarray]] | None = None
        self._first = threading.Event()

    def stop(self) -> None:
        self._stop.set()

    def latest(self, timeout_s: float = 0.0) -> tuple[Frame, np.ndarray] | None:
        """The newest frame of the segment recording, and the vision's prompt for it (radians):
        a look at what the camera sees that takes no frame from the recording. Before the
        first frame it waits up to ``timeout_s`` for it (blocking), then None."""
        self._first.wait(timeout_s)
        newest = self._newest
        return None if newest is None else (newest[0], newest[1](newest[0].t_ns))

    def run(self, segment: Segment, start_ns: int, end_ns: int, clock_ns: Callable[[], int],
            ) -> tuple[list[FrameLabel], dict[str, int], list[bytes]]:  # fmt: skip
        """Record ``segment`` from ``start_ns`` to ``end_ns`` (ns on ``clock_ns``, the records'
        clock): its labels in stamp order, the counters, keyframe PNGs."""
        from handeyed.calibration.capture import read_view

        waiting: deque[Frame] = deque()
        ready = threading.Condition()
        finished = False
        counters = {"frames": 0, "behind": 0, "camera_errors": 0}
        results: list[tuple[Frame, FrameLabel]] = []
        prompt = prompt_for(segment, start_ns)

        def reader() -> None:
            nonlocal finished
            try:
                while not self._stop.is_set():
                    if clock_ns() > end_ns:
                        break  # any frame read now is stamped after the segment: not read
                    try:
                        frame = read_view(self.camera, segment.view)
                    except VisionError:
                        counters["camera_errors"] += 1
                        if clock_ns() >= end_ns or counters["camera_errors"] > 30:
                            break
                        continue
                    if frame.t_ns < start_ns:
                        continue  # buffered from before the segment
                    if frame.t_ns > end_ns:
                        break
                    counters["frames"] += 1
                    self._newest = (frame, prompt)
                    self._first.set()
                    with ready:
                        if len(waiting) >= self.queue_frames:
                            waiting.popleft()  # the workers are behind: the oldest goes
                            counters["behind"] += 1
                        waiting.append(frame)
                        ready.notify()
            finally:
                with ready:
                    finished = True
                    ready.notify_all()

        def worker() -> None:
            while True:
                with ready:
                    while not waiting and not finished:
                        ready.wait()
                    if not waiting:
                        return
                    frame = waiting.popleft()
                label = measure_frame(frame, prompt(frame.t_ns), **self.measure)
                with ready:
                    results.append((frame, label))

        threads = [threading.Thread(target=reader, name="handeyed-video-camera", daemon=True)]
        threads += [threading.Thread(target=worker, name=f"handeyed-video-{i}", daemon=True)
                    for i in range(self.workers)]  # fmt: skip
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        results.sort(key=lambda fl: fl[0].t_ns)
        frames = [f for f, _ in results]
        labels = [lab for _, lab in results]
        counters["missed"] = int(getattr(self.camera, "missed", 0))
        return labels, counters, keyframe_pngs(frames, labels)


def store_take(session: Session, take: SegmentTake) -> Any:
    """Write ``take`` durably into ``session`` (returns its directory)."""
    n = len(session.sensors)
    sensors = (np.asarray([r.sensors for r in take.records], float).reshape(-1, n)
               if take.records else np.zeros((0, n)))  # fmt: skip
    return session.add_segment(
        segment={**take.segment.to_json(), "start_ns": int(take.start_ns)},
        t_ns=[r.t_ns for r in take.records], seq=[r.seq for r in take.records],
        sensors=sensors, frames=[f.to_json() for f in take.frames], camera=take.camera,
        keyframes=take.keyframes,
    )  # fmt: skip


def labels_of(frames: Sequence[dict[str, Any]] | Sequence[FrameLabel]) -> FrameLabels:
    """The usable frames' labels as arrays (stored frames' JSON, or :class:`FrameLabel`)."""
    rows = [f.to_json() if isinstance(f, FrameLabel) else f for f in frames]
    rows = [f for f in rows if not f.get("skipped")]
    n = len(JOINT_NAMES)
    t = np.asarray([int(f["t_ns"]) for f in rows], dtype=np.int64)
    angles = np.full((len(rows), n), np.nan)
    conf = np.zeros((len(rows), n))
    truth = np.full((len(rows), n), np.nan)
    observations = no_observations(len(rows))
    prompts = np.full((len(rows), n), np.nan)
    for i, f in enumerate(rows):
        for joint, value in (f.get("angles") or {}).items():
            j = JOINT_INDEX.get(joint)
            if j is not None:
                angles[i, j] = float(value)
                conf[i, j] = float((f.get("confidence") or {}).get(joint, 1.0))
        if f.get("truth") is not None and len(f["truth"]) == n:
            truth[i] = np.asarray(f["truth"], float)
        observations[i] = {str(k): [float(x) for x in v]
                           for k, v in (f.get("observations") or {}).items()}  # fmt: skip
        if f.get("prompt") is not None and len(f["prompt"]) == n:
            prompts[i] = np.asarray(f["prompt"], float)
    return FrameLabels(t, angles, conf, truth, observations, prompts)


def session_track(session: Session) -> tuple[FrameLabels, GloveTrack]:
    """A video session's labels and glove records, all segments together (time order)."""
    segments = session.segments()
    motions: dict[str, int] = {}  # a part played again is its segment's motion
    parts = []
    for s in segments:
        # a segment stored without a name is a motion of its own
        name = str(s.segment.get("name") or "")
        k = motions.setdefault(motion_of(name) if name else f"#{s.index}", len(motions))
        got = labels_of(s.frames)
        parts.append(replace(got, motion=np.full(len(got.t_ns), k, np.int64)))
    labels = FrameLabels.concat(parts)
    if segments:
        t_ns = np.concatenate([s.t_ns for s in segments])
        counts = np.concatenate([s.sensors for s in segments])
    else:
        t_ns, counts = np.zeros(0, np.int64), np.zeros((0, len(session.sensors)))
    order = np.argsort(t_ns, kind="stable")
    return labels, GloveTrack(t_ns[order], counts[order])


def session_latency(session: Session) -> LatencyEstimate | None:
    """The glove–camera latency of a video session, estimated from its data."""
    labels, glove = session_track(session)
    model = str(session.meta["glove"].get("model", "cg2-22"))
    return estimate_latency(labels, glove, session.sensors, model)


def video_rows(session: Session, *, latency_s: float | None = None,
               ) -> tuple[PairedRows, LatencyEstimate | None]:  # fmt: skip
    """The fitter's rows of a video session (each usable frame paired with the counts at its
    exposure) and the latency estimate they were paired with: ``latency_s`` when given (a
    re-don too short to estimate it uses its calibration's), else estimated from the data
    (0 when it cannot be)."""
    labels, glove = session_track(session)
    if latency_s is not None:
        estimate: LatencyEstimate | None = LatencyEstimate(float(latency_s), (), 0.0)
    else:
        model = str(session.meta["glove"].get("model", "cg2-22"))
        estimate = estimate_latency(labels, glove, session.sensors, model)
    latency_ns = round(estimate.latency_s * 1e9) if estimate else 0
    return pair(labels, glove, latency_ns), estimate
