"""The daemon: glove source → pipeline → sinks, with hot reload, the control service and systemd.

It wires parts it is given (:func:`handeyed.compose.build_daemon` builds them from the config):
a :class:`~handeyed.glove.GloveDriver` (the source), the configured sinks, the Zenoh session,
and calibration mode. It imports no transport, vision or fitting code itself.

Its life is uvicorn's: ``startup`` (glove, profile, Zenoh, sinks, control, READY=1), ``main``
(records flow; reloads and control requests are handled on the loop), ``shutdown`` (STOPPING=1,
drain with a timeout, then cancel what is left). Signal handlers only set flags: SIGTERM/SIGINT
ask to exit (a second SIGINT forces it), SIGHUP asks for a reload.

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
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from handeyed import paths
from handeyed.config import Config
from handeyed.control import CalibrationMode, ControlService
from handeyed.errors import CalibrationError, HandeyedError
from handeyed.filtering import JointKalman
from handeyed.glove import GloveDriver, GloveInfo
from handeyed.gloves import GLOVE_MODELS
from handeyed.hand import JOINT_NAMES
from handeyed.pipeline import Pipeline
from handeyed.profile.format import Profile
from handeyed.profile.mapper import Mapper
from handeyed.profile.store import ProfileStore, is_shipped
from handeyed.records import LinkState, RawRecord
from handeyed.sinks import Sink, SinkContext, SinkSet
from handeyed.systemd import Notifier
from handeyed.transport.keys import Keys

if TYPE_CHECKING:
    from handeyed.transport.session import ZenohSession

log = logging.getLogger(__name__)

SHUTDOWN_TIMEOUT_S = 1.5
#: Records the measured rate is taken over.
RATE_WINDOW = 200

#: ``(glove, record bits, activate(name), current_map(counts))`` → calibration mode (the compose
#: root makes it); ``current_map`` maps mean counts with the active profile, radians.
CalibrationFactory = Callable[
    [
        GloveInfo,
        int,
        Callable[[str], Awaitable[dict[str, Any]]],
        Callable[[np.ndarray], np.ndarray],
    ],
    "CalibrationModeWithSink",
]


class CalibrationModeWithSink(CalibrationMode, Protocol):
    """Calibration mode with its tap on the stream."""

    @property
    def sink(self) -> Sink: ...


class Closeable(Protocol):
    def close(self) -> None: ...


class Frontend(Protocol):
    """Another way in besides Zenoh (the web console): opened once the control service exists,
    with its own tap on the stream (:attr:`sink`), closed at shutdown."""

    @property
    def sink(self) -> Sink: ...

    async def open(self, control: ControlService) -> None: ...

    async def close(self) -> None: ...


@dataclass
class ActiveCalibration:
    """What ``status`` says about the calibration in use: ``source`` is where the choice of it
    came from (``config``: ``[calibration] active`` or ``--profile``; ``remembered``: the last
    switch, kept across restarts in the profile directory; or the request that switched),
    ``remembered`` whether the choice survives a restart and why not; ``faulty_sensors`` the
    sensors the profile's fit found dead or stuck (sensor → reason; no joint reads them)."""

    id: str
    name: str
    path: str
    loaded_at_ns: int
    source: str = "config"
    remembered: str | None = None
    last_error: str | None = None
    last_error_at_ns: int | None = None
    faulty_sensors: dict[str, str] = field(default_factory=dict)


@dataclass
class Counters:
    frames: int = 0  # records through the pipeline
    gaps: int = 0  # seqs skipped in what went to the outputs (lost, overflowed, unplugged)
    last_seq: int | None = None
    reloads: int = 0
    reload_failures: int = 0
    last_frame_ns: int = 0  # monotonic
    rate_hz: float = 0.0
    _rate_window: list[int] = field(default_factory=list)


