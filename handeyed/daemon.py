"""The daemon: glove link → pipeline → Zenoh, with hot reload, control and systemd.

Its life is uvicorn's: ``startup`` (emulator if asked, glove, profile, Zenoh, READY=1),
``main`` (records flow; reloads and control requests are handled on the loop), ``shutdown``
(STOPPING=1, drain with a timeout, then cancel what is left). Signal handlers only set flags:
SIGTERM/SIGINT ask to exit (a second SIGINT forces it), SIGHUP asks for a reload.

A reload is detect → validate → swap: the new profile is loaded and checked completely, then
one reference (``pipeline.mapper``) is replaced on the loop thread. A bad file is refused with
its reason in the log and in ``status``; the old profile stays active.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
import os
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from handeyed.config import Config, valid_profile_name
from handeyed.errors import CalibrationError, DeviceError, HandeyedError
from handeyed.filtering import JointKalman
from handeyed.hand import JOINT_NAMES
from handeyed.pipeline import Pipeline
from handeyed.profile.format import Profile, save_profile
from handeyed.profile.mapper import Mapper
from handeyed.profile.store import ProfileStore
from handeyed.records import LinkState, RawRecord
from handeyed.systemd import Notifier

log = logging.getLogger(__name__)

SHUTDOWN_TIMEOUT_S = 1.5


@dataclass
class EmulateSpec:
    """``--emulate``: an emulated glove on a pty, read through the real driver."""

    model: str = "cg2-22"
    subject_path: str | None = None


@dataclass
class ActiveCalibration:
    """What ``status`` says about the calibration in use."""

    id: str
    name: str
    path: str
    loaded_at_ns: int
    last_error: str | None = None
    last_error_at_ns: int | None = None


@dataclass
class Counters:
    frames: int = 0
    dropped: int = 0  # seq gaps: records the glove sent that never arrived
    published: int = 0
    reloads: int = 0
    reload_failures: int = 0
    last_seq: int | None = None
    last_frame_ns: int = 0  # monotonic
    rate_hz: float = 0.0
    _rate_window: list[int] = field(default_factory=list)


class Daemon:
    """Runs until asked to stop. ``run()`` is the whole life; the rest is for tests and control."""

    def __init__(
        self,
        config: Config,
        *,
        emulate: EmulateSpec | None = None,
        notifier: Notifier | None = None,
        install_signal_handlers: bool = True,
    ) -> None:
        self.config = config
        self.emulate = emulate
        self.notifier = notifier or Notifier()
        self.install_signal_handlers = install_signal_handlers
        self.should_exit = asyncio.Event()
        self.started = asyncio.Event()
        self.force_exit = False
        self.counters = Counters()
        self.state = "starting"
        self.started_ns = time.time_ns()
        self.calibration: ActiveCalibration | None = None
        self.active_name = config.calibration.active
        self._emulator: Any = None
        self._driver: Any = None
        self._transport: Any = None
        self._pipeline: Pipeline | None = None
        self._store: ProfileStore | None = None
        self._tasks: list[asyncio.Task[Any]] = []
        self._calibration: Any = None
        self._reload_lock = asyncio.Lock()
        self.glove_info: Any = None
        self.glove_name = config.zenoh.glove
        self.link_state: LinkState = LinkState.CONNECTING
        self.bits = 8

    # --- lifecycle ---------------------------------------------------------------------------

    async def run(self) -> None:
        """Startup → main loop → shutdown."""
        loop = asyncio.get_running_loop()
        if self.install_signal_handlers:
            self._install_signals(loop)
        try:
            await self.startup()
            if not self.should_exit.is_set():
                self.started.set()
                await self.should_exit.wait()
        finally:
            await self.shutdown()
            if self.install_signal_handlers:
                for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
                    loop.remove_signal_handler(sig)

    def _install_signals(self, loop: asyncio.AbstractEventLoop) -> None:
        loop.add_signal_handler(signal.SIGTERM, self.request_exit)
        loop.add_signal_handler(signal.SIGINT, self._on_sigint)
        loop.add_signal_handler(signal.SIGHUP, self.request_reload)

    def _on_sigint(self) -> None:
        if self.should_exit.is_set():
            self.force_exit = True
            log.warning("second interrupt: forcing exit")
            for task in self._tasks:
                task.cancel()
        self.request_exit()

    def request_exit(self) -> None:
        self.should_exit.set()

    def request_reload(self) -> None:
        """SIGHUP: reload the active profile (runs as a task on the loop)."""
        if self._pipeline is None:
            return
        self._spawn(self.reload(reason="SIGHUP"), name="reload")

    def _spawn(self, coro: Any, name: str) -> asyncio.Task[Any]:
        task = asyncio.get_running_loop().create_task(coro, name=name)
        self._tasks.append(task)
        task.add_done_callback(self._task_done)
        return task

    def _task_done(self, task: asyncio.Task[Any]) -> None:
        with contextlib.suppress(ValueError):
            self._tasks.remove(task)
        if task.cancelled():
            return
        err = task.exception()
        if err is not None:
            log.error("%s failed: %s", task.get_name(), err, exc_info=err)
            if task.get_name() == "records":
                self.request_exit()

    async def startup(self) -> None:
        from handeyed.glove import GloveDriver  # the serial stack is only needed to run
        from handeyed.transport import build_zenoh_config, check_exposure

        cfg = self.config
        # Refuse an unsafe network exposure before touching the glove.
        check_exposure(cfg.zenoh, build_zenoh_config(cfg.zenoh), cfg.control.enabled)
        port = cfg.glove.port
        model = cfg.glove.model
        if self.emulate is not None:
            from handeyed.emulator.glove import EmulatedGlove
            from handeyed.emulator.subject import Subject

            subject = (
                Subject.load(self.emulate.subject_path)
                if self.emulate.subject_path
                else Subject.default()
            )
            self._emulator = EmulatedGlove(self.emulate.model, subject)
            self._emulator.start()
            port = self._emulator.path
            log.info("emulated %s glove (subject %s) on %s", self.emulate.model, subject.name, port)

        self.state = "connecting"
        self.notifier.status(f"opening glove on {port}")
        self._driver = GloveDriver(
            port,
            model=model,
            rate_hz=cfg.glove.rate_hz,
            mode=cfg.glove.mode,
            baud=cfg.glove.baud,
            reply_timeout_s=cfg.glove.reply_timeout_s,
            on_state=self._on_link_state,
        )
        backoff = 0.05
        while not self.should_exit.is_set():
            try:
                await self._driver.start()
                break
            except DeviceError as err:
                log.warning(
                    "glove on %s not answering (%s); retrying in %.2f s", port, err, backoff
                )
                self.notifier.status(f"waiting for the glove on {port}: {err}")
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(self.should_exit.wait(), backoff)
                backoff = min(backoff * 2, 2.0)
        if self.should_exit.is_set():
            return
        info = self._driver.info
        self.glove_info = info
        self.glove_name = cfg.zenoh.glove or info.hand
        log.info("glove: %s, %d sensors, %s hand", info.model, info.n_sensors, info.hand)

        self.bits = 12 if cfg.glove.mode == "stream16" else 8
        self._store = ProfileStore(cfg.calibration.profile_dir or None, info.model, self.bits)
        profile, path = self._store.load(self.active_name)  # fatal at startup: nothing to keep
        mapper = Mapper.from_profile(profile, tuple(info.sensors), bits=self.bits)
        self._set_calibration(profile, path)
        kalman = None
        if cfg.filter.enabled:
            kalman = JointKalman(
                len(JOINT_NAMES),
                dt=1.0 / cfg.glove.rate_hz,
                q=cfg.filter.process_noise,
                r=cfg.filter.measurement_noise,
            )
        self._pipeline = Pipeline(mapper, kalman, self.glove_name)

        from handeyed.transport import ZenohTransport

        self._transport = ZenohTransport(
            cfg.zenoh, self.glove_name, control_enabled=cfg.control.enabled
        )
        self._transport.open()
        self._declare_queryables()

        self._calibration = self._calibration_controller()
        self._spawn(self._records_loop(), name="records")
        if cfg.calibration.watch:
            self._spawn(self._watch_profiles(), name="profile-watch")
        self._spawn(self.notifier.watchdog(self._healthy, self.should_exit), name="watchdog")
        self.state = "running"
        self.notifier.ready(f"streaming {info.model} on {port} as {self._transport.prefix}")
        log.info("streaming on %s/joints", self._transport.prefix)

    async def shutdown(self) -> None:
        self.state = "stopping"
        self.notifier.stopping()
        tasks = list(self._tasks)
        for task in tasks:
            task.cancel()
        if tasks:
            await asyncio.wait(tasks, timeout=SHUTDOWN_TIMEOUT_S)
        if self._transport is not None:
            with contextlib.suppress(Exception):
                self._transport.set_alive(False)
        if self._driver is not None:
            try:
                await asyncio.wait_for(self._driver.close(), SHUTDOWN_TIMEOUT_S)
            except (TimeoutError, HandeyedError, OSError) as err:
                log.warning("glove did not close cleanly: %s", err)
        if self._transport is not None:
            try:
                await asyncio.wait_for(self._transport.close(), SHUTDOWN_TIMEOUT_S)
            except TimeoutError:
                log.warning("zenoh session did not close within %.1f s", SHUTDOWN_TIMEOUT_S)
        if self._emulator is not None:
            await asyncio.to_thread(self._emulator.close)
        self.notifier.close()
        self.state = "stopped"

    # --- the stream --------------------------------------------------------------------------

    async def _records_loop(self) -> None:
        assert self._driver is not None and self._pipeline is not None
        transport = self._transport
        calibration = self._calibration
        async for record in self._driver.records():
            self._on_record(record)
            joints, raw = self._pipeline.process(record)
            transport.publish_joints(joints)
            transport.publish_raw(raw)
            self.counters.published += 1
            if calibration is not None:
                calibration.on_record(record)

    def _on_record(self, record: RawRecord) -> None:
        c = self.counters
        if c.last_seq is not None and record.seq > c.last_seq + 1:
            c.dropped += record.seq - c.last_seq - 1
        c.last_seq = record.seq
        c.frames += 1
        now = time.monotonic_ns()
        c.last_frame_ns = now
        window = c._rate_window
        window.append(now)
        if len(window) > 200:
            del window[:100]
        if len(window) >= 2 and window[-1] > window[0]:
            c.rate_hz = (len(window) - 1) * 1e9 / (window[-1] - window[0])
        if not self._transport.alive:
            self._transport.set_alive(True)

    def _frames_flowing(self) -> bool:
        age_s = (time.monotonic_ns() - self.counters.last_frame_ns) / 1e9
        limit = max(self.config.glove.reply_timeout_s, 5.0 / self.config.glove.rate_hz)
        return self.counters.last_frame_ns > 0 and age_s < limit

    def _healthy(self) -> bool:
        return self.state == "running" and self._frames_flowing()

    def _on_link_state(self, state: LinkState) -> None:
        """The driver reports every change (stalled after reply_timeout_s of silence, unplugged,
        disconnected): the token goes with it; ``_on_record`` declares it again."""
        self.link_state = state
        log.info("glove link: %s", state.value)
        if state is not LinkState.STREAMING and self._transport is not None:
            self._transport.set_alive(False)

    # --- calibration -------------------------------------------------------------------------

    def _set_calibration(self, profile: Profile, path: Path) -> None:
        self.calibration = ActiveCalibration(
            id=profile.id, name=self.active_name, path=str(path), loaded_at_ns=time.time_ns()
        )

    def _refuse(self, reason: str) -> None:
        self.counters.reload_failures += 1
        if self.calibration is not None:
            self.calibration.last_error = reason
            self.calibration.last_error_at_ns = time.time_ns()
        log.error(
            "calibration refused, keeping %s: %s", self.calibration and self.calibration.id, reason
        )

    async def reload(self, *, reason: str, name: str | None = None) -> dict[str, Any]:
        """Load ``name`` (default: the active profile), validate it, swap it in.

        Returns the result for control replies; never raises for a bad file.
        """
        assert self._store is not None and self._pipeline is not None
        async with self._reload_lock:
            target = name or self.active_name
            self.notifier.reloading()
            try:
                profile, path = self._store.load(target)
                mapper = Mapper.from_profile(
                    profile, tuple(self.glove_info.sensors), bits=self.bits
                )
            except CalibrationError as err:
                self._refuse(str(err))
                self.notifier.ready()
                return {"ok": False, "error": str(err), "active": self.calibration_dict()}
            # Gains trimmed live survive a reload of the same profile file only if saved.
            self._pipeline.mapper = mapper  # the swap: one reference, on the loop thread
            self.active_name = target
            self._set_calibration(profile, path)
            self.counters.reloads += 1
            self.notifier.ready()
            log.info("calibration %s (%s) active after %s", profile.id, path, reason)
            return {"ok": True, "active": self.calibration_dict()}

    async def _watch_profiles(self) -> None:
        assert self._store is not None
        async for names in self._store.changes(self.should_exit):
            if self.active_name in names or (
                self.calibration is not None and Path(self.calibration.path).stem in names
            ):
                await self.reload(reason="file change")

    def calibration_dict(self) -> dict[str, Any] | None:
        if self.calibration is None:
            return None
        return dataclasses.asdict(self.calibration)

    def _calibration_controller(self) -> Any:
        """The calibration-mode controller (needs control enabled); imports nothing heavy."""
        if not self.config.control.enabled or self._store is None:
            return None
        from handeyed.calibration.controller import CalibrationController

        cal = self.config.calibration
        profile_dir = (
            Path(cal.profile_dir).expanduser() if cal.profile_dir else self._store.directory
        )
        sessions = (
            Path(cal.session_dir).expanduser() if cal.session_dir else profile_dir / "sessions"
        )

        async def activate(name: str) -> dict[str, Any]:
            return await self.reload(reason="calibrate/activate", name=name)

        return CalibrationController(
            profile_dir=profile_dir,
            sessions_dir=sessions,
            glove=self.glove_info,
            bits=self.bits,
            camera=self.config.camera.source,
            activate=activate,
            emulator=self._emulator,
        )

    # --- Zenoh surface -----------------------------------------------------------------------

    def _declare_queryables(self) -> None:
        t = self._transport
        t.declare_queryable("status", lambda params, payload: self.status())
        t.declare_queryable("calibration", self._q_calibration)
        if self.config.control.enabled:
            t.declare_queryable("control/reload", self._q_reload)
            t.declare_queryable("control/gain", self._q_gain)
            t.declare_queryable("control/profile", self._q_profile)
            for verb in ("start", "capture", "fit", "activate", "cancel", "redo"):
                t.declare_queryable(f"control/calibrate/{verb}", self._calibrate_handler(verb))

    def status(self) -> dict[str, Any]:
        c = self.counters
        stats = getattr(self._driver, "stats", None)
        info = self.glove_info
        return {
            "state": self.state,
            "link": self.link_state.value,
            "alive": bool(self._transport and self._transport.alive),
            "glove": None if info is None else _info_dict(info),
            "key_prefix": self._transport.prefix if self._transport else None,
            "rate_hz": round(c.rate_hz, 3),
            "frames": c.frames,
            "published": c.published,
            "dropped": c.dropped,
            "resyncs": getattr(stats, "resyncs", None),
            "reconnects": getattr(stats, "reconnects", None),
            "calibration": self.calibration_dict(),
            "reloads": c.reloads,
            "reload_failures": c.reload_failures,
            "filter": dataclasses.asdict(self.config.filter),
            "gains": dict(self._pipeline.mapper.gains) if self._pipeline else None,
            "calibration_mode": self._calibration.status() if self._calibration else None,
            "uptime_s": round((time.time_ns() - self.started_ns) / 1e9, 3),
            "pid": os.getpid(),
        }

    def _calibrate_handler(self, verb: str) -> Any:
        async def handle(params: str, payload: bytes) -> dict[str, Any]:
            from handeyed.calibration.controller import CalibrationRefused
            from handeyed.transport import QueryRefused

            body = {} if payload.strip() in (b"", b"null") else _json_object(payload, QueryRefused)
            try:
                result: dict[str, Any] = await getattr(self._calibration, verb)(body)
            except CalibrationRefused as err:
                raise QueryRefused(str(err)) from None
            return result

        return handle

    def _q_calibration(self, params: str, payload: bytes) -> bytes:
        from handeyed.transport import QueryRefused

        if self.calibration is None:
            raise QueryRefused("no calibration loaded")
        try:
            return Path(self.calibration.path).read_bytes()
        except OSError as err:
            raise QueryRefused(f"cannot read {self.calibration.path}: {err.strerror}") from err

    async def _q_reload(self, params: str, payload: bytes) -> dict[str, Any]:
        from handeyed.transport import QueryRefused

        if payload.strip() not in (b"", b"{}", b"null"):
            raise QueryRefused("reload takes no payload")
        result = await self.reload(reason="control/reload")
        if not result["ok"]:
            raise QueryRefused(result["error"])
        return result

    async def _q_gain(self, params: str, payload: bytes) -> dict[str, Any]:
        from handeyed.transport import QueryRefused

        body = _json_object(payload, QueryRefused)
        unknown = set(body) - {"joint", "gain", "save"}
        if unknown:
            raise QueryRefused(f"unknown field(s): {', '.join(sorted(unknown))}")
        joint, gain, save = body.get("joint"), body.get("gain"), body.get("save", False)
        if not isinstance(joint, str) or joint not in JOINT_NAMES:
            raise QueryRefused(f"'joint' must be one of the joint names, got {joint!r}")
        if isinstance(gain, bool) or not isinstance(gain, int | float) or not 0.0 < gain <= 10.0:
            raise QueryRefused(f"'gain' must be a number in (0, 10], got {gain!r}")
        if not isinstance(save, bool):
            raise QueryRefused("'save' must be true or false")
        assert self._pipeline is not None and self.calibration is not None
        self._pipeline.mapper.set_gain(joint, float(gain))
        if save:
            path = Path(self.calibration.path)
            try:
                profile = Profile.load(path).with_gain(joint, float(gain))
                await asyncio.to_thread(save_profile, profile, path)
            except (CalibrationError, OSError) as err:
                raise QueryRefused(f"gain applied live but not saved: {err}") from err
        return {"ok": True, "joint": joint, "gain": float(gain), "saved": save}

    async def _q_profile(self, params: str, payload: bytes) -> dict[str, Any]:
        from handeyed.transport import QueryRefused

        body = _json_object(payload, QueryRefused)
        if set(body) != {"name"}:
            raise QueryRefused('expected {"name": PROFILE}')
        name = body["name"]
        if not isinstance(name, str) or not valid_profile_name(name):
            raise QueryRefused(f"'name' must be a profile name (no paths), got {name!r}")
        result = await self.reload(reason="control/profile", name=name)
        if not result["ok"]:
            raise QueryRefused(result["error"])
        return result


def _json_object(payload: bytes, refused: type[Exception]) -> dict[str, Any]:
    import json

    try:
        body = json.loads(payload.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise refused(f"payload is not JSON: {err}") from None
    if not isinstance(body, dict):
        raise refused("payload must be a JSON object")
    return body


def _info_dict(info: Any) -> dict[str, Any]:
    if dataclasses.is_dataclass(info):
        return dataclasses.asdict(info)  # type: ignore[arg-type]
    return dict(vars(info))
