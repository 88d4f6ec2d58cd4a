"""Calibration mode inside the daemon: start → capture … → fit → activate (or cancel).

Driven through the control service (``calibrate/<verb>``; over Zenoh
``control/calibrate/<verb>``) by ``handeyed calibrate`` or any client; a refusal is a
:class:`~handeyed.errors.ControlRefused`. The live stream keeps flowing throughout: the
controller only reads the records its tap on the stream hands it
(:attr:`CalibrationController.sink`), and everything slow (frames, vision, disk, the fit)
runs in worker threads. Each capture is durable in the session directory before it is
acknowledged; a session can be resumed after a crash. The fitted profile is written
atomically into the profile directory and activated through the daemon's normal reload, so
the swap loses no record.
"""

from __future__ import annotations

import asyncio
import datetime as _dt
import logging
import os
import time
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from handeyed.calibration.capture import HoldCheck, Prompter, RecordTap, prompt_and_capture
from handeyed.calibration.guidance import Plan, sensed_joints
from handeyed.calibration.latency import LatencyEstimate
from handeyed.calibration.motion import BUDGET_RANGE_S, Segment, budget_for, default_script
from handeyed.calibration.prompts import Animation, Prompts
from handeyed.calibration.session import Session
from handeyed.calibration.uncertainty import session_uncertainty
from handeyed.calibration.video import LiveRecorder, SegmentTake, store_take
from handeyed.config import valid_profile_name
from handeyed.errors import CalibrationError, ConfigError, ControlRefused, SessionError, VisionError
from handeyed.hand import angles_vector
from handeyed.poses import pose_set, redo_poses
from handeyed.profile.format import Profile, save_profile
from handeyed.profile.store import is_shipped
from handeyed.records import CapturePose, Frame, RawRecord
from handeyed.sinks.base import Sink
from handeyed.vision.intrinsics import NOMINAL, CameraSetup

if TYPE_CHECKING:
    from handeyed.vision.sources import CameraSource

log = logging.getLogger(__name__)

#: Two prompts whose angles differ by less than this everywhere are one hand pose (degrees): the
#: second is not made to wait for the hand to move (the re-don shows one pose in two views).
SAME_POSE_DEG = 10.0
#: Attempts at one pose whose captures the vision could not use, before going on without it.
RETAKES = 3
#: A prompt of the same hand pose in another view gives this long to turn the hand (seconds):
#: turning the forearm moves no glove sensor, so nothing else says the person is ready.
TURN_S = 3.0
#: A video segment keeps the glove records this far before and after it (ns): frames are
#: paired at their exposure, up to a camera latency before their stamp.
MARGIN_NS = 300_000_000
#: The console's camera preview closes the camera after this long without a request (s).
PREVIEW_IDLE_S = 10.0
#: While a segment records, the preview waits this long for its first frame (s).
FIRST_FRAME_S = 2.0


