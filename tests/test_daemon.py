"""End to end: ``handeyed run --emulate`` in its own process, a Zenoh subscriber in this one.

Everything is real: the emulated glove on a pty, the serial driver, the pipeline, Zenoh on
loopback. Assertions are on behaviour (gap-free seq, schemas, replies), never on speed.
"""

from __future__ import annotations

import json
import math
import signal
import time

import pytest
from daemon_harness import (
    Collector,
    DaemonProcess,
    client,
    copy_profile,
    gap_free,
    query,
    subscribe,
    wait_status,
)

from handeyed.hand import JOINT_LOWER, JOINT_NAMES, JOINT_UPPER
from handeyed.profile.store import shipped_dir

pytestmark = pytest.mark.slow

PREFIX = "handeyed/right"
MARGIN_RAD = math.radians(25)  # angles from an uncalibrated (generic) map may overshoot a little


def test_streams_calibrated_angles(zenoh_endpoint, tmp_path):
    joints, raw = Collector(), Collector()
    with DaemonProcess(zenoh_endpoint, "--emulate", "--profile-dir", str(tmp_path)) as daemon:
        with client(zenoh_endpoint) as session:
            status = wait_status(session, f"{PREFIX}/status", lambda s: s["state"] == "running")
            subscribe(session, f"{PREFIX}/joints", joints)
            subscribe(session, f"{PREFIX}/raw", raw)
            samples = joints.wait_for(lambda s: len(s) >= 150, timeout=20)
            raw.wait_for(lambda s: len(s) >= 50, timeout=10)
            status = query(session, f"{PREFIX}/status")[0][1]
            calibration = query(session, f"{PREFIX}/calibration")[0][1]
        code, err = daemon.stop()
    assert code == 0, err

    # Schema of every joints message (DESIGN §4.2).
    for msg in samples:
        assert set(msg) >= {"seq", "t_ns", "glove", "calibration", "filtered", "angles"}
        assert msg["glove"] == "right" and msg["filtered"] is True
        assert list(msg["angles"]) == list(JOINT_NAMES)
        for i, name in enumerate(JOINT_NAMES):
            value = msg["angles"][name]
            assert isinstance(value, float) and math.isfinite(value), name
            assert JOINT_LOWER[i] - MARGIN_RAD <= value <= JOINT_UPPER[i] + MARGIN_RAD, (name, value)
    # Gap-free sequence numbers from a healthy glove, and the glove's nominal rate.
    assert gap_free(samples)
    span_s = (samples[-1]["t_ns"] - samples[0]["t_ns"]) / 1e9
    rate = (len(samples) - 1) / span_s
    assert 70 <= rate <= 130, rate
    # Raw messages carry the sensors in record order.
    rmsg = raw.samples[-1]
    assert len(rmsg["sensors"]) == 22 and all(1 <= v <= 255 for v in rmsg["sensors"])
    assert {"seq", "t_ns", "glove", "device_ticks", "status"} <= set(rmsg)
    # status and calibration queryables.
    assert status["glove"]["n_sensors"] == 22 and status["frames"] > 0 and status["dropped"] == 0
    assert status["calibration"]["id"] == samples[-1]["calibration"]
    assert calibration["format"] == "handeyed.calibration"


def test_hot_reload_good_and_bad_files_without_losing_records(zenoh_endpoint, tmp_path):
    generic = shipped_dir() / "generic.json"
    copy_profile(generic, tmp_path / "alice.json", id="alice-v1", subject="alice")
    joints = Collector()
    with DaemonProcess(zenoh_endpoint, "--emulate", "--profile-dir", str(tmp_path),
                       "--profile", "alice") as daemon:
        with client(zenoh_endpoint) as session:
            wait_status(session, f"{PREFIX}/status", lambda s: s["state"] == "running")
            subscribe(session, f"{PREFIX}/joints", joints)
            joints.wait_for(lambda s: len(s) >= 20 and s[-1]["calibration"] == "alice-v1")

            # A good new version is picked up from the directory watch.
            copy_profile(generic, tmp_path / "alice.json", id="alice-v2", subject="alice")
            joints.wait_for(lambda s: s[-1]["calibration"] == "alice-v2", timeout=10)

            # A bad file is refused; the old profile stays; the reason is in status.
            (tmp_path / "alice.json").write_text('{"format": "handeyed.calibration", "version": 99}')
            st = wait_status(session, f"{PREFIX}/status",
                             lambda s: (s["calibration"].get("last_error") or "") != "")
            assert st["calibration"]["id"] == "alice-v2" and "alice.json" in st["calibration"]["last_error"]
            n = joints.count()
            joints.wait_for(lambda s: len(s) >= n + 20)

            # SIGHUP after a fix reloads too.
            copy_profile(generic, tmp_path / "alice.json", id="alice-v3", subject="alice")
            daemon.signal(signal.SIGHUP)
            samples = joints.wait_for(lambda s: s[-1]["calibration"] == "alice-v3", timeout=10)
            # Switching profile by name; paths are refused.
            copy_profile(generic, tmp_path / "bob.json", id="bob-v1", subject="bob")
            ok = query(session, f"{PREFIX}/control/profile", json.dumps({"name": "bob"}))
            assert ok[0][0] == "ok" and ok[0][1]["active"]["id"] == "bob-v1"
            bad = query(session, f"{PREFIX}/control/profile", json.dumps({"name": "../bob"}))
            assert bad[0][0] == "err"
            samples = joints.wait_for(lambda s: s[-1]["calibration"] == "bob-v1", timeout=10)
        code, err = daemon.stop()
    assert code == 0, err
    assert gap_free(samples), "a reload lost or duplicated a record"
    ids = [s["calibration"] for s in samples]
    # Each message says which profile produced it, and they change in order.
    order = [ids[0]] + [b for a, b in zip(ids, ids[1:], strict=False) if a != b]
    assert order == ["alice-v1", "alice-v2", "alice-v3", "bob-v1"]


