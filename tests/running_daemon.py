"""An in-process daemon on the emulated glove, from a config file's text, for sink tests (and,
with the virtual glove on a virtual-time loop, for exact tests of calibration mode)."""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import AsyncIterator, Callable

from conftest import free_tcp_port

from handeyed import config as cfgmod
from handeyed.compose import EmulateSpec, build_daemon
from handeyed.daemon import Daemon

BASE = """
[glove]
reply_timeout_s = 0.3
{glove}
[calibration]
profile_dir = "{profile_dir}"
{calibration}
[zenoh]
listen = ["{endpoint}"]
"""


@contextlib.asynccontextmanager
async def running(tmp_path, outputs: str, *, glove: str = "",
                  calibration: str = "") -> AsyncIterator[tuple[Daemon, str]]:  # fmt: skip
    """The daemon of ``[glove] … [zenoh]`` plus ``outputs`` (TOML), started; yields it and
    its endpoint, and stops it on exit. ``glove`` and ``calibration`` are more lines of those
    tables (``interface = "virtual"``: the in-process glove, exact on a virtual-time loop)."""
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    path = tmp_path / "handeyed.toml"
    path.write_text(BASE.format(profile_dir=tmp_path, endpoint=endpoint, glove=glove,
                                calibration=calibration) + outputs)  # fmt: skip
    config = cfgmod.validate(cfgmod.load(path, environ={}), source=str(path))
    daemon = build_daemon(config, emulate=EmulateSpec("cg2-22"), install_signal_handlers=False)
    run = asyncio.create_task(daemon.run())
    try:
        await asyncio.wait_for(daemon.started.wait(), 20)
        yield daemon, endpoint
    finally:
        daemon.request_exit()
        await asyncio.wait_for(run, 15)


async def until(predicate: Callable[[], bool], timeout: float = 20.0) -> None:
    """Let the loop run until ``predicate()`` holds (the daemon runs on this loop)."""
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, "condition not met"
        await asyncio.sleep(0.02)
