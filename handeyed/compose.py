"""The composition root: one place that turns a configuration into a running daemon's parts.

:func:`build_daemon` checks everything it can before touching the glove (network exposure, every
``[outputs.NAME]`` table), then builds: the glove source (a :class:`~handeyed.glove.GloveDriver`
over the configured port, or over the synthetic world's emulated glove with ``--emulate``), the
sinks, the Zenoh session, and calibration mode with its camera and prompter. The daemon only
wires what it is given; nothing else knows about both ends.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from handeyed import paths
from handeyed.config import Config
from handeyed.daemon import Daemon
from handeyed.errors import ConfigError, VisionError
from handeyed.glove import GloveDriver, GloveInfo, Port
from handeyed.glove.serial_port import SerialPort
from handeyed.sinks import build_sinks
from handeyed.synthetic.world import SyntheticWorld
from handeyed.systemd import Notifier
from handeyed.transport.session import ZenohSession
from handeyed.vision.intrinsics import NOMINAL, CameraSetup


@dataclass(frozen=True, slots=True)
class EmulateSpec:
    """``--emulate``: an emulated glove of ``model`` worn by the subject in ``subject_path``
    (None: the average subject), read through the real driver."""

    model: str = "cg2-22"
    subject_path: str | None = None
    seed: int | None = None


def build_daemon(
    config: Config,
    *,
    emulate: EmulateSpec | None = None,
    notifier: Notifier | None = None,
    install_signal_handlers: bool = True,
) -> Daemon:
    """The daemon for ``config`` (ConfigError, naming the key, for anything that cannot work)."""
    source = config.source or "defaults"
    zenoh = ZenohSession(config.zenoh, control_enabled=config.control.enabled)
    zenoh.check()  # an unsafe exposure is refused before the glove is touched
    sinks = build_sinks(config.outputs, source=source)
    world = None
    if emulate is not None:
        link = "virtual" if config.glove.interface == "virtual" else "pty"
        world = SyntheticWorld.from_file(emulate.subject_path, model=emulate.model,
                                         seed=emulate.seed, link=link)  # fmt: skip
    port = world.port() if world is not None else glove_port(config)
    frontends = []
    if config.console.enabled:
        from handeyed.console.server import Console

        frontends.append(Console(config.console))
    g = config.glove
    driver = GloveDriver(port, model=g.model, rate_hz=g.rate_hz, mode=g.mode, baud=g.baud,
                         reply_timeout_s=g.reply_timeout_s)  # fmt: skip
    return Daemon(
        config,
        driver=driver,
        sinks=sinks,
        zenoh=zenoh,
        calibration=calibration_factory(config, world) if config.control.enabled else None,
        world=world,
        frontends=frontends,
        notifier=notifier,
        install_signal_handlers=install_signal_handlers,
    )


def glove_port(config: Config) -> Port:
    """The port ``[glove]`` names (a serial device, or a recording played back as a glove)."""
    g = config.glove
    if g.interface == "virtual":
        raise ConfigError("the virtual glove is the emulated one: use handeyed run --emulate",
                          source=config.source, key="glove.interface")  # fmt: skip
    if g.interface == "replay":
        from handeyed.glove.replay import ReplayPort  # reads the recording now: a bad one fails

        return ReplayPort(g.port)
    return SerialPort(g.port, g.baud)


Activate = Callable[[str], Awaitable[dict[str, Any]]]
CurrentMap = Callable[[np.ndarray], np.ndarray]


def calibration_factory(
    config: Config, world: SyntheticWorld | None
) -> Callable[[GloveInfo, int, Activate, CurrentMap], Any]:
    """What makes calibration mode once the glove is known: the camera is the world's
    synthetic camera (its simulated user forms the prompts) or ``[camera] source``."""
    cal = config.calibration
    profile_dir, sessions = paths.profile_dir(cal), paths.session_dir(cal)
    cam = config.camera
    spec = cam.source
    # The synthetic camera is the nominal webcam; a real one is as [camera] describes it.
    setup = NOMINAL if world is not None else CameraSetup.from_config(cam)

    def camera() -> Any:
        if world is not None:
            return world.camera()
        if spec == "synthetic":
            raise VisionError(
                "camera.source is 'synthetic', which needs the emulated glove (run --emulate); "
                "set camera.source to a device, URL, video file or image folder"
            )
        from handeyed.vision.sources import DeviceMode, open_source

        return open_source(spec, mode=DeviceMode(cam.width, cam.height, cam.fps, cam.exposure))

    def make(glove: GloveInfo, bits: int, activate: Activate, current_map: CurrentMap) -> Any:
        from handeyed.calibration.controller import CalibrationController

        # seeded by the world: the same --emulate seed, the same simulated user
        prompter = world.user() if world is not None else None
        return CalibrationController(
            profile_dir=profile_dir, sessions_dir=sessions, glove=glove, bits=bits,
            camera=camera, camera_name="synthetic" if world is not None else spec,
            video_camera=world.video_camera if world is not None else None,
            activate=activate, prompter=prompter, keep_truth=world is not None,
            current_map=current_map, camera_setup=setup,
            hand_length_mm=world.subject.hand_length_mm if world is not None else 185.0,
        )  # fmt: skip

    return make
