"""The capture loop for people: the hand must move away from the last pose before a hold
counts, the frame must be from inside the hold, a capture the camera could not measure is
retaken, a timed-out session can be followed by a new one, --resume takes the latest session.

A real emulated glove on a pty, the real driver, the synthetic camera; the simulated user
behaves like a person (lingers, overshoots, drifts). Only the stale camera is a fake: a webcam
buffer cannot exist here.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from handeyed.calibration.controller import CalibrationController
from handeyed.calibration.session import Session
from handeyed.errors import ControlRefused
from handeyed.glove import GloveDriver
from handeyed.hand import JOINT_NAMES
from handeyed.poses import pose_set
from handeyed.profile import Mapper, load_generic_profile
from handeyed.synthetic.world import SyntheticWorld
from handeyed.vision.sources import CameraSource

pytestmark = pytest.mark.slow
pytest.importorskip("cv2")


@contextlib.asynccontextmanager
async def calibrating(tmp_path: Path, *, camera: Any = None,
                      **user: Any) -> AsyncIterator[tuple[CalibrationController, SyntheticWorld]]:  # fmt: skip
    """A controller fed by a real driver on a synthetic world's pty glove."""
    world = SyntheticWorld(seed=4).start()
    driver = GloveDriver(world.port(), model="cg2-22")
    await driver.start()
    mapper = Mapper.from_profile(load_generic_profile("cg2-22"), driver.info.sensors)

    async def activate(name: str) -> dict:
        return {"ok": True}

    controller = CalibrationController(
        profile_dir=tmp_path, sessions_dir=tmp_path / "sessions", glove=driver.info, bits=8,
        camera=camera or world.camera, activate=activate,
        prompter=world.user(np.random.default_rng(1), **user), keep_truth=True,
        current_map=mapper.map,
    )  # fmt: skip

    async def feed() -> None:
        async for record in driver.records():
            controller.sink.on_raw(record)

    feeder = asyncio.create_task(feed())
    try:
        yield controller, world
    finally:
        await controller.cancel({})
        feeder.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await feeder
        await driver.close()
        world.close()


def nearest(truth: dict[str, float], poses: list) -> str:
    """Which prompt the captured hand was really in."""
    a = np.array([truth[j] for j in JOINT_NAMES])
    return min(poses, key=lambda p: np.abs(a - np.array([p.target.get(j, 0.0) for j in JOINT_NAMES])).max()).name


FIRST, SECOND = "flex-0-0-radial", "flex-60-70-radial"  # a flat hand, then a deep curl
#: A bend close enough to the flat hand that holding the flat hand passes for it by the map
#: (RMS within MATCH_DEG): only the movement check tells them apart.
NEAR = "flex-30-40-radial"


def prompts(second: str = SECOND) -> list:
    by_name = {p.name: p for p in pose_set()}
    return [by_name[FIRST], by_name[second]]


@pytest.mark.parametrize("second", [SECOND, NEAR])
async def test_a_lingering_user_is_not_captured_in_the_previous_pose(tmp_path, second):
    async with calibrating(tmp_path) as (ctl, _):
        await ctl.start({"subject": "lin", "quick": True})
        ctl.poses = prompts(second)
        await ctl.capture({"pose": FIRST, "timeout_s": 20})
        ctl.prompter.linger_s = 1.5  # still holding the flat hand when the bend is prompted
        await ctl.capture({"pose": second, "timeout_s": 20})
        caps = ctl.session.captures()
    # The capture waited for the hand to leave the flat pose and took the bend.
    assert [nearest(c.truth, prompts(second)) for c in caps] == [FIRST, second]
    assert caps[1].t_ns[0] - caps[0].t_ns[-1] > 1.5e9


async def test_without_the_movement_check_the_previous_pose_would_have_been_taken(tmp_path):
    """The same lingering user with the manual capture (no movement check, as before the fix):
    the flat hand is captured as the curl. This is the defect the check removes."""
    async with calibrating(tmp_path) as (ctl, _):
        await ctl.start({"subject": "lin", "quick": True})
        ctl.poses = prompts()
        await ctl.capture({"pose": FIRST, "timeout_s": 20})
        ctl.prompter.linger_s = 1.5
        await ctl.capture({"pose": SECOND, "timeout_s": 20, "manual": True})
        caps = ctl.session.captures()
    assert [nearest(c.truth, prompts()) for c in caps] == [FIRST, FIRST]