class Daemon:
    """Runs until asked to stop. ``run()`` is the whole life; the rest is for tests and control.

    ``driver`` is the glove source; ``sinks`` the configured outputs; ``zenoh`` the session the
    sinks and the control queryables use (None: no Zenoh); ``calibration`` makes calibration
    mode once the glove is known (with ``[control] enabled``); ``world`` is the synthetic world
    the glove lives in, if any (closed at shutdown).
    """

    def __init__(
        self,
        config: Config,
        *,
        driver: GloveDriver,
        sinks: Sequence[Sink] = (),
        zenoh: ZenohSession | None = None,
        calibration: CalibrationFactory | None = None,
        world: Closeable | None = None,
        frontends: Sequence[Frontend] = (),
        notifier: Notifier | None = None,
        install_signal_handlers: bool = True,
    ) -> None:
        self.config = config
        self.frontends = tuple(frontends)
        self.driver = driver
        self.zenoh = zenoh
        self.world = world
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
        self.glove_info: GloveInfo | None = None
        self.keys = Keys(config.zenoh.namespace, config.zenoh.glove or "right")
        self.link_state: LinkState = LinkState.CONNECTING
        self.bits = 8
        self.pipeline: Pipeline | None = None
        self.sinks = SinkSet(sinks)
        self.control: ControlService | None = None
        self.calibration_mode: CalibrationModeWithSink | None = None
        #: Why the glove has not answered yet (the last attempt's error), or None.
        self.waiting_for_glove: str | None = None
        self._configured_sinks = tuple(sinks)
        self._calibration_factory = calibration
        self._store: ProfileStore | None = None
        self._tasks: list[asyncio.Task[Any]] = []
        self._reload_lock = asyncio.Lock()
        driver.on_state = self._on_link_state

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
        if self.pipeline is None:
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
        cfg = self.config
        self.state = "connecting"
        self.control = ControlService(self, control_enabled=cfg.control.enabled)
        for frontend in self.frontends:  # reachable while the glove is awaited: it says so
            await frontend.open(self.control)
        self.notifier.status(f"opening glove on {self.driver.name}")
        if not await self._start_glove():
            return
        self.waiting_for_glove = None
        info = self.glove_info = self.driver.info
        self.keys = Keys(cfg.zenoh.namespace, cfg.zenoh.glove or info.hand)
        log.info("glove: %s, %d sensors, %s hand", info.model, info.n_sensors, info.hand)

        self.bits = GLOVE_MODELS[info.model].record_bits(cfg.glove.mode)
        self._store = ProfileStore(_profile_directory(cfg), info.model, self.bits)
        profile, path, source = self._startup_profile()
        mapper = Mapper.from_profile(profile, tuple(info.sensors), bits=self.bits)
        self._set_calibration(profile, path, source=source)
        kalman = None
        if cfg.filter.enabled:
            kalman = JointKalman(
                len(JOINT_NAMES),
                dt=1.0 / cfg.glove.rate_hz,
                q=cfg.filter.process_noise,
                r=cfg.filter.measurement_noise,
            )
        self.pipeline = Pipeline(mapper, kalman, self.keys.glove)

        if self.zenoh is not None:
            self.zenoh.open()
        sinks = list(self._configured_sinks)
        if self._calibration_factory is not None and cfg.control.enabled:
            self.calibration_mode = self._calibration_factory(
                info, self.bits, self._activate, self._map_counts
            )
            sinks.append(self.calibration_mode.sink)
        sinks += [f.sink for f in self.frontends]
        self.sinks = SinkSet(sinks)
        self.sinks.open(SinkContext(info, self.keys, filtered=kalman is not None,
                                    zenoh=self.zenoh, clock=self.driver.clock))  # fmt: skip
        self.control.calibration = self.calibration_mode
        if self.zenoh is not None:
            self.zenoh.serve(self.keys, self.control)

        self._spawn(self._records_loop(), name="records")
        if cfg.calibration.watch:
            self._spawn(self._watch_profiles(), name="profile-watch")
        self._spawn(self.notifier.watchdog(self._healthy, self.should_exit), name="watchdog")
        self.state = "running"
        self.notifier.ready(f"streaming {info.model} on {self.driver.name} as {self.keys.prefix}")
        log.info("streaming on %s/joints", self.keys.prefix)

    async def _start_glove(self) -> bool:
        """Wait for the glove (the driver's backoff policy) or an exit request; False on exit.

        A glove that answers but is not what the config says raises at once.
        """

        def waiting(err: Exception, delay_s: float) -> None:
            self.waiting_for_glove = f"{self.driver.name}: {err}"
            self.notifier.status(f"waiting for the glove on {self.waiting_for_glove}")

        start = asyncio.ensure_future(self.driver.start(retry=True, on_retry=waiting))
        stop = asyncio.ensure_future(self.should_exit.wait())
        try:
            done, _ = await asyncio.wait({start, stop}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            stop.cancel()
        if start in done:
            start.result()
            return True
        start.cancel()
        await asyncio.gather(start, return_exceptions=True)
        return False

    async def shutdown(self) -> None:
        self.state = "stopping"
        self.notifier.stopping()
        tasks = list(self._tasks)
        for task in tasks:
            task.cancel()
        if tasks:
            await asyncio.wait(tasks, timeout=SHUTDOWN_TIMEOUT_S)
        # The glove first: its last state change (CLOSED) reaches the sinks (the Zenoh sink drops
        # its token), then nothing more does and they can be closed.
        try:
            await asyncio.wait_for(self.driver.close(), SHUTDOWN_TIMEOUT_S)
        except (TimeoutError, HandeyedError, OSError) as err:
            log.warning("glove did not close cleanly: %s", err)
        for frontend in self.frontends:
            try:
                await asyncio.wait_for(frontend.close(), SHUTDOWN_TIMEOUT_S)
            except TimeoutError:
                log.warning("%s did not close within %.1f s", frontend, SHUTDOWN_TIMEOUT_S)
        if self.calibration_mode is not None:
            await self.calibration_mode.close()
        await asyncio.to_thread(self.sinks.close, SHUTDOWN_TIMEOUT_S)
        if self.zenoh is not None:
            try:
                await asyncio.wait_for(self.zenoh.close(), SHUTDOWN_TIMEOUT_S)
            except TimeoutError:
                log.warning("zenoh session did not close within %.1f s", SHUTDOWN_TIMEOUT_S)
        if self.world is not None:
            self.world.close()
        self.notifier.close()
        self.state = "stopped"

    # --- the stream --------------------------------------------------------------------------

    async def _records_loop(self) -> None:
        pipeline, sinks, count = self.pipeline, self.sinks, self._count
        assert pipeline is not None

        def on_record(record: RawRecord) -> None:
            count(record)
            sinks.on_record(pipeline.process(record), record)

        await self.driver.deliver(on_record)

    def _count(self, record: RawRecord) -> None:
        c = self.counters
        if c.last_seq is not None and record.seq > c.last_seq + 1:
            c.gaps += record.seq - c.last_seq - 1
        c.last_seq = record.seq
        c.frames += 1
        now = time.monotonic_ns()
        c.last_frame_ns = now
        window = c._rate_window
        window.append(now)
        if len(window) > RATE_WINDOW:
            del window[: RATE_WINDOW // 2]
        if len(window) >= 2 and window[-1] > window[0]:
            c.rate_hz = (len(window) - 1) * 1e9 / (window[-1] - window[0])

    def _frames_flowing(self) -> bool:
        age_s = (time.monotonic_ns() - self.counters.last_frame_ns) / 1e9
        limit = max(self.config.glove.reply_timeout_s, 5.0 / self.config.glove.rate_hz)
        return self.counters.last_frame_ns > 0 and age_s < limit

    def _healthy(self) -> bool:
        return self.state == "running" and self._frames_flowing()

    def _on_link_state(self, state: LinkState) -> None:
        """The driver reports every change (stalled after reply_timeout_s of silence, unplugged,
        disconnected); the sinks hear of it (the Zenoh sink drops its token)."""
        self.link_state = state
        log.info("glove link: %s", state.value)
        self.sinks.on_link(state)

    # --- calibration -------------------------------------------------------------------------

    def _startup_profile(self) -> tuple[Profile, Path, str]:
        """The profile to start with: the one last switched to, unless the command line names
        one, or the configured one has changed since (or it no longer loads); else the
        configured one (fatal if it cannot load: there is nothing to keep)."""
        assert self._store is not None and self.glove_info is not None
        configured = self.config.calibration.active
        origin = self.config.origin("calibration.active")
        remembered = self._store.remembered()
        if remembered is not None and remembered.base == configured and origin != "command line":
            try:
                profile, path = self._store.load(remembered.name)
                Mapper.from_profile(profile, tuple(self.glove_info.sensors), bits=self.bits)
            except CalibrationError as err:
                log.warning("remembered profile %s refused, using %s: %s", remembered.name,
                            configured, err)  # fmt: skip
            else:
                self.active_name = remembered.name
                log.info("profile %s, as last switched to on %s", remembered.name, remembered.at)
                return profile, path, f"remembered ({remembered.at})"
        profile, path = self._store.load(configured)
        self.active_name = configured
        return profile, path, f"config ({origin})"

    def _set_calibration(self, profile: Profile, path: Path, *, source: str) -> None:
        remembered = self.calibration.remembered if self.calibration is not None else None
        self.calibration = ActiveCalibration(
            id=profile.id, name=self.active_name, path=str(path), loaded_at_ns=time.time_ns(),
            source=source, remembered=remembered, faulty_sensors=dict(profile.faulty_sensors),
        )  # fmt: skip

    async def _remember(self, name: str) -> None:
        """Keep a switch across restarts (``status`` says when it could not be kept). The
        durable write (two fsyncs) runs off the loop: records keep flowing meanwhile."""
        assert self._store is not None and self.calibration is not None
        calibration = self.calibration
        try:
            where = await asyncio.to_thread(self._store.remember, name,
                                            base=self.config.calibration.active)  # fmt: skip
            calibration.remembered = str(where)
        except CalibrationError as err:
            calibration.remembered = f"not kept: {err}"
            log.warning("the switch to %s lasts until a restart: %s", name, err)

    def _refuse(self, reason: str) -> None:
        self.counters.reload_failures += 1
        if self.calibration is not None:
            self.calibration.last_error = reason
            self.calibration.last_error_at_ns = time.time_ns()
        log.error(
            "calibration refused, keeping %s: %s", self.calibration and self.calibration.id, reason
        )

    def _map_counts(self, counts: np.ndarray) -> np.ndarray:
        """``counts`` (the live glove's record order) mapped with the active profile, radians."""
        assert self.pipeline is not None
        return self.pipeline.mapper.map(counts)

    async def _activate(self, name: str) -> dict[str, Any]:
        return await self.reload(reason="calibrate/activate", name=name)

    async def reload(self, *, reason: str, name: str | None = None) -> dict[str, Any]:
        """Load ``name`` (default: the active profile), validate it, swap it in.

        Returns the result for control replies; never raises for a bad file.
        """
        assert self._store is not None and self.pipeline is not None
        assert self.glove_info is not None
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
            self.pipeline.mapper = mapper  # the swap: one reference, on the loop thread
            switched = name is not None
            self.active_name = target
            source = reason if switched else (self.calibration.source if self.calibration else "")
            self._set_calibration(profile, path, source=source)
            if switched:
                await self._remember(target)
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

    # --- what the control service asks of the daemon -----------------------------------------

    def calibration_path(self) -> Path | None:
        return Path(self.calibration.path) if self.calibration is not None else None

    @property
    def ready(self) -> bool:
        return self.pipeline is not None

    def set_gain(self, joint: str, gain: float) -> None:
        assert self.pipeline is not None
        self.pipeline.mapper.set_gain(joint, gain)

    def profiles(self) -> dict[str, Any]:
        assert self._store is not None
        active = Path(self.calibration.path).stem if self.calibration else self.active_name
        names = sorted({*self._store.names(), "generic"})
        return {"active": active, "profiles": [self._profile_summary(n) for n in names]}

    def _profile_summary(self, name: str) -> dict[str, Any]:
        """One profile as the console lists it: who, when, and each joint's fit (or why the
        file cannot be used)."""
        assert self._store is not None
        try:
            profile, path = self._store.load(name)
        except CalibrationError as err:
            return {"name": name, "error": str(err)}
        joints = {j: {"model": m.model, "gain": m.gain,
                      "cv_rmse_deg": (m.fit or {}).get("cv_rmse_deg")}
                  for j, m in profile.joints.items()}  # fmt: skip
        return {"name": name, "id": profile.id, "subject": profile.subject,
                "created": profile.created, "glove_model": profile.glove_model,
                "path": str(path), "shipped": is_shipped(path.parent),
                "joints": joints, "missing": list(profile.missing)}  # fmt: skip

    def delete_profile(self, name: str) -> dict[str, Any]:
        assert self._store is not None
        path = self._store.path_of(name)
        if self.calibration is not None and Path(self.calibration.path) == path:
            raise CalibrationError(f"{name} is the active profile: switch to another first")
        if is_shipped(path.parent) or not path.exists():
            raise CalibrationError(f"{path}: no such profile in {self._store.directory}")
        try:
            path.unlink()
        except OSError as err:
            raise CalibrationError(f"{path}: cannot delete: {err.strerror}") from err
        log.info("profile %s deleted (%s)", name, path)
        return {"ok": True, "deleted": name}

    def status(self) -> dict[str, Any]:
        c = self.counters
        stats = self.driver.stats
        info = self.glove_info
        outputs = self.sinks.status()
        return {
            "state": self.state,
            "link": self.link_state.value,
            "waiting_for_glove": self.waiting_for_glove,
            "alive": any(bool(o.get("alive")) for o in outputs.values()),
            "glove": None if info is None else dataclasses.asdict(info),
            "key_prefix": self.keys.prefix,
            "rate_hz": round(c.rate_hz, 3),
            "frames": c.frames,
            "published": sum(int(o.get("published") or 0) for o in outputs.values()),
            # every seq the outputs never saw; link_stats says why (dropped on the link,
            # overflow, unplugged_records)
            "dropped": c.gaps,
            "resyncs": stats.resyncs,
            "reconnects": stats.reconnects,
            "link_stats": {
                k: v.value if isinstance(v, LinkState) else v
                for k, v in dataclasses.asdict(stats).items()
            },  # fmt: skip
            "outputs": outputs,
            "queries": self.zenoh.status() if self.zenoh is not None else None,
            "notify_dropped": self.notifier.dropped,
            "calibration": self.calibration_dict(),
            "reloads": c.reloads,
            "reload_failures": c.reload_failures,
            "filter": dataclasses.asdict(self.config.filter),
            "gains": dict(self.pipeline.mapper.gains) if self.pipeline else None,
            "calibration_mode": self.calibration_mode.status() if self.calibration_mode else None,
            "uptime_s": round((time.time_ns() - self.started_ns) / 1e9, 3),
            "pid": os.getpid(),
        }


def _profile_directory(cfg: Config) -> Path | None:
    """``[calibration] profile_dir``, or the state directory's, made if missing (None: it
    cannot be, and the shipped profiles are used read-only)."""
    directory = paths.profile_dir(cfg.calibration)
    if cfg.calibration.profile_dir:
        return directory
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        log.warning("cannot make the profile directory %s (%s): using the shipped profiles; "
                    "set calibration.profile_dir to calibrate", directory, err)  # fmt: skip
        return None
    return directory