BAD_CONTROL = [
    ("control/gain", b""),
    ("control/gain", b"\xff\xfe"),
    ("control/gain", b"[]"),
    ("control/gain", b'{"joint": "index_mcp"}'),
    ("control/gain", b'{"joint": "nope", "gain": 1.0}'),
    ("control/gain", b'{"joint": "index_mcp", "gain": "2"}'),
    ("control/gain", b'{"joint": "index_mcp", "gain": -1}'),
    ("control/gain", b'{"joint": "index_mcp", "gain": 1e309}'),
    ("control/gain", b'{"joint": "index_mcp", "gain": 1.0, "extra": 1}'),
    ("control/profile", b'{"name": "/etc/passwd"}'),
    ("control/profile", b'{"name": 3}'),
    ("control/profile", b'{"name": "does-not-exist"}'),
    ("control/profile", b"null"),
    ("control/reload", b'{"unexpected": true}'),
]


def test_control_payloads(zenoh_endpoint, tmp_path):
    joints = Collector()
    with DaemonProcess(zenoh_endpoint, "--emulate", "--profile-dir", str(tmp_path)) as daemon:
        with client(zenoh_endpoint) as session:
            wait_status(session, f"{PREFIX}/status", lambda s: s["state"] == "running")
            subscribe(session, f"{PREFIX}/joints", joints)
            for verb, payload in BAD_CONTROL:
                replies = query(session, f"{PREFIX}/{verb}", payload)
                assert len(replies) == 1 and replies[0][0] == "err", (verb, payload, replies)
                assert replies[0][1]["error"], (verb, payload)
            # A good gain applies live.
            before = joints.wait_for(lambda s: len(s) >= 5)[-1]
            ok = query(session, f"{PREFIX}/control/gain", b'{"joint": "index_mcp", "gain": 2.0}')
            assert ok == [("ok", {"ok": True, "joint": "index_mcp", "gain": 2.0, "saved": False})]
            status = query(session, f"{PREFIX}/status")[0][1]
            assert status["gains"]["index_mcp"] == 2.0
            assert query(session, f"{PREFIX}/control/reload")[0][0] == "ok"
            n = joints.count()
            joints.wait_for(lambda s: len(s) >= n + 20)  # still streaming after all of it
            assert before["seq"] < joints.samples[-1]["seq"]
        code, err = daemon.stop()
    assert code == 0, err
    assert "Traceback" not in err


def test_sigterm_stops_within_two_seconds(zenoh_endpoint, tmp_path):
    with DaemonProcess(zenoh_endpoint, "--emulate", "--profile-dir", str(tmp_path)) as daemon:
        with client(zenoh_endpoint) as session:
            wait_status(session, f"{PREFIX}/status", lambda s: s["state"] == "running")
        t0 = time.monotonic()
        code, err = daemon.stop(timeout=10)
        elapsed = time.monotonic() - t0
    assert code == 0, err
    assert elapsed < 2.0 + 1.0, elapsed  # 2 s target, with slack for a loaded CI machine


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["--config", "/nonexistent/handeyed.toml"], "no such file"),
        (["--rate", "5000"], "glove.rate_hz"),
        (["--listen", "not-an-endpoint"], "zenoh.listen"),
        (["--profile", "../../etc/passwd"], "calibration.active"),
        (["--listen", "tcp/0.0.0.0:0"], "non-loopback"),
    ],
)
def test_config_errors_exit_2(zenoh_endpoint, args, fragment):
    with DaemonProcess(zenoh_endpoint, "--emulate", *args) as daemon:
        code, err = daemon.stop(timeout=20) if daemon.proc.wait(timeout=20) is not None else (None, "")
    assert code == 2, err
    assert fragment in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1, err