async def test_an_overshooting_drifting_user_is_captured_once_settled(tmp_path):
    async with calibrating(tmp_path, overshoot_deg=12.0, drift_deg_s=1.0) as (ctl, _):
        await ctl.start({"subject": "ovr", "quick": True})
        ctl.poses = prompts()
        for name in (FIRST, SECOND):
            out = await ctl.capture({"pose": name, "timeout_s": 20})
            assert out["retake"] is None
        caps = ctl.session.captures()
    assert [nearest(c.truth, prompts()) for c in caps] == [FIRST, SECOND]


class Wrapped(CameraSource):
    """A camera in front of the synthetic one; the view the capture sets reaches it."""

    def __init__(self, inner: CameraSource) -> None:
        self.inner = inner

    @property  # type: ignore[override]
    def view(self) -> str:
        return self.inner.view

    @view.setter
    def view(self, value: str) -> None:
        self.inner.view = value


class Stale(Wrapped):
    """A camera whose driver buffer hands out frames from before the hold (t_ns in the past)."""

    def __init__(self, inner: CameraSource, stale_frames: int) -> None:
        super().__init__(inner)
        self.left = stale_frames

    def read(self) -> Any:
        frame = self.inner.read()
        if self.left != 0:
            self.left -= 1
            return dataclasses.replace(frame, t_ns=frame.t_ns - 5_000_000_000)
        return frame


async def test_frames_from_before_the_hold_are_read_past_or_refused(tmp_path):
    made: list[Stale] = []

    def buffered(world_camera):
        def open_it() -> CameraSource:
            made.append(Stale(world_camera(), stale_frames=3))
            return made[-1]
        return open_it

    async with calibrating(tmp_path) as (ctl, world):
        ctl.open_camera = buffered(world.camera)
        await ctl.start({"subject": "buf", "quick": True})
        ctl.poses = prompts()
        out = await ctl.capture({"pose": FIRST, "timeout_s": 20})
        cap = ctl.session.captures()[-1]
        assert cap.frame_t_ns >= cap.t_ns[0] and made[-1].left == 0 and out["retake"] is None
        await ctl.cancel({})
        made[-1].left = -1  # a frozen camera: every frame is old
        await ctl.start({"subject": "buf"})
        ctl.poses = prompts()
        made[-1].left = -1
        with pytest.raises(ControlRefused, match="older than the hold"):
            await ctl.capture({"pose": FIRST, "timeout_s": 3})


class Blank(Wrapped):
    """A camera that sees no hand (lens cap on)."""

    def read(self) -> Any:
        frame = self.inner.read()
        return dataclasses.replace(frame, image=np.full_like(frame.image, 40))


async def test_a_capture_the_camera_could_not_measure_is_kept_and_retaken(tmp_path):
    async with calibrating(tmp_path) as (ctl, world):
        ctl.open_camera = lambda: Blank(world.camera())
        await ctl.start({"subject": "cap", "quick": True})
        out = await ctl.capture({"timeout_s": 20})
        assert out["retake"] and "no marker found" in out["retake"]
        assert out["progress"]["captured"] == []  # not counted
        assert len(ctl.session.captures()) == 1 and not ctl.session.captures()[0].usable
        assert out["progress"]["next"] == out["pose"]  # the same pose is asked again


async def test_a_timed_out_capture_leaves_the_daemon_ready_for_a_new_session(tmp_path):
    async with calibrating(tmp_path) as (ctl, _):
        await ctl.start({"subject": "tim", "quick": True})
        ctl.poses = prompts()
        await ctl.capture({"pose": FIRST, "timeout_s": 20})
        ctl.prompter.linger_s = 60.0  # never moves on
        with pytest.raises(ControlRefused, match="did not move away from the last pose"):
            await ctl.capture({"pose": SECOND, "timeout_s": 1.0})
        assert (await ctl.cancel({}))["ok"]
        again = await ctl.start({"subject": "other", "quick": True})
        assert again["state"] == "capturing" and again["subject"] == "other"


async def test_resume_takes_the_latest_session(tmp_path):
    async with calibrating(tmp_path) as (ctl, _):
        first = await ctl.start({"subject": "res", "quick": True})
        await ctl.cancel({})
        second = await ctl.start({"subject": "res", "quick": True})  # a new one, not a resume
        await ctl.capture({"timeout_s": 20})
        await ctl.cancel({})
        resumed = await ctl.start({"subject": "res", "quick": True, "resume": True})
    assert first["session"] != second["session"] == resumed["session"]
    assert len(resumed["captured"]) == 1
    assert Session.open(resumed["session"]).captured_poses() == set(resumed["captured"])


