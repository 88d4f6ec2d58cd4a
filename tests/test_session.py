"""Calibration session storage: append-only, durable before acknowledged, resumable."""

import json
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from handeyed.calibration.session import Session
from handeyed.errors import SessionError
from handeyed.hand import SENSORS_22
from handeyed.records import CapturePose

POSES = [CapturePose("flat", "back", {"index_mcp": 0.0}), CapturePose("fist", "side_radial", {"index_mcp": 1.5})]


def new_session(path):
    return Session.create(path, subject="alice", glove={"model": "cg2-22", "sensors": list(SENSORS_22),
                          "hand": "right", "bits": 8}, camera={"source": "synthetic"}, poses=POSES)


def add(session, pose="flat", n=5, png=b"\x89PNG fake"):
    sensors = np.full((n, 22), 100) + np.arange(n)[:, None]
    return session.add_capture(pose=pose, view="back", t_ns=list(range(n)), seq=list(range(n)),
                               sensors=sensors, frame_t_ns=3, png=png,
                               vision={"angles": {"index_mcp": 0.1, "bogus": 1.0},
                                       "confidence": {"index_mcp": 0.9},
                                       "unmeasured": {"index_abd": "side view"}},
                               truth={"index_mcp": 0.12})


def test_round_trip(tmp_path):
    s = new_session(tmp_path / "s")
    add(s, "flat")
    add(s, "fist", png=None)
    s2 = Session.open(tmp_path / "s")
    caps = s2.captures()
    assert [c.pose for c in caps] == ["flat", "fist"] and [c.index for c in caps] == [1, 2]
    assert caps[0].sensors.shape == (5, 22) and caps[0].counts[0] == pytest.approx(102.0)
    assert caps[0].angles == {"index_mcp": 0.1}  # unknown joints dropped on read
    assert caps[0].unmeasured == {"index_abd": "side view"}
    assert caps[0].image is not None and caps[0].image.read_bytes() == b"\x89PNG fake"
    assert caps[1].image is None
    assert s2.captured_poses() == {"flat", "fist"}
    assert [p.name for p in s2.poses] == ["flat", "fist"]
    counts, angles, conf = s2.label_arrays()
    assert counts.shape == (2, 22) and np.isnan(angles[:, 1]).all()
    assert angles[0, 5] == pytest.approx(0.1) and conf[0, 5] == pytest.approx(0.9)
    _, truth, _ = s2.label_arrays(use_truth=True)
    assert truth[0, 5] == pytest.approx(0.12)


def test_refuses_bad_input(tmp_path):
    s = new_session(tmp_path / "s")
    with pytest.raises(SessionError, match="already exists"):
        new_session(tmp_path / "s")
    with pytest.raises(SessionError, match=r"\(n, 22\)"):
        s.add_capture(pose="flat", view="back", t_ns=[1], seq=[1], sensors=np.zeros((1, 18)),
                      frame_t_ns=None, vision={})
    with pytest.raises(SessionError, match="same length"):
        s.add_capture(pose="flat", view="back", t_ns=[1, 2], seq=[1], sensors=np.zeros((2, 22)),
                      frame_t_ns=None, vision={})
    assert s.captures() == []


@pytest.mark.parametrize(
    ("content", "fragment"),
    [(None, "no such file"), ("{", "unreadable"), ('{"format": "x"}', "format"),
     ('{"format": "handeyed.session", "version": 7}', "version")],
)
def test_open_errors_name_the_file(tmp_path, content, fragment):
    d = tmp_path / "s"
    d.mkdir()
    if content is not None:
        (d / "session.json").write_text(content)
    with pytest.raises(SessionError, match=fragment) as info:
        Session.open(d)
    assert "session.json" in str(info.value)


def test_damaged_capture_is_reported(tmp_path):
    s = new_session(tmp_path / "s")
    d = add(s)
    (d / "capture.json").write_text("{not json")
    with pytest.raises(SessionError, match="capture.json"):
        Session.open(tmp_path / "s").captures()


WRITER = textwrap.dedent(
    """
    import sys, numpy as np
    from handeyed.calibration.session import Session
    s = Session.open(sys.argv[1], for_writing=True)
    i = 0
    while True:
        s.add_capture(pose=f"p{i}", view="back", t_ns=[1, 2], seq=[1, 2],
                      sensors=np.full((2, 22), 7), frame_t_ns=1, vision={"angles": {}},
                      png=b"x" * 200_000)
        print(f"ack p{i}", flush=True)
        i += 1
    """
)


def test_kill_9_loses_no_acknowledged_capture(tmp_path):
    d = tmp_path / "s"
    new_session(d)
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(d)], stdout=subprocess.PIPE, text=True)
    acked = []
    try:
        while len(acked) < 15:
            line = proc.stdout.readline()
            assert line, "writer died"
            acked.append(line.split()[1])
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        proc.stdout.close()
    session = Session.open(d, for_writing=True)  # resume: drops any partial write
    stored = [c.pose for c in session.captures()]
    assert stored[: len(acked)] == acked  # every acknowledged capture is there, in order
    assert not [p for p in (d / "captures").iterdir() if p.name.startswith(".partial-")]
    # And the session can go on from where it stopped.
    add(session, "after")
    assert session.captures()[-1].pose == "after"
    json.loads((d / "session.json").read_text())