class CalibrationController:
    """One calibration session at a time, for one glove.

    ``profile_dir`` must be writable (the fitted profile goes there); ``sessions_dir`` holds the
    session directories. ``camera()`` opens the camera for a session (the daemon's camera
    source, or the synthetic world's camera); ``prompter`` presents each prompt (the synthetic
    world's simulated user forms it on the emulated hand; ``None``: the client prompts the
    person). ``keep_truth`` stores a synthetic frame's truth with each capture (evaluation).
    ``activate(name)`` is the daemon's reload-by-name; ``current_map(counts)`` maps mean counts
    with the daemon's active profile (radians), to refuse holds far from the prompt.
    ``camera_setup`` is the camera's lens and distance as the vision assumes them;
    ``hand_length_mm`` the hand length a session assumes when its start does not give one.
    ``video_camera()`` opens the camera for a video session (``{"video": true}`` at start; then
    each ``capture`` plays and records the next guided segment, see
    :mod:`handeyed.calibration.video`).
    :attr:`sink` is the controller's tap on the stream (a sink the daemon adds to its outputs).
    """

    def __init__(
        self,
        *,
        profile_dir: Path,
        sessions_dir: Path,
        glove: Any,
        bits: int,
        camera: Callable[[], CameraSource],
        activate: Callable[[str], Awaitable[dict[str, Any]]],
        prompter: Prompter | None = None,
        camera_name: str = "",
        keep_truth: bool = False,
        current_map: Callable[[np.ndarray], np.ndarray] | None = None,
        camera_setup: CameraSetup = NOMINAL,
        hand_length_mm: float = 185.0,
        video_camera: Callable[[], CameraSource] | None = None,
    ) -> None:
        self.profile_dir = profile_dir
        self.sessions_dir = sessions_dir
        self.glove = glove
        self.bits = bits
        self.open_camera = camera
        #: Opens the camera as a video camera for a video session (default: ``camera``; a
        #: device is read as fast as it delivers frames either way).
        self.open_video_camera = video_camera or camera
        self.plan: Plan | None = None  # a video session's guidance
        self._recorder: LiveRecorder | None = None  # the segment being recorded
        self.camera_name = camera_name
        self.activate_profile = activate
        self.prompter = prompter
        self.keep_truth = keep_truth
        self.current_map = current_map
        self.camera_setup = camera_setup
        self._last_counts: np.ndarray | None = None  # the last usable hold's mean counts
        self._last_target: np.ndarray | None = None  # and the angles its prompt asked for
        self._last_view = ""  # and the view it was in
        self._retake: tuple[str, np.ndarray] | None = None  # a pose to retake, its failed hold
        self.tap: RecordTap | None = None
        self.session: Session | None = None
        self.subject = ""
        self.poses: list[CapturePose] = []
        self.state = "idle"
        self._camera: CameraSource | None = None
        self._busy = asyncio.Lock()
        #: The session's hand length (a start request may say; this is the default).
        self.default_hand_length_mm = self.hand_length_mm = hand_length_mm
        self._work: asyncio.Future[Any] | None = None  # the capture under way
        self._stopped: asyncio.Future[Any] | None = None  # the capture cancel() stopped
        self.last_fit: dict[str, Any] | None = None
        self.sink = _SessionTap(self)
        self._preview: CameraSource | None = None  # opened for the console between sessions
        self._preview_used = 0.0  # monotonic s of the last preview frame
        self._preview_closer: asyncio.Task[None] | None = None
        self.prompts = Prompts(glove.hand)  # the prompts clients show, rendered once

    # --- the stream side -----------------------------------------------------------------------

    def on_record(self, record: RawRecord) -> None:
        """Called by the stream for every record (a deque append while a session runs)."""
        if self.tap is not None:
            self.tap.push(record)

    # --- verbs ---------------------------------------------------------------------------------

    def status(self) -> dict[str, Any]:
        done = self.session.captured_poses() if self.session else set()
        upcoming = self._next_pose() if self.session else None
        return {
            "state": self.state,
            "subject": self.subject,
            "session": str(self.session.directory) if self.session else None,
            "captured": sorted(done),
            "total": len(self.poses),
            "next": upcoming.name if upcoming else None,
            "remaining": [p.name for p in self.poses if p.name not in done],
            "last_fit": self.last_fit,
            **self._video_status(),
        }

    def _video_status(self) -> dict[str, Any]:
        if self.plan is None:
            return {"mode": "stills" if self.session else None}
        upcoming = self.plan.next()
        return {
            "mode": "video",
            "next": upcoming.name if upcoming else None,
            "next_segment": upcoming.to_json() if upcoming else None,
            "played": [s.name for s in self.plan.played],
            "remaining": [s.name for s in self.plan.queue],
            "used_s": round(self.plan.used_s, 3),
            "budget_s": self.plan.budget_s,
            "labels": self.plan.labels_json(),
            # once the script is played: each joint's posterior sd then (degrees), what the
            # parts played again were chosen by
            "uncertainty_deg": self.plan.sd_deg,
            "judging_s": round(self.plan.judging_s, 3),
        }

    async def start(self, body: dict[str, Any]) -> dict[str, Any]:
        subject, hand_length = self._opening(body, {"quick", "resume", "video", "segments",
                                                    "budget_s"})  # fmt: skip
        video = body.get("video", False)
        if not isinstance(video, bool):
            raise ControlRefused("'video' must be true or false")
        if video and (body.get("resume") or body.get("quick")):
            raise ControlRefused("a video session is one minute: it has no 'quick' or 'resume'")
        script = _script(body.get("segments"), video=video)
        budget_s = _budget(body.get("budget_s"), script, video=video)
        if not _writable(self.profile_dir):
            raise ControlRefused(
                f"calibration needs a writable calibration.profile_dir (now {self.profile_dir})"
            )

        def session() -> tuple[Session, float]:
            latest = self._latest_session(subject)
            if body.get("resume", False) and latest is not None:
                resumed = Session.open(latest, for_writing=True)
                usable = [c for c in resumed.captures() if c.usable]
                self._last_counts = usable[-1].counts if usable else None
                return resumed, float(resumed.meta.get("hand_length_mm", hand_length))
            directory = self._fresh_directory(subject)
            if video:
                made = self._new_session(directory, subject, [], hand_length,
                                         video={"script": [s.to_json() for s in script]})
                self.plan = Plan(script, budget_s, sensed=sensed_joints(self.glove.model),
                                 judge=lambda: session_uncertainty(made), clock=time.monotonic)
                return made, hand_length
            poses = pose_set(quick=bool(body.get("quick", False)))
            return self._new_session(directory, subject, poses, hand_length), hand_length

        opened = await self._open(subject, session, video=video)
        return {**self.status(), "poses": [p.to_json() for p in opened.poses]}

    def _opening(self, body: dict[str, Any], fields: set[str]) -> tuple[str, float]:
        """The subject and hand length of a request that opens a session (start, redo; its
        own ``fields`` besides those); ControlRefused for a bad one, or while one is open."""
        subject = body.get("subject")
        if not isinstance(subject, str) or not valid_profile_name(subject):
            raise ControlRefused(f"'subject' must be a profile name, got {subject!r}")
        unknown = set(body) - {"subject", "hand_length_mm", *fields}
        if unknown:
            raise ControlRefused(f"unknown field(s): {', '.join(sorted(unknown))}")
        hand_length = _hand_length(body, self.default_hand_length_mm)
        if self.state != "idle":
            raise ControlRefused(f"a session for {self.subject!r} is open; cancel it first")
        return subject, hand_length

    def _latest_session(self, subject: str) -> Path | None:
        """The subject's most recent full session (not a re-don, not another subject's whose
        name starts the same), or None."""
        found = []
        for d in [self.sessions_dir / subject, *self.sessions_dir.glob(f"{subject}-*")]:
            if "-redo-" in d.name or not (d / "session.json").is_file():
                continue
            try:
                meta = Session.open(d).meta
            except SessionError:
                continue  # a damaged session is not resumed
            if meta.get("subject") == subject:
                found.append((str(meta.get("created", "")), d.name, d))
        return max(found)[2] if found else None

    def _fresh_directory(self, subject: str) -> Path:
        """``<sessions>/<subject>``, or a stamped sibling when that is taken."""
        directory = self.sessions_dir / subject
        if not (directory / "session.json").exists():
            return directory
        stamp = _dt.datetime.now(_dt.UTC).strftime("%Y%m%dT%H%M%S%f")
        return self.sessions_dir / f"{subject}-{stamp}"

    def _new_session(self, directory: Path, subject: str, poses: list[CapturePose],
                     hand_length_mm: float, video: dict[str, Any] | None = None,
                     ) -> Session:  # fmt: skip
        directory.parent.mkdir(parents=True, exist_ok=True)
        return Session.create(
            directory,
            subject=subject,
            glove={"model": self.glove.model, "sensors": list(self.glove.sensors),
                   "hand": self.glove.hand, "bits": self.bits},
            camera={"source": self.camera_name, "distance_mm": self.camera_setup.distance_mm,
                    "intrinsics": (self.camera_setup.intrinsics.to_json()
                                   if self.camera_setup.intrinsics else None)},
            poses=poses, hand_length_mm=hand_length_mm, video=video,
        )  # fmt: skip

    async def _open(self, subject: str, make: Callable[[], tuple[Session, float]], *,
                    video: bool = False) -> Session:  # fmt: skip
        """Open the camera, then the session ``make`` returns with its hand length (mm), and
        make it the open one with a record tap. The camera comes first, so a camera that
        will not open leaves no session behind; one that did is closed if ``make`` fails."""
        camera = await self._open_camera(video=video)
        self._forget_last()
        try:
            session, hand_length_mm = make()
        except BaseException:
            self.plan = None
            await asyncio.to_thread(camera.close)
            raise
        self._camera, self.hand_length_mm = camera, hand_length_mm
        self.session, self.subject, self.poses = session, subject, session.poses
        self.tap = RecordTap()
        self.state = "capturing"
        log.info("calibration session for %s in %s (%d poses)", subject, session.directory,
                 len(session.poses))  # fmt: skip
        return session

    async def _open_camera(self, *, video: bool = False) -> CameraSource:
        """The session's camera, opened off the loop (a device takes seconds to open and set
        its mode; the stream must not wait for it); the console's preview camera, if open
        (a still session's: a video session opens its video camera)."""
        from handeyed.vision import require_vision

        if self._preview is not None and (not video or self.open_video_camera is self.open_camera):
            camera, self._preview = self._preview, None
            return camera
        try:
            require_vision()
            return await asyncio.to_thread(self.open_video_camera if video else self.open_camera)
        except (VisionError, ConfigError) as err:
            raise ControlRefused(str(err)) from None

    def _hold_check(self, pose: CapturePose, manual: bool) -> HoldCheck:
        """What the hold for ``pose`` must be besides still.

        Someone still holding the last pose is not in the next one: the hand must move away
        from it first. A retake waits for the hand to leave the failed hold and come back (time
        to fix what the camera could not see). A prompt of the same hand pose in another view
        needs no movement, but gives the person :data:`TURN_S` to turn the hand. With
        ``manual`` (the person pressed a key when ready) only stillness counts.
        """
        if manual:
            return HoldCheck()
        target = angles_vector(pose.target)
        if self._retake is not None and self._retake[0] == pose.name:
            return HoldCheck(moved_from=self._retake[1], angles_of=self.current_map)
        same_pose = self._last_target is not None and bool(
            np.degrees(np.abs(target - self._last_target).max()) < SAME_POSE_DEG
        )
        if same_pose:
            turn = TURN_S if pose.view != self._last_view else 0.0
            return HoldCheck(angles_of=self.current_map, not_before_s=turn)
        return HoldCheck(moved_from=self._last_counts, from_prompt=True,
                         angles_of=self.current_map)  # fmt: skip

    def _forget_last(self) -> None:
        """A new session: no previous capture to move away from."""
        self._last_counts = self._last_target = None
        self._last_view, self._retake = "", None

    def _next_pose(self) -> CapturePose | None:
        done = self.session.captured_poses() if self.session else set()
        return next((p for p in self.poses if p.name not in done), None)

    async def capture(self, body: dict[str, Any]) -> dict[str, Any]:
        if self.state != "capturing" or self.session is None or self.tap is None:
            raise ControlRefused("no calibration session: start one first")
        if self.plan is not None:
            return await self._record_segment(body)
        unknown = set(body) - {"pose", "timeout_s", "manual"}
        if unknown:
            raise ControlRefused(f"unknown field(s): {', '.join(sorted(unknown))}")
        manual = body.get("manual", False)
        if not isinstance(manual, bool):
            raise ControlRefused("'manual' must be true or false")
        name = body.get("pose")
        timeout_s = _timeout_s(body)
        if name is None:
            pose = self._next_pose()
            if pose is None:
                raise ControlRefused("every pose is captured: fit now")
        else:
            pose = next((p for p in self.poses if p.name == name), None)
            if pose is None:
                raise ControlRefused(f"unknown pose {name!r}")
        if self._busy.locked():
            raise ControlRefused("a capture or fit is already running")
        # Someone still holding the last pose is not the next one: the hand must move first
        # (unless the prompt is the same hand pose, only in another view). With "manual" (the
        # person pressed a key when ready) only stillness counts.
        check = self._hold_check(pose, manual)
        async with self._busy:
            # The capture runs as its own task, so that cancel() can stop it and this request
            # still gets an answer.
            work = asyncio.ensure_future(prompt_and_capture(
                pose, prompter=self.prompter, tap=self.tap, camera=self._camera,
                session=self.session,
                hand=self.glove.hand, bits=self.bits, timeout_s=float(timeout_s),
                keep_truth=self.keep_truth, check=check, setup=self.camera_setup,
                hand_length_mm=self.hand_length_mm,
            ))  # fmt: skip
            self._work = work
            try:
                outcome = await work
            except asyncio.CancelledError:
                if work.cancelled() and self._stopped is work:
                    raise ControlRefused("the session was cancelled during this capture") from None
                work.cancel()  # this request was cancelled (the daemon stops): so is the capture
                raise
            except CalibrationError as err:
                raise ControlRefused(str(err)) from err
            finally:
                self._work = None
        if outcome.retake is None:
            self._last_counts = outcome.counts
            self._last_target = angles_vector(pose.target)
            self._last_view, self._retake = pose.view, None
            log.info("captured %s (%s): %d joints measured", pose.name, pose.view,
                     len(outcome.measured))  # fmt: skip
        else:
            self._retake = (pose.name, outcome.counts) if outcome.counts is not None else None
            log.info("capture of %s kept but to be retaken: %s", pose.name, outcome.retake)
        return {**outcome.as_json(), "progress": self.status()}

    async def _record_segment(self, body: dict[str, Any]) -> dict[str, Any]:
        """A video session's capture: play the next guided segment (the prompter mirrors it, or
        the client shows its animation from the reply's ``next_segment``), record every frame
        and the glove over it, store it, and let the guidance say what comes next."""
        assert self.plan is not None and self.session is not None and self.tap is not None
        unknown = set(body) - {"timeout_s", "manual"}
        if unknown:
            raise ControlRefused(f"unknown field(s): {', '.join(sorted(unknown))}")
        segment = self.plan.next()
        if segment is None:
            raise ControlRefused("every segment is recorded: fit now")
        if self._busy.locked():
            raise ControlRefused("a capture or fit is already running")
        camera, session, tap = self._camera, self.session, self.tap
        assert camera is not None
        async with self._busy:
            recorder = LiveRecorder(camera, hand=self.glove.hand,
                                    hand_length_mm=self.hand_length_mm, setup=self.camera_setup,
                                    keep_truth=self.keep_truth)  # fmt: skip
            self._recorder = recorder
            began = time.monotonic()
            perform = getattr(self.prompter, "perform", None)
            if perform is not None:
                await perform(segment)
            start_ns = time.time_ns()
            end_ns = start_ns + round(segment.duration_s * 1e9)
            work = asyncio.ensure_future(asyncio.to_thread(
                recorder.run, segment, start_ns, end_ns, time.time_ns))  # fmt: skip
            self._work = work
            try:
                labels, counters, keys = await work
            except asyncio.CancelledError:
                recorder.stop()
                if self._stopped is work:
                    raise ControlRefused("the session was cancelled during this segment") from None
                raise
            finally:
                self._work = None
                self._recorder = None
            # the records around the segment: a frame's exposure is up to a latency earlier
            records = [r for r in tap.since(start_ns - MARGIN_NS) if r.t_ns <= end_ns + MARGIN_NS]
            take = SegmentTake(segment, start_ns, labels, records, counters, keys)
            await asyncio.to_thread(store_take, session, take)
            # after the script, the guidance fits the session so far: off the event loop
            again = await asyncio.to_thread(self.plan.after, segment, labels,
                                            time.monotonic() - began)  # fmt: skip
        summary = take.summary()
        log.info("recorded %s (%s): %d of %d frames labelled", segment.name, segment.view,
                 summary["labelled"], summary["frames"])  # fmt: skip
        return {**summary, "again": again.to_json() if again else None,
                "why": again.why if again else None, "progress": self.status()}  # fmt: skip

    async def fit(self, body: dict[str, Any]) -> dict[str, Any]:
        from handeyed.calibration.refit import fit_session, write_profile
        from handeyed.calibration.report import format_report, plot_report

        if self.session is None:
            raise ControlRefused("no calibration session: start one first")
        if self._busy.locked():
            raise ControlRefused("a capture or fit is already running")
        unknown = set(body) - {"plot"}
        if unknown:
            raise ControlRefused(f"unknown field(s): {', '.join(sorted(unknown))}")
        session, subject = self.session, self.subject
        async with self._busy:
            self.state = "fitting"
            try:
                stamp = _dt.datetime.now(_dt.UTC).strftime("%Y%m%dT%H%M%SZ")
                fit = await asyncio.to_thread(fit_session, session, profile_id=f"{subject}-{stamp}")
                path = await asyncio.to_thread(
                    write_profile, fit, self.profile_dir / f"{subject}.json"
                )
                plot = None
                if body.get("plot", True):
                    plot = session.directory / "fit.png"
                    await asyncio.to_thread(plot_report, fit.result, fit.data, plot)
                report = format_report(fit.result, fit.profile)
                (session.directory / "fit-report.txt").write_text(report + "\n")
            except CalibrationError as err:
                raise ControlRefused(f"fit failed: {err}") from err
            finally:
                if self.session is session:  # not cancelled meanwhile
                    self.state = "capturing"
        self.last_fit = {"profile": subject, "id": fit.profile.id, "path": str(path),
                         "plot": str(plot) if plot else None}  # fmt: skip
        # a joint too thinly labelled to cross-validate has a NaN CV error (null in the reply)
        joints = {j: {"model": m, "cv_rmse_deg": fit.result.fit_of(j).cv_rmse_deg}
                  for j, m in fit.result.chosen.items()}  # fmt: skip
        video: dict[str, Any] = {}
        if session.is_video:  # the latency the fit paired the frames at
            video = {"latency": fit.latency.to_json() if fit.latency else None,
                     "labels": self.plan.labels_json() if self.plan else {}}  # fmt: skip
        return {**self.last_fit, "report": report, "joints": joints, **video}

    async def activate(self, body: dict[str, Any]) -> dict[str, Any]:
        if not self.last_fit:
            raise ControlRefused("nothing fitted yet: fit first")
        if body:
            raise ControlRefused("activate takes no fields")
        result = await self.activate_profile(self.last_fit["profile"])
        if not result.get("ok"):
            raise ControlRefused(str(result.get("error")))
        return result

    async def redo(self, body: dict[str, Any]) -> dict[str, Any]:
        """Quick re-don (the glove was taken off and put on again): film the re-don's guided
        segments (:func:`~handeyed.calibration.guidance.redo_plan`, each played as a video
        session's capture), or with ``{"stills": true}`` capture the two re-don poses; shift
        only the offsets of ``subject``'s profile to what the camera measured (see
        :mod:`handeyed.calibration.redo`), save it atomically and activate it. The session is
        kept as ``<sessions>/<subject>-redo-<stamp>``. ControlRefused for a bad request, a
        subject without a profile, or a re-don that measured nothing."""
        subject, hand_length = self._opening(body, {"stills", "timeout_s"})
        stills = body.get("stills", False)
        if not isinstance(stills, bool):
            raise ControlRefused("'stills' must be true or false")
        if "timeout_s" in body and not stills:
            raise ControlRefused("'timeout_s' is the hold timeout of a still re-don: a video "
                                 'one takes it only with "stills": true')  # fmt: skip
        timeout_s = _timeout_s(body)
        path = self.profile_dir / f"{subject}.json"
        try:
            profile = Profile.load(path)  # on the loop: no other request may open a session
        except CalibrationError as err:
            raise ControlRefused(f"no profile to re-don for {subject!r}: {err}") from err
        stamp = _dt.datetime.now(_dt.UTC).strftime("%Y%m%dT%H%M%S")
        directory = self.sessions_dir / f"{subject}-redo-{stamp}"
        new_id = f"{subject}-redo-{stamp}"
        try:
            if stills:
                new, reply = await self._redo_stills(subject, hand_length, directory, profile,
                                                     new_id, timeout_s)  # fmt: skip
            else:
                new, reply = await self._redo_video(subject, hand_length, directory, profile,
                                                    new_id)  # fmt: skip
            await asyncio.to_thread(save_profile, new, path)
            self.last_fit = {"profile": subject, "id": new.id, "path": str(path), "plot": None}
        except (CalibrationError, SessionError) as err:  # SessionError: the directory is taken
            raise ControlRefused(f"re-don failed: {err}") from err
        finally:
            await self.cancel({})
        activated = await self.activate_profile(subject)
        if not activated.get("ok"):
            raise ControlRefused(str(activated.get("error")))
        return {"ok": True, "id": new.id, "path": str(path), "session": str(directory), **reply,
                "active": activated.get("active")}  # fmt: skip

    async def _redo_stills(self, subject: str, hand_length: float, directory: Path,
                           profile: Profile, new_id: str, timeout_s: float,
                           ) -> tuple[Profile, dict[str, Any]]:  # fmt: skip
        """The still re-don: each re-don pose until a usable capture (at most :data:`RETAKES`
        attempts), then the offsets refitted on the captures."""
        from handeyed.calibration.redo import refit_offsets

        session = await self._open(subject, lambda: (
            self._new_session(directory, subject, redo_poses(), hand_length), hand_length,
        ))  # fmt: skip
        for pose in session.poses:
            for _ in range(RETAKES):
                taken = await self.capture({"pose": pose.name, "timeout_s": timeout_s})
                if taken["retake"] is None:
                    break
        new, shifts = await asyncio.to_thread(refit_offsets, profile, session.captures(),
                                              session.sensors, new_id=new_id)  # fmt: skip
        return new, {"mode": "stills", "shifts_deg": shifts}

    async def _redo_video(
        self, subject: str, hand_length: float, directory: Path, profile: Profile, new_id: str
    ) -> tuple[Profile, dict[str, Any]]:
        """The video re-don: every segment of the re-don's plan played and recorded as a video
        session's are, then the offsets refitted on every usable frame, paired at the camera
        latency of the subject's last video calibration (else estimated from the re-don)."""
        from handeyed.calibration.guidance import redo_plan
        from handeyed.calibration.redo import refit_offsets_video

        plan = redo_plan(self.glove.model)

        def make() -> tuple[Session, float]:
            made = self._new_session(directory, subject, [], hand_length,
                                     video={"script": [s.to_json() for s in plan.script],
                                            "redo_of": profile.id})  # fmt: skip
            self.plan = plan
            return made, hand_length

        session = await self._open(subject, make, video=True)
        segments = []
        while plan.next() is not None:
            if self.session is not session:
                raise ControlRefused("the re-don was cancelled")
            taken = await self._record_segment({})
            segments.append({**{k: v for k, v in taken.items() if k != "progress"},
                             "elapsed_s": round(plan.elapsed[-1], 3)})  # fmt: skip
        latency = await asyncio.to_thread(self._calibration_latency, subject)
        redo = await asyncio.to_thread(refit_offsets_video, profile, session, new_id=new_id,
                                       latency=latency)  # fmt: skip
        paired = None
        if redo.latency is not None:
            paired = {**redo.latency.to_json(), "from": "calibration" if latency else "re-don"}
        # the user's time as the guidance counts it (each segment from its prompt until it is
        # stored: wall time, longer on a starved machine), and the guided motion in it
        motion_s = sum(s.duration_s for s in plan.played)
        return redo.profile, {
            "mode": "video", "shifts_deg": redo.shifts_deg, "user_time_s": round(plan.used_s, 3),
            "motion_s": round(motion_s, 3), "budget_s": plan.budget_s,
            "labels": plan.labels_json(), "frames": redo.rows, "latency": paired,
            "segments": segments,
        }  # fmt: skip

    def _calibration_latency(self, subject: str) -> LatencyEstimate | None:
        """The camera latency estimated from ``subject``'s last full session, if it was a video
        session with enough motion to tell (blocking: reads the session)."""
        from handeyed.calibration.video import session_latency

        latest = self._latest_session(subject)
        if latest is None:
            return None
        try:
            session = Session.open(latest)
            return session_latency(session) if session.is_video else None
        except SessionError as err:
            log.warning("re-don of %s: the last session %s is not readable (%s); the latency is "
                        "estimated from the re-don", subject, latest, err)  # fmt: skip
            return None

    # --- what the console shows ----------------------------------------------------------------

    def pose_named(self, name: str) -> CapturePose | None:
        """The pose ``name`` of the open session, else of the full calibration pose set."""
        poses = self.poses or pose_set()
        return next((p for p in poses if p.name == name), None)

    async def prompt_png(self, name: str) -> bytes:
        """The prompt of pose ``name`` as the renderer draws it (PNG); ControlRefused for a
        pose that is not in the session or the pose set."""
        pose = self.pose_named(name)
        if pose is None:
            raise ControlRefused(f"unknown pose {name!r}")
        return await self.prompts.png(pose)

    def segment_named(self, name: str) -> Segment | None:
        """The segment ``name`` of the open video session (to play or played: a part played
        again is ``NAME#again``, ``NAME#again-2``, …), else of the default guided motion."""
        session = (*self.plan.queue, *reversed(self.plan.played)) if self.plan else ()
        return next((s for s in (*session, *default_script()) if s.name == name), None)

    async def prompt_animation(self, name: str) -> Animation:
        """The animated prompt of segment ``name`` as the renderer draws it (JPEG frames, see
        :mod:`handeyed.calibration.prompts`); ControlRefused for a segment that is not in the
        session or the guided motion."""
        segment = self.segment_named(name)
        if segment is None:
            raise ControlRefused(f"unknown segment {name!r}")
        return await self.prompts.animation(segment)

    async def preview(self) -> tuple[dict[str, Any], bytes]:
        """One camera frame with what the vision found drawn on it (JPEG), and that check
        (markers expected/found/missing, angles) for the pose to hold next (the flat back view
        between sessions). Between sessions the camera is opened for it and closed again after
        :data:`PREVIEW_IDLE_S` without a request; a session takes it over. In a video session
        it is the next segment's view at its first posture; while a segment records, the
        recorder's newest frame at the animation's posture of that moment (the preview never
        takes a frame from the recording)."""
        from handeyed.calibration.capture import read_view
        from handeyed.vision.overlay import check_frame
        from handeyed.vision.render import encode_jpeg

        pose = self._next_pose() if self.session else None
        view, prompt = (pose.view, angles_vector(pose.target)) if pose else ("back", None)
        segment = self.plan.next() if self.plan else None
        if segment is not None:
            view, prompt = segment.view, segment.keyframes[0]
        frame: Frame | None = None
        recorder = self._recorder
        if recorder is not None:  # the camera is the recorder's
            latest = await asyncio.to_thread(recorder.latest, FIRST_FRAME_S)
            if latest is None:
                raise ControlRefused("the segment's first camera frame is not in yet")
            frame, prompt = latest
            view = frame.view
        camera = self._camera
        if camera is None:
            if self._preview is None:
                self._preview = await self._open_camera()
                self._preview_closer = asyncio.ensure_future(self._close_idle_preview())
            camera = self._preview
        self._preview_used = time.monotonic()
        try:
            shot: Frame = (frame if frame is not None
                           else await asyncio.to_thread(read_view, camera, view))  # fmt: skip
            report, image = await asyncio.to_thread(
                check_frame, shot.image, view, prompt=prompt, hand=self.glove.hand,
                hand_length_mm=self.hand_length_mm, setup=self.camera_setup,
            )  # fmt: skip
        except VisionError as err:
            raise ControlRefused(f"the camera failed: {err}") from None
        report["pose"] = pose.name if pose else None
        report["segment"] = segment.name if segment else None
        return report, await asyncio.to_thread(encode_jpeg, image)

    async def _close_idle_preview(self) -> None:
        while self._preview is not None:
            idle_s = time.monotonic() - self._preview_used
            if idle_s >= PREVIEW_IDLE_S:
                camera, self._preview = self._preview, None
                await asyncio.to_thread(camera.close)
                return
            await asyncio.sleep(PREVIEW_IDLE_S - idle_s)

    async def close(self) -> None:
        """The daemon stops: end the session and release the camera."""
        await self.cancel({})
        closer, self._preview_closer = self._preview_closer, None
        if closer is not None:
            closer.cancel()
        camera, self._preview = self._preview, None
        if camera is not None:
            await asyncio.to_thread(camera.close)

    async def cancel(self, body: dict[str, Any]) -> dict[str, Any]:
        """End the session (its captures stay on disk; start with resume to go on). A capture
        under way is stopped first (its request is answered that it was cancelled), so a new
        session can start at once; what cannot be stopped half way (storing a segment, the
        guidance's fit of the session, a fit) is waited for (a second or so)."""
        was = self.status()
        work = self._work
        if self._recorder is not None:
            self._recorder.stop()
        if work is not None and not work.done():
            self._stopped = work
            work.cancel()
            await asyncio.wait([work])
        if self._busy.locked():
            async with self._busy:  # the capture or fit request has let go of the session
                pass
        if self.prompter is not None:
            self.prompter.release()
        camera, self._camera = self._camera, None
        self.session, self.tap = None, None
        if camera is not None:
            # Off the loop: closing waits for a read still under way on its worker thread.
            await asyncio.to_thread(camera.close)
        self.poses, self.subject, self.state = [], "", "idle"
        self.plan = None
        return {"ok": True, "ended": was}