def test_only_a_frame_that_saw_hardly_a_marker_is_retaken():
    from handeyed.calibration.capture import _retake_reason

    marker = {"colour": "red", "point": "index_mcp", "x_px": 1.0, "y_px": 1.0}
    assert _retake_reason({"angles": {"index_mcp": 0.1}}, None) is None
    assert _retake_reason({"angles": {}, "markers": [marker] * 8}, None) is None  # a deep curl
    assert "found 2 marker(s)" in _retake_reason({"angles": {}, "markers": [marker] * 2}, None)
    assert "measured nothing: blurred" in _retake_reason({}, "blurred")


async def test_the_redo_waits_for_a_lingering_user_to_leave_the_pose_they_were_in(tmp_path):
    """--redo had the flaw too: someone still holding a bend when the re-don's flat hand is
    prompted is not captured as the flat hand (the bend is near enough to pass the map's
    check: the movement from the prompt is what waits)."""
    import shutil

    from handeyed.profile.store import shipped_generic_path

    shutil.copy(shipped_generic_path("cg2-22"), tmp_path / "red.json")
    by_name = {p.name: p for p in pose_set()}
    async with calibrating(tmp_path) as (ctl, _):
        ctl.prompter.follow(by_name[NEAR])  # holding a bend
        await asyncio.sleep(1.0)
        ctl.prompter.linger_s = 1.5  # and still holding it when the re-don starts
        await ctl.redo({"subject": "red", "stills": True, "timeout_s": 20})
        directory = max((tmp_path / "sessions").glob("red-redo-*"))
        caps = Session.open(directory).captures()
    flat = np.zeros(len(JOINT_NAMES))
    for cap in caps:
        held = np.array([cap.truth[j] for j in JOINT_NAMES])
        assert np.degrees(np.abs(held - flat)).max() < 20, cap.pose  # the flat hand, not the bend


async def test_cancel_stops_a_capture_under_way_and_a_new_session_starts_at_once(tmp_path):
    async with calibrating(tmp_path) as (ctl, _):
        await ctl.start({"subject": "can", "quick": True})
        ctl.poses = prompts()
        await ctl.capture({"pose": FIRST, "timeout_s": 20})
        ctl.prompter.linger_s = 60.0  # never moves on: this capture would wait its 20 s
        waiting = asyncio.ensure_future(ctl.capture({"pose": SECOND, "timeout_s": 20}))
        await asyncio.sleep(0.3)
        assert not waiting.done()
        await ctl.cancel({})
        with pytest.raises(ControlRefused, match="cancelled during this capture"):
            await asyncio.wait_for(waiting, 2.0)  # answered now, not after 20 s
        ctl.prompter.linger_s = 0.0
        again = await ctl.start({"subject": "can", "quick": True})
        ctl.poses = prompts()
        out = await ctl.capture({"pose": FIRST, "timeout_s": 20})  # the lock is free
        assert again["session"] != str(tmp_path / "sessions" / "can") and out["retake"] is None


async def test_a_retake_waits_for_the_hand_to_leave_the_failed_hold_and_come_back(tmp_path):
    """Without this the retakes fire at once, all in the same failed framing: the person must
    have time to fix what the camera could not see."""
    async with calibrating(tmp_path) as (ctl, world):
        ctl.open_camera = lambda: Blank(world.camera())
        await ctl.start({"subject": "ret", "quick": True})
        ctl.poses = prompts()
        first = await ctl.capture({"pose": FIRST, "timeout_s": 20})
        assert first["retake"]
        ctl.prompter.linger_s = 60.0  # stays as it is
        with pytest.raises(ControlRefused, match="did not move away"):
            await ctl.capture({"pose": FIRST, "timeout_s": 1.5})
        ctl.prompter.linger_s = 0.0
        ctl.prompter.follow(prompts()[1])  # out of the pose …
        await asyncio.sleep(1.0)
        again = await ctl.capture({"pose": FIRST, "timeout_s": 20})  # … and back into it
        assert again["retake"] and len(ctl.session.captures()) == 2


async def test_the_same_pose_in_another_view_gives_time_to_turn_the_hand(tmp_path):
    from handeyed.calibration.controller import TURN_S

    by_name = {p.name: p for p in pose_set()}
    two_views = [by_name["flex-0-0-radial"], by_name["flex-0-0-ulnar"]]
    async with calibrating(tmp_path) as (ctl, _):
        await ctl.start({"subject": "turn", "quick": True})
        ctl.poses = two_views
        await ctl.capture({"pose": two_views[0].name, "timeout_s": 20})
        asked = __import__("time").time_ns()
        await ctl.capture({"pose": two_views[1].name, "timeout_s": 20})
        caps = ctl.session.captures()
    # The glove cannot tell a turned forearm: only the time after the prompt says it is done.
    assert caps[1].t_ns[-1] - asked >= TURN_S * 1e9


