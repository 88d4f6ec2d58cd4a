"""Recording and replay: the live stream to a file and back onto Zenoh at recorded timing."""

import json
import subprocess
import sys
import threading

import pytest
from conftest import free_tcp_port
from daemon_harness import DaemonProcess

from handeyed.recording import RecordingError, RecordingReader, RecordingWriter
from handeyed.transport.session import open_client, subscribe


def test_writer_reader_round_trip_and_torn_tail(tmp_path):
    path = tmp_path / "r.jsonl"
    with RecordingWriter(path, source="test", keys=["handeyed/right/raw"]) as w:
        for i in range(5):
            w.write("raw", {"seq": i, "sensors": [1, 2]}, rx_ns=1000 + i)
    with open(path, "a") as f:
        f.write('{"stream": "raw", "rx_ns": 2000, "msg": {"seq"')  # killed mid-line
    reader = RecordingReader(path)
    msgs = list(reader)
    assert [m.msg["seq"] for m in msgs] == [0, 1, 2, 3, 4] and reader.torn == 1
    assert reader.header["keys"] == ["handeyed/right/raw"]


@pytest.mark.parametrize(
    ("content", "fragment"),
    [("", "not a handeyed recording"), ('{"format": "handeyed.recording", "version": 9}\n', "version"),
     ('{"format": "handeyed.recording", "version": 1}\nnot json\n{"stream": "raw"}\n', ":2:")],
)
def test_malformed_recordings_name_file_and_line(tmp_path, content, fragment):
    path = tmp_path / "r.jsonl"
    path.write_text(content)
    with pytest.raises(RecordingError, match=fragment):
        list(RecordingReader(path))


@pytest.mark.slow
def test_record_then_replay(zenoh_endpoint, tmp_path):
    out = tmp_path / "rec.jsonl"
    with DaemonProcess(zenoh_endpoint, "--emulate", "--profile-dir", str(tmp_path)) as daemon:
        rec = subprocess.run([sys.executable, "-m", "handeyed", "record", "-o", str(out),
                              "--connect", zenoh_endpoint, "--count", "60"],
                             capture_output=True, text=True, timeout=60)
        daemon.stop()
    assert rec.returncode == 0, rec.stderr
    msgs = list(RecordingReader(out))
    assert len(msgs) >= 60 and {m.stream for m in msgs} == {"raw", "joints"}

    # Replay onto a fresh endpoint; a subscriber sees the same raw records, in order.
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    replay = subprocess.Popen([sys.executable, "-m", "handeyed", "replay", str(out), "--listen",
                               endpoint, "--speed", "0.5", "--loop"], stderr=subprocess.PIPE, text=True)
    got: list[dict] = []
    done = threading.Event()

    def on_sample(payload):
        got.append(json.loads(payload))
        if len(got) >= 20:
            done.set()

    try:
        with open_client([endpoint], wait_s=20) as session:
            subscribe(session, "handeyed/right/raw", on_sample)
            assert done.wait(20)
    finally:
        replay.terminate()
        replay.communicate(timeout=10)
    recorded = [m.msg["seq"] for m in msgs if m.stream == "raw"]
    seqs = [m["seq"] for m in got]
    assert all(s in recorded for s in seqs)


@pytest.mark.slow
def test_replay_with_a_profile_publishes_joints_as_the_daemon_would(tmp_path):
    """--profile remaps the raw records through the daemon's own per-record path: angles within
    the ranges of motion, the clamped joints named, one payload shape for both."""
    import numpy as np

    from handeyed.hand import JOINT_LOWER, JOINT_NAMES, JOINT_UPPER
    from handeyed.profile.store import shipped_generic_path

    out = tmp_path / "rec.jsonl"
    with RecordingWriter(out, source="test", keys=["handeyed/right/raw"]) as w:
        for i in range(40):  # extreme counts, far past the generic map's range
            w.write("raw", {"seq": i, "t_ns": i * 10_000_000, "glove": "right",
                            "sensors": [255 if i % 2 else 1] * 22}, rx_ns=i * 10_000_000)  # fmt: skip
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    replay = subprocess.Popen([sys.executable, "-m", "handeyed", "replay", str(out), "--listen",
                               endpoint, "--loop", "--profile", str(shipped_generic_path("cg2-22"))],
                              stderr=subprocess.PIPE, text=True)  # fmt: skip
    got: list[dict] = []
    done = threading.Event()

    def on_sample(payload):
        got.append(json.loads(payload))
        if len(got) >= 10:
            done.set()

    try:
        with open_client([endpoint], wait_s=20) as session:
            subscribe(session, "handeyed/right/joints", on_sample)
            assert done.wait(20)
    finally:
        replay.terminate()
        replay.communicate(timeout=10)
    for msg in got:
        angles = np.array([msg["angles"][j] for j in JOINT_NAMES])
        assert ((angles >= JOINT_LOWER) & (angles <= JOINT_UPPER)).all()
    assert any(msg["clamped"] for msg in got)