def _timeout_s(body: dict[str, Any]) -> float:
    """``timeout_s`` of a still capture (seconds to wait for a hold; default 15)."""
    value = body.get("timeout_s", 15.0)
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0 < value <= 120:
        raise ControlRefused("'timeout_s' must be a number of seconds in (0, 120]")
    return float(value)


def _script(segments: Any, *, video: bool) -> tuple[Segment, ...]:
    """The guided motion of a start request: the default script, or its first ``segments``
    (a short session, as ``handeyed evaluate --segments``)."""
    script = default_script()
    if segments is None:
        return script
    if not video:
        raise ControlRefused("'segments' is for a video session ('video': true)")
    whole = isinstance(segments, int) and not isinstance(segments, bool)
    if not whole or not 1 <= segments <= len(script):
        raise ControlRefused(f"'segments' must be 1..{len(script)} (the first N of the guided "
                             f"motion), got {segments!r}")  # fmt: skip
    return script[:segments]


def _budget(value: Any, script: tuple[Segment, ...], *, video: bool) -> float:
    """The user's time budget of a start request's video session: ``budget_s``, or the
    script's default (:func:`~handeyed.calibration.motion.budget_for`). Less than the script's
    motion plays it all and nothing again; more leaves more for the parts played again."""
    if value is None:
        return budget_for(script)
    if not video:
        raise ControlRefused("'budget_s' is for a video session ('video': true)")
    lo, hi = BUDGET_RANGE_S
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not lo <= value <= hi:
        raise ControlRefused(f"'budget_s' must be a number of seconds in [{lo:g}, {hi:g}], "
                             f"got {value!r}")  # fmt: skip
    return float(value)


def _hand_length(body: dict[str, Any], default: float) -> float:
    """``hand_length_mm`` of a start request (wrist crease to middle fingertip)."""
    value = body.get("hand_length_mm", default)
    if isinstance(value, bool) or not isinstance(value, int | float) or not 120 <= value <= 260:
        raise ControlRefused(f"'hand_length_mm' must be 120..260 mm, got {value!r}")
    return float(value)


def _writable(directory: Path) -> bool:
    try:
        if is_shipped(directory):
            return False
        directory.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return os.access(directory, os.W_OK)


class _SessionTap(Sink):
    """The controller's tap on the stream: every raw record, while a session runs."""

    blocking = False

    def __init__(self, controller: CalibrationController) -> None:
        super().__init__("calibration")
        self.controller = controller

    def on_raw(self, record: RawRecord) -> None:
        self.controller.on_record(record)

    def status(self) -> dict[str, Any]:
        return {"session": self.controller.state}
