"""The driver against the emulated glove over a real pty: what only a pty shows.

Records flowing through pyserial-asyncio-fast for every model and mode, the port vanishing and
coming back under its symlink, probing, a silent device, and the CLI. The driver's timing and
fault handling (deadlines, timeouts, stalls, unplug, backoff, resync and seq accounting) are
tested exactly on the virtual port and clock in ``test_driver_virtual.py``.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import AsyncIterator, Iterator
from pathlib import Path

import pytest

from handeyed.cli import main as cli_main
from handeyed.emulator.glove import EmulatedGlove
from handeyed.emulator.motion import MotionGenerator
from handeyed.emulator.subject import Subject
from handeyed.errors import ConfigError, DeviceInitError, DeviceTimeout
from handeyed.glove import GloveDriver, period_words, probe, stream16_settings
from handeyed.gloves import achievable_rate_hz, glove_model
from handeyed.protocol.frames import timecode_index
from handeyed.records import LinkState, RawRecord

SUBJECT = Subject.default()


@contextlib.contextmanager
def emulated(model: str, **kw: object) -> Iterator[EmulatedGlove]:
    with EmulatedGlove(model, SUBJECT, motion=MotionGenerator(SUBJECT, 3), **kw) as glove:  # type: ignore[arg-type]
        yield glove


class Watch:
    """Collects link states from ``on_state`` and lets a test wait for one."""

    def __init__(self) -> None:
        self.states: list[LinkState] = []
        self._changed = asyncio.Event()

    def __call__(self, state: LinkState) -> None:
        self.states.append(state)
        self._changed.set()

    async def until(self, state: LinkState, timeout: float = 5.0) -> None:
        async with asyncio.timeout(timeout):
            while not self.states or self.states[-1] is not state:
                self._changed.clear()
                await self._changed.wait()


@contextlib.asynccontextmanager
async def driving(
    port: str, **kw: object
) -> AsyncIterator[tuple[GloveDriver, Watch, AsyncIterator[RawRecord]]]:
    watch = Watch()
    driver = GloveDriver(port, on_state=watch, **kw)  # type: ignore[arg-type]
    await driver.start()
    records = driver.records()
    try:
        yield driver, watch, records
    finally:
        async with asyncio.timeout(2.0):  # close() must not hang
            await driver.close()
        await records.aclose()  # type: ignore[attr-defined]


async def take(records: AsyncIterator[RawRecord], n: int, timeout: float = 10.0) -> list[RawRecord]:
    out: list[RawRecord] = []
    async with asyncio.timeout(timeout):
        while len(out) < n:
            out.append(await anext(records))
    return out


def check_records(records: list[RawRecord], model: str, mode: str) -> None:
    gm = glove_model(model)
    top = 4094 if mode == "stream16" else 255
    n = 22 if mode == "stream16" else gm.n_sensors
    assert all(len(r.sensors) == n for r in records)
    assert all(1 <= v <= top for r in records for v in r.sensors)
    seqs = [r.seq for r in records]
    assert all(b > a for a, b in zip(seqs, seqs[1:], strict=False))
    times = [r.t_ns for r in records]
    assert times == sorted(times)


FLOWS = [
    ("cg2-18", "poll"),
    ("cg2-18", "stream"),
    ("cg2-22", "poll"),
    ("cg2-22", "stream"),
    ("cg3", "poll"),
    ("cg3", "stream"),
    ("cg3", "stream16"),
]


@pytest.mark.parametrize(("model", "mode"), FLOWS)
async def test_records_flow(model: str, mode: str) -> None:
    with emulated(model) as glove:
        async with driving(glove.path, mode=mode, rate_hz=100.0) as (driver, watch, records):
            got = await take(records, 25)
            stats = driver.stats
            assert driver.info.model == model
            assert driver.info.n_sensors == glove_model(model).n_sensors
            assert driver.info.hand == "right" and driver.info.connected
            assert watch.states[-1] is LinkState.STREAMING
            assert stats.frames >= 25 and stats.resyncs == 0 and stats.timeouts == 0
            emitted = [e.sensors for e in glove.emitted()]
        check_records(got, model, mode)
        # Every record delivered is one the glove sent, in order (nothing invented or reordered).
        positions = [emitted.index(r.sensors) for r in got]
        assert positions == sorted(positions)
        # seq gaps are exactly the records the driver counted as lost.
        assert got[-1].seq - got[0].seq + 1 - len(got) <= stats.dropped
        if mode != "poll":
            assert stats.dropped == 0  # a stream on an idle pty loses nothing
        assert watch.states[-1] is LinkState.CLOSED


async def test_disconnect_and_reconnect(tmp_path: Path) -> None:
    for model, mode in (("cg2-22", "poll"), ("cg2-18", "stream"), ("cg3", "stream16")):
        link = tmp_path / f"glove-{mode}"
        with emulated(model, link=link) as glove:
            async with driving(str(link), mode=mode) as (driver, watch, records):
                before = await take(records, 5)
                glove.disconnect()
                await watch.until(LinkState.DISCONNECTED)
                await asyncio.sleep(0.3)
                glove.reconnect()
                back_ns = time.time_ns()
                await watch.until(LinkState.STREAMING)
                after = await take(records, 5)
                while after[-1].t_ns < back_ns or len([r for r in after if r.t_ns > back_ns]) < 5:
                    after += await take(records, 1)
                stats = driver.stats
                assert stats.reconnects == 1
                # The outage shows as a seq gap of about the records its 0.3 s would hold.
                seqs = [r.seq for r in before + after]
                assert max(b - a for a, b in zip(seqs, seqs[1:], strict=False)) > 10
                assert stats.dropped >= 10
            check_records(before + after, model, mode)


async def test_probe_each_model() -> None:
    for model in ("cg2-18", "cg2-22", "cg3"):
        with emulated(model) as glove:
            info = await probe(glove.path)
        assert info.model == model
        assert info.n_sensors == glove_model(model).n_sensors
        assert info.status == 3 and info.hand == "right"
        assert "CyberGlove" in info.text and info.version


async def test_left_hand_glove() -> None:
    left = Subject.random(7, hand="left")
    with EmulatedGlove("cg2-22", left, motion=MotionGenerator(left, 7)) as glove:
        info = await probe(glove.path)
        async with driving(glove.path, mode="poll") as (driver, _, records):
            await take(records, 3)
            assert driver.info.hand == "left"
    assert info.hand == "left"


def test_unknown_emulator_model_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="cg4"):
        EmulatedGlove("cg4", SUBJECT)


async def test_probe_absent_port_and_silent_device(tmp_path: Path) -> None:
    with pytest.raises(DeviceInitError, match="cannot open"):
        await probe(str(tmp_path / "no-such-port"))
    # A pty nobody answers on: the emulator's pty before start().
    silent = EmulatedGlove("cg2-22", SUBJECT)
    try:
        with pytest.raises(DeviceTimeout):
            await probe(silent.path, timeout_s=0.2)
    finally:
        silent.close()


async def test_start_fails_cleanly_on_a_silent_device() -> None:
    silent = EmulatedGlove("cg2-22", SUBJECT)
    try:
        watch = Watch()
        driver = GloveDriver(silent.path, reply_timeout_s=0.2, on_state=watch)
        with pytest.raises(DeviceTimeout):
            await driver.start()
        assert watch.states[-1] is LinkState.CLOSED
    finally:
        silent.close()


async def test_wrong_model_and_mode_are_refused() -> None:
    with emulated("cg2-22") as glove:
        with pytest.raises(DeviceInitError, match="18 sensors"):
            await GloveDriver(glove.path, model="cg2-18").start()
        with pytest.raises(DeviceInitError, match="CyberGlove III"):
            await GloveDriver(glove.path, mode="stream16").start()
    with pytest.raises(DeviceInitError, match="unknown mode"):
        GloveDriver("/dev/null", mode="burst")


def test_probe_command_prints_json(capsys: pytest.CaptureFixture[str]) -> None:
    with emulated("cg3") as glove:
        assert cli_main(["probe", "--port", glove.path]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["model"] == "cg3" and out["sensors"] == 22 and out["hand"] == "right"
    assert out["status"] == 3 and out["version"] == "3.2"


def test_probe_command_absent_port(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert cli_main(["probe", "--port", str(tmp_path / "ttyNONE"), "--timeout", "0.2"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot open" in err[0]


def test_emulate_command_serves_until_sigint(tmp_path: Path) -> None:
    link = tmp_path / "cg"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "handeyed", "emulate", "--model", "cg2-18", "--link", str(link)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline().strip()
        assert link.is_symlink() and os.path.realpath(link) == line
        info = asyncio.run(probe(line))
        assert info.model == "cg2-18"
    finally:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    assert not link.exists()


def test_rate_helpers() -> None:
    # §5: about 135 Hz unfiltered and about 98 Hz filtered for 22 sensors at 115200.
    assert 130 < achievable_rate_hz(22, filtered=False) < 140
    assert 95 < achievable_rate_hz(22, filtered=True) < 100
    assert period_words(100.0) == (1152, 1)
    assert period_words(1.0) == (57600, 2)
    assert stream16_settings(120.0) == (4, 1)
    assert stream16_settings(90.0) == (3, 1)
    assert timecode_index("00:00:01:02:1S", 3) == (30 + 2) * 3 + 1


async def test_a_port_the_user_may_not_open_is_refused_at_once(monkeypatch) -> None:
    """Permission denied (a user outside dialout) cannot be made here, where tests run as root:
    the one thing mocked is the OS refusing the open."""
    import serial

    from handeyed.errors import DeviceUnsupported
    from handeyed.glove import serial_port

    def refuse(*args, **kwargs):
        raise serial.SerialException(13, "could not open port /dev/ttyUSB7: [Errno 13] Permission denied")

    monkeypatch.setattr(serial_port, "open_device", refuse)
    driver = GloveDriver("/dev/ttyUSB7")
    with pytest.raises(DeviceUnsupported, match="glove.port: permission denied.*dialout") as err:
        await driver.start(retry=True)  # not retried
    assert err.value.key == "glove.port"


async def test_a_port_refused_just_after_it_appeared_is_waited_for(monkeypatch, tmp_path) -> None:
    """A glove plugged in while the daemon waits: udev sets the node's group a moment after it
    appears, and an open in between is refused. That is retried, not final."""
    import serial

    from handeyed.errors import DeviceInitError
    from handeyed.glove import serial_port

    node = tmp_path / "ttyUSB0"
    node.touch()  # just made

    def refuse(*args, **kwargs):
        raise serial.SerialException(13, f"could not open port {node}: [Errno 13] Permission denied")

    monkeypatch.setattr(serial_port, "open_device", refuse)
    with pytest.raises(DeviceInitError, match="cannot open the serial port"):
        await GloveDriver(str(node)).start(retry=False)  # retryable: a retry=True start waits
    changed = node.stat().st_ctime
    assert serial_port._just_appeared(str(node), now=changed + 1.0)
    assert not serial_port._just_appeared(str(node), now=changed + serial_port.UDEV_GRACE_S + 1)


@pytest.mark.parametrize(("args", "key"), [
    (["--model", "cg2-18"], "glove.model"),
    (["--mode", "stream16"], "glove.mode"),
])  # fmt: skip
def test_a_glove_that_cannot_do_what_is_configured_exits_2_naming_the_key(tmp_path: Path, args, key) -> None:
    link = tmp_path / "glove"
    endpoint = f"tcp/127.0.0.1:{__import__('conftest').free_tcp_port()}"
    with emulated("cg2-22", link=link):
        out = subprocess.run(
            [sys.executable, "-m", "handeyed", "run", "--port", str(link), "--listen", endpoint, *args],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
    assert out.returncode == 2, out.stderr
    last = out.stderr.strip().splitlines()[-1]
    assert last.startswith("handeyed run: error:") and key in last and "Traceback" not in out.stderr


async def test_a_port_that_fails_under_a_write_is_a_lost_link_not_a_traceback(caplog) -> None:
    import logging
    import os as _os

    from handeyed.clock import SYSTEM_CLOCK
    from handeyed.glove.serial_port import SerialPort

    master, slave = _os.openpty()
    path = _os.ttyname(slave)
    caplog.set_level(logging.DEBUG)
    link = await SerialPort(path).open(lambda data, t_ns: None, SYSTEM_CLOCK)
    try:
        _os.close(master)  # the other end vanishes: the next write fails with EIO
        _os.close(slave)
        for _ in range(3):
            if link.lost.done():
                break
            with contextlib.suppress(Exception):
                link.write(b"G")
            await asyncio.sleep(0.05)
        await asyncio.wait_for(asyncio.shield(link.lost), 5)
    finally:
        link.close()
    assert "Traceback" not in caplog.text and not [r for r in caplog.records if r.exc_info]
    assert "port lost: [Errno 5] Input/output error" in caplog.text  # one line says why