async def test_someone_already_holding_the_first_prompt_need_not_move(tmp_path):
    by_name = {p.name: p for p in pose_set()}
    async with calibrating(tmp_path) as (ctl, _):
        ctl.prompter.follow(by_name[FIRST])  # a flat hand before the session starts
        await asyncio.sleep(1.0)
        ctl.prompter.linger_s = 60.0  # and it stays there
        await ctl.start({"subject": "rdy", "quick": True})
        ctl.poses = prompts()
        out = await ctl.capture({"pose": FIRST, "timeout_s": 5})
    assert out["retake"] is None


async def test_cancel_during_the_fit_leaves_calibration_ready_for_a_new_session(tmp_path,
                                                                              monkeypatch):  # fmt: skip
    import threading

    from handeyed.calibration import refit
    from handeyed.errors import CalibrationError

    release = threading.Event()

    def slow_fit(*args, **kwargs):  # a fit still running when the person presses Ctrl-C
        release.wait(10)
        raise CalibrationError("too few captures")

    monkeypatch.setattr(refit, "fit_session", slow_fit)
    async with calibrating(tmp_path) as (ctl, _):
        await ctl.start({"subject": "fit", "quick": True})
        ctl.poses = prompts()
        await ctl.capture({"pose": FIRST, "timeout_s": 20})
        fitting = asyncio.ensure_future(ctl.fit({}))
        await asyncio.sleep(0.1)  # the fit is under way on its worker thread
        await ctl.cancel({})
        release.set()
        with pytest.raises(ControlRefused, match="fit failed"):
            await fitting
        assert ctl.state == "idle"
        again = await ctl.start({"subject": "fit", "quick": True})
        assert again["state"] == "capturing"


async def test_resume_never_takes_another_subjects_session(tmp_path):
    async with calibrating(tmp_path) as (ctl, _):
        mine = await ctl.start({"subject": "anna", "quick": True})
        await ctl.cancel({})
        await ctl.start({"subject": "anna-b", "quick": True})  # newer, and its name starts alike
        await ctl.cancel({})
        resumed = await ctl.start({"subject": "anna", "quick": True, "resume": True})
    assert resumed["session"] == mine["session"]


async def test_the_session_records_the_hand_length_the_vision_uses(tmp_path):
    async with calibrating(tmp_path) as (ctl, _):
        with pytest.raises(ControlRefused, match="hand_length_mm"):
            await ctl.start({"subject": "len", "hand_length_mm": 50})
        started = await ctl.start({"subject": "len", "quick": True, "hand_length_mm": 172.5})
        await ctl.cancel({})
        resumed = await ctl.start({"subject": "len", "resume": True})
        assert ctl.hand_length_mm == 172.5  # the session's, not the request's default
    assert Session.open(started["session"]).meta["hand_length_mm"] == 172.5
    assert resumed["session"] == started["session"]


class Twitch(Wrapped):
    """A camera whose first frame is taken while the person twitches: the hand leaves the
    pose and comes back as the frame is read."""

    def __init__(self, inner: CameraSource, world: SyntheticWorld) -> None:
        super().__init__(inner)
        self.world, self.twitched = world, False

    def read(self) -> Any:
        if not self.twitched:
            self.twitched = True
            glove = self.world.glove
            held = glove.pose_at(__import__("time").time_ns())
            glove.hold(held + np.radians(25.0), transition_s=0.1)
            __import__("time").sleep(0.3)
            glove.hold(held, transition_s=0.1)
            __import__("time").sleep(0.2)
        return self.inner.read()


async def test_a_twitch_while_the_frame_is_taken_is_followed_by_the_next_hold(tmp_path):
    made: list[Twitch] = []
    async with calibrating(tmp_path) as (ctl, world):
        ctl.open_camera = lambda: made.append(Twitch(world.camera(), world)) or made[-1]
        await ctl.start({"subject": "twi", "quick": True})
        ctl.poses = prompts()
        out = await ctl.capture({"pose": FIRST, "timeout_s": 20})
    assert made[-1].twitched and out["retake"] is None  # not an error that ends the session


class Unplugged(Wrapped):
    """A camera pulled out after the session opened."""

    def read(self) -> Any:
        from handeyed.errors import VisionError

        raise VisionError("camera 0: no frame (end of video or device lost)")


async def test_a_camera_lost_mid_session_is_one_clear_refusal(tmp_path):
    async with calibrating(tmp_path) as (ctl, world):
        ctl.open_camera = lambda: Unplugged(world.camera())
        await ctl.start({"subject": "lost", "quick": True})
        with pytest.raises(ControlRefused, match="the camera failed: camera 0: no frame"):
            await ctl.capture({"timeout_s": 20})
        assert ctl.session.captures() == []  # nothing half-stored
