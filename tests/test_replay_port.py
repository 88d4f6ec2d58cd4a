"""The replay port: a recording's raw records played back as a glove through the real driver."""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest

from handeyed.clock import run_virtual
from handeyed.errors import SessionError
from handeyed.glove import GloveDriver
from handeyed.glove.replay import ReplayPort
from handeyed.hand import SENSORS_22
from handeyed.recording import RecordingWriter

T0 = 1_700_000_000_000_000_000


def write_recording(path: Path, seqs: list[int], *, period_ns: int = 10_000_000,
                    n: int = 22, counts=None, glove: str = "right") -> list[tuple[int, ...]]:  # fmt: skip
    """A recording of raw records numbered ``seqs`` (gaps are records the recorder lost)."""
    rows = []
    with RecordingWriter(path, source="test", keys=[f"handeyed/{glove}/raw"]) as w:
        for s in seqs:
            sensors = counts(s) if counts else tuple(1 + (s * 7 + i) % 250 for i in range(n))
            rows.append(sensors)
            msg = {"seq": s, "t_ns": T0 + s * period_ns, "glove": glove, "sensors": list(sensors),
                   "device_ticks": None, "status": None}  # fmt: skip
            w.write("raw", msg, T0 + s * period_ns + 500_000)
    return rows


def replay(path: Path, n: int, **driver_kw) -> tuple[list, GloveDriver]:
    async def main():
        loop = asyncio.get_running_loop()
        port = ReplayPort(path)
        driver = GloveDriver(port, clock=loop.clock, **driver_kw)
        await driver.start()
        it = driver.records()
        got = [await anext(it) for _ in range(n)]
        await driver.close()
        assert port.glove is None  # the driver released the replayed glove with its port
        return got, driver

    return run_virtual(main())


def test_a_stream_replay_sends_every_record_once_at_recorded_timing(tmp_path):
    seqs = [*range(0, 40), *range(43, 80)]  # the recorder lost three records
    rows = write_recording(tmp_path / "run.jsonl", seqs)
    got, driver = replay(tmp_path / "run.jsonl", len(seqs), mode="stream")
    assert [r.sensors for r in got] == rows
    assert driver.info.n_sensors == 22 and driver.info.sensors == SENSORS_22
    # seq starts at 0 on the live link; its gaps are the recording's, exactly
    assert [r.seq for r in got] == [s - seqs[0] for s in seqs]
    assert driver.stats.dropped == 3
    assert {b.t_ns - a.t_ns for a, b in zip(got, got[1:], strict=False) if b.seq == a.seq + 1} == {10_000_000}


def test_a_polled_replay_answers_with_the_newest_record_due(tmp_path):
    rows = write_recording(tmp_path / "run.jsonl", list(range(100)), period_ns=20_000_000)
    got, _ = replay(tmp_path / "run.jsonl", 20, mode="poll", rate_hz=100.0)
    # polled twice as fast as recorded: each recorded record answers two polls
    assert [r.sensors for r in got[:20]] == [rows[k // 2] for k in range(20)]


def test_a_left_hand_18_sensor_recording_probes_as_such(tmp_path):
    write_recording(tmp_path / "left.jsonl", list(range(10)), n=18, glove="left")
    got, driver = replay(tmp_path / "left.jsonl", 5, mode="stream")
    assert driver.info.model == "cg2-18" and driver.info.hand == "left"
    assert all(len(r.sensors) == 18 for r in got)


def test_bad_recordings_are_refused_before_anything_starts(tmp_path):
    with pytest.raises(SessionError, match="no such file"):
        ReplayPort(tmp_path / "missing.jsonl")
    empty = tmp_path / "joints-only.jsonl"
    with RecordingWriter(empty, source="t", keys=[]) as w:
        w.write("joints", {"seq": 0, "angles": {}})
    with pytest.raises(SessionError, match="no raw records"):
        ReplayPort(empty)
    write_recording(tmp_path / "cg3.jsonl", [0, 1], counts=lambda s: (4000,) * 22)
    with pytest.raises(SessionError, match="12-bit"):
        ReplayPort(tmp_path / "cg3.jsonl")
    write_recording(tmp_path / "odd.jsonl", [0, 1], n=5)
    with pytest.raises(SessionError, match="18 or 22 sensors"):
        ReplayPort(tmp_path / "odd.jsonl")


async def test_run_replay_plays_a_recording_through_the_live_pipeline(tmp_path):
    """``handeyed run --replay``: the daemon reads the recording as its glove; every output gets
    the recorded records, with the recorded gaps and nothing else lost."""
    import argparse
    import asyncio

    import sinks_for_tests
    from conftest import free_tcp_port

    from handeyed.commands.run import build_config, register
    from handeyed.compose import build_daemon

    seqs = [*range(0, 120), *range(125, 300)]
    write_recording(tmp_path / "run.jsonl", seqs)
    (tmp_path / "handeyed.toml").write_text(
        '[outputs.counting]\nsink = "sinks_for_tests:CountingSink"\n'
    )
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    args = parser.parse_args([
        "run", "--config", str(tmp_path / "handeyed.toml"), "--replay", str(tmp_path / "run.jsonl"),
        "--listen", f"tcp/127.0.0.1:{free_tcp_port()}", "--profile-dir", str(tmp_path), "--no-filter",
    ])  # fmt: skip
    config = build_config(args)
    assert (config.glove.interface, config.glove.mode) == ("replay", "stream")
    sinks_for_tests.MADE.clear()
    daemon = build_daemon(config, install_signal_handlers=False)
    run = asyncio.create_task(daemon.run())
    try:
        await asyncio.wait_for(daemon.started.wait(), 20)
        deadline = asyncio.get_running_loop().time() + 20
        while daemon.counters.frames < len(seqs):
            assert asyncio.get_running_loop().time() < deadline
            await asyncio.sleep(0.05)
        assert daemon.glove_info.model == "cg2-22"
        assert daemon.status()["dropped"] == 5
    finally:
        daemon.request_exit()
        await asyncio.wait_for(run, 15)
    counting = sinks_for_tests.MADE[0]
    # every recorded record, once, at its recorded place (seq starts at 0 on the live link)
    assert counting.samples == counting.raws == [s - seqs[0] for s in seqs]


def test_a_looping_replay_goes_round_without_a_gap(tmp_path):
    write_recording(tmp_path / "loop.jsonl", list(range(10)))

    async def main():
        loop = asyncio.get_running_loop()
        port = ReplayPort(tmp_path / "loop.jsonl", loop=True)
        driver = GloveDriver(port, clock=loop.clock, mode="stream")
        await driver.start()
        it = driver.records()
        got = [await anext(it) for _ in range(35)]
        await driver.close()
        port.close()
        return got, driver.stats.dropped

    got, dropped = run_virtual(main())
    assert [r.seq for r in got] == list(range(35)) and dropped == 0


def test_a_recording_whose_seq_restarts_replays_in_file_order(tmp_path):
    """A recorder that saw the daemon restart has seq going back to 0: it just follows on."""
    rows = write_recording(tmp_path / "a.jsonl", [*range(100, 110), *range(0, 10)])
    got, driver = replay(tmp_path / "a.jsonl", 20, mode="stream")
    assert [r.sensors for r in got] == rows
    assert [r.seq for r in got] == list(range(20)) and driver.stats.dropped == 0
