"""Calibration mode on a running daemon, and the closed-loop evaluation, end to end."""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys

import numpy as np
import pytest
from daemon_harness import (
    Collector,
    DaemonProcess,
    calibrate_on_daemon,
    client,
    gap_free,
    query,
    subscribe,
    wait_status,
)

from handeyed.calibration.session import Session
from handeyed.hand import JOINT_NAMES
from handeyed.profile.format import Profile

pytestmark = pytest.mark.slow
PREFIX = "handeyed/right"


def test_calibrate_fit_activate_while_streaming(zenoh_endpoint, tmp_path):
    cal = calibrate_on_daemon(zenoh_endpoint, tmp_path, "carol", "--quick", "--prompts",
                              str(tmp_path / "prompts"), timeout=240)  # fmt: skip
    run, samples, status = cal.run, cal.samples, cal.status
    assert "profile carol-" in run.stdout and "active calibration: carol-" in run.stdout
    profile = Profile.load(tmp_path / "carol.json")
    assert status["calibration"]["id"] == profile.id
    # The stream never stopped: gap-free across the whole session and the hot swap.
    assert gap_free(samples)
    ids = [s["calibration"] for s in samples]
    assert ids[0] == "generic-cg2-22" and ids[-1] == profile.id
    # The session is on disk, one capture per prompt, each with its image.
    sessions = list((tmp_path / "sessions").iterdir())
    stored = Session.open(sessions[0])
    caps = stored.captures()
    assert len(caps) == len(stored.poses) == 12
    assert all(c.image is not None and c.image.stat().st_size > 1000 for c in caps)
    assert (sessions[0] / "fit.png").stat().st_size > 1000
    assert len(list((tmp_path / "prompts").glob("*.png"))) == 12


BAD = [
    ("capture", b"{}", "no calibration session"),
    ("fit", b"{}", "no calibration session"),
    ("activate", b"{}", "nothing fitted"),
    ("start", b"{}", "'subject'"),
    ("start", b'{"subject": "../x"}', "'subject'"),
    ("start", b'{"subject": "x", "bogus": 1}', "unknown field"),
    ("start", b'{"subject": "x", "video": 1}', "'video' must be true or false"),
    ("start", b'{"subject": "x", "video": true, "quick": true}', "no 'quick' or 'resume'"),
    ("start", b'{"subject": "x", "video": true, "segments": 0}', "'segments' must be 1.."),
    ("start", b'{"subject": "x", "segments": 2}', "'segments' is for a video session"),
    ("start", b'{"subject": "x", "budget_s": 90}', "'budget_s' is for a video session"),
    ("start", b'{"subject": "x", "video": true, "budget_s": "90"}', "'budget_s' must be a number"),
    ("start", b'{"subject": "x", "video": true, "budget_s": true}', "'budget_s' must be a number"),
    ("start", b'{"subject": "x", "video": true, "budget_s": 4}', "in [5, 300], got 4"),
    ("start", b'{"subject": "x", "video": true, "budget_s": 1e9}', "in [5, 300]"),
    ("start", b"[1]", "JSON object"),
    ("start", b"\xff", "not JSON"),
    ("redo", b"{}", "'subject'"),
    ("redo", b'{"subject": "x", "bogus": 1}', "unknown field"),
    ("redo", b'{"subject": "x", "stills": "yes"}', "'stills' must be true or false"),
    ("redo", b'{"subject": "x", "timeout_s": 5}', 'only with "stills": true'),
    ("redo", b'{"subject": "x", "stills": true, "timeout_s": "5"}', "'timeout_s' must be"),
    ("redo", b'{"subject": "x", "hand_length_mm": 10}', "'hand_length_mm'"),
    ("redo", b'{"subject": "x"}', "no profile to re-don for 'x'"),
    ("redo", b"[1]", "JSON object"),
]


@pytest.mark.parametrize("budget", ["4", "301", "nan"])
def test_calibrate_budget_out_of_range_is_refused_naming_it(budget, capsys):
    from handeyed.cli import main

    assert main(["calibrate", "--subject", "x", "--budget", budget]) == 2
    err = capsys.readouterr().err
    assert "--budget" in err and "5..300 seconds" in err and err.count("\n") == 1


@pytest.mark.parametrize("other", ["--stills", "--quick", "--redo"])
@pytest.mark.parametrize("option", [("--segments", "2"), ("--budget", "90")])
def test_calibrate_segments_and_budget_are_only_for_the_video_session(other, option, capsys):
    from handeyed.cli import main

    assert main(["calibrate", "--subject", "x", other, *option]) == 2
    err = capsys.readouterr().err
    assert option[0] in err and "video session" in err and err.count("\n") == 1


def test_calibrate_refusals_and_resume(zenoh_endpoint, tmp_path):
    with DaemonProcess(zenoh_endpoint, "--emulate", "--profile-dir", str(tmp_path)) as daemon:
        with client(zenoh_endpoint) as session:
            wait_status(session, f"{PREFIX}/status", lambda s: s["state"] == "running")
            for verb, payload, fragment in BAD:
                replies = query(session, f"{PREFIX}/control/calibrate/{verb}", payload)
                assert replies[0][0] == "err", (verb, payload)
                assert fragment in replies[0][1]["error"], (verb, replies)
            started = query(session, f"{PREFIX}/control/calibrate/start", '{"subject": "dan", "quick": true}')
            assert started[0][0] == "ok" and started[0][1]["total"] == 12
            again = query(session, f"{PREFIX}/control/calibrate/start", '{"subject": "eve"}')
            assert again[0][0] == "err" and "cancel it first" in again[0][1]["error"]
            bad_capture = query(session, f"{PREFIX}/control/calibrate/capture", '{"pose": "nope"}')
            assert bad_capture[0][0] == "err" and "unknown pose" in bad_capture[0][1]["error"]
            for _ in range(2):
                got = query(session, f"{PREFIX}/control/calibrate/capture", "{}", timeout=60)
                assert got[0][0] == "ok", got
            assert query(session, f"{PREFIX}/control/calibrate/cancel")[0][0] == "ok"
            resumed = query(session, f"{PREFIX}/control/calibrate/start",
                            '{"subject": "dan", "quick": true, "resume": true}')  # fmt: skip
            assert resumed[0][0] == "ok" and len(resumed[0][1]["captured"]) == 2
            status = query(session, f"{PREFIX}/status")[0][1]
            assert status["calibration_mode"]["state"] == "capturing"
        code, err = daemon.stop()
    assert code == 0, err


def test_calibration_needs_a_writable_profile_dir(zenoh_endpoint):
    from handeyed.profile.store import shipped_dir

    with DaemonProcess(zenoh_endpoint, "--emulate", "--profile-dir", str(shipped_dir())) as daemon:
        with client(zenoh_endpoint) as session:
            wait_status(session, f"{PREFIX}/status", lambda s: s["state"] == "running")
            r = query(session, f"{PREFIX}/control/calibrate/start", '{"subject": "x"}')
            assert r[0][0] == "err" and "profile_dir" in r[0][1]["error"]
        daemon.stop()


def test_without_a_profile_dir_calibration_writes_to_the_state_directory(zenoh_endpoint, tmp_path):
    """The shipped configuration names no profile directory: calibration still starts, and its
    session and profile go to the state directory ($STATE_DIRECTORY under systemd)."""
    state = tmp_path / "state"
    with DaemonProcess(zenoh_endpoint, "--emulate", env={"STATE_DIRECTORY": str(state)}) as daemon:
        with client(zenoh_endpoint) as session:
            wait_status(session, f"{PREFIX}/status", lambda s: s["state"] == "running")
            r = query(session, f"{PREFIX}/control/calibrate/start", '{"subject": "x", "quick": true}')
            assert r[0][0] == "ok", r
            assert r[0][1]["session"].startswith(str(state / "sessions"))
            query(session, f"{PREFIX}/control/calibrate/cancel")
        daemon.stop()
    assert (state / "profiles").is_dir() and (state / "sessions" / "x" / "session.json").is_file()


def test_evaluate_small_run_writes_the_contract_json(tmp_path):
    out = tmp_path / "eval.json"
    subject = tmp_path / "s.toml"
    subject.write_text(subprocess.run([sys.executable, "-m", "handeyed", "subject", "new", "--seed", "5"],
                                      capture_output=True, text=True, check=True).stdout)
    run = subprocess.run(
        [sys.executable, "-m", "handeyed", "evaluate", "--subject", str(subject), "--stills", "--poses", "16",
         "--held-out", "60", "--seed", "2", "--json", str(out)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    data = json.loads(out.read_text())
    assert data["poses"] == 16 and data["held_out"] == 60 and data["subject"]
    assert set(data["models"]) == {"generic", "paper", "ridge", "poly", "best", "oracle"}
    for m in data["models"].values():
        assert set(m["rmse_deg"]) == {"flexion", "abduction", "thumb", "dip", "wrist", "all"}
        assert set(m["per_joint_deg"]) == set(JOINT_NAMES)
    assert set(data["vision"]["label_rmse_deg"]) >= {"flexion", "abduction", "thumb"}
    # The oracle (fitted on the truth) maps held-out poses well; that is the mapping's floor.
    assert data["models"]["oracle"]["rmse_deg"]["all"] < data["models"]["generic"]["rmse_deg"]["all"]
    assert "generic" in run.stdout and "oracle" in run.stdout


def test_quick_redo_refits_offsets_only(tmp_path):
    """The still re-don (``{"stills": true}``) on a daemon whose glove is the in-process one, run
    on a virtual-time loop: holds, frames, timeouts and the simulated user are all on virtual
    time, and worker threads take none, so the result does not depend on the machine's load."""
    from running_daemon import running

    from handeyed.clock import run_virtual
    from handeyed.profile.store import shipped_dir

    generic = json.loads((shipped_dir() / "generic.json").read_text())
    # A profile whose flexion offsets are wrong by 8° (as after re-donning the glove).
    flexion = [f"{f}_{j}" for f in ("index", "middle", "ring", "pinky") for j in ("mcp", "pip")]
    shifted = json.loads(json.dumps(generic))
    shifted["id"] = "frank-1"
    for joint in flexion:
        shifted["joints"][joint]["intercept"] -= 0.14
    (tmp_path / "frank.json").write_text(json.dumps(shifted))

    async def redo() -> tuple[dict, str]:
        async with running(tmp_path, "", glove='interface = "virtual"',
                           calibration='active = "frank"\nwatch = false') as (daemon, _):  # fmt: skip
            await asyncio.sleep(1.0)  # a second of free motion first, as a person would
            body = b'{"subject": "frank", "stills": true}'
            reply = await daemon.control.handle("calibrate/redo", body)
            return reply, daemon.status()["calibration"]["id"]

    out, active = run_virtual(redo())
    assert out["mode"] == "stills" and out["id"].startswith("frank-redo-") and active == out["id"]
    after = Profile.load(tmp_path / "frank.json")
    assert after.id == out["id"]
    assert len(Session.open(out["session"]).captures()) == 2  # both poses, at the first attempt
    before = Profile.from_dict(shifted)
    moved = [j for j in flexion if j in out["shifts_deg"]]
    assert len(moved) >= 4, out["shifts_deg"]  # the flat side view measures most flexion joints
    residual = []
    for joint in flexion:
        j_after, j_before = after.joints[joint], before.joints[joint]
        assert j_after.coef == j_before.coef and j_after.gain == j_before.gain  # slopes kept
        truth = generic["joints"][joint]["intercept"]
        if joint in moved:  # one capture: back to within its label noise (a few degrees)
            assert abs(j_after.intercept - truth) < 0.8 * abs(j_before.intercept - truth), joint
            residual.append(abs(j_after.intercept - truth))
        else:
            assert j_after.intercept == j_before.intercept, joint
    # On average the 8° offset error is mostly gone.
    assert np.mean(residual) < 0.5 * 0.14


def test_a_video_redo_on_a_running_daemon_brings_the_offsets_back(zenoh_endpoint, tmp_path):
    """``calibrate --redo`` is the video re-don: the emulated subject has put the glove on again
    (every sensor's zero moved by a draw of the real spread between wearings) and follows the
    re-don's guided motion, within its 10 s script; only the offsets of its profile move, and
    the held-out error falls back toward what the profile did before the re-donning, while the
    stream goes on gap-free.

    Real time (the live camera and its worker threads): the synthetic camera renders on this
    machine's CPU, so how many frames are labelled depends on the load, and the wall time the
    user spends (printed) is not asserted; the same script's user time is checked exactly on
    virtual time by ``evaluate`` (test_video)."""
    import re

    from handeyed.calibration.motion import REDO_BUDGET_S, redo_script, script_duration_s
    from handeyed.emulator.subject import Subject
    from handeyed.evaluate import held_out_score
    from handeyed.gloves import GLOVE_MODELS
    from handeyed.profile.store import shipped_generic_path
    from handeyed.synthetic.redon import redonned

    # The generic map is fitted to the average subject: it is that subject's calibration.
    subject = Subject.default()
    again = redonned(subject, np.random.default_rng([1, 0x4ED0]))
    (tmp_path / "again.toml").write_text(again.to_toml())
    calibrated = {**json.loads(shipped_generic_path("cg2-22").read_text()), "id": "rita-1"}
    (tmp_path / "rita.json").write_text(json.dumps(calibrated))
    joints = Collector()
    cli = [sys.executable, "-m", "handeyed", "calibrate", "--subject", "rita", "--redo",
           "--connect", zenoh_endpoint]  # fmt: skip
    with DaemonProcess(zenoh_endpoint, "--emulate", str(tmp_path / "again.toml"),
                       "--profile-dir", str(tmp_path), "--profile", "rita") as daemon:  # fmt: skip
        with client(zenoh_endpoint) as session:
            wait_status(session, f"{PREFIX}/status", lambda s: s["state"] == "running")
            subscribe(session, f"{PREFIX}/joints", joints)
            run = subprocess.run(cli, capture_output=True, text=True, timeout=120)
            assert run.returncode == 0, run.stdout + run.stderr
            samples = joints.wait_for(lambda s: s[-1]["calibration"].startswith("rita-redo-"))
            # --stills asks for the still re-don: its hold timeout goes along (and is checked)
            stills = subprocess.run([*cli, "--stills", "--timeout", "500"], capture_output=True,
                                    text=True, timeout=60)  # fmt: skip
        code, err = daemon.stop()
    assert code == 0, err
    assert stills.returncode == 2 and "'timeout_s' must be" in stills.stderr, stills.stderr
    assert "hold a flat hand" in stills.stdout
    out = run.stdout
    assert out.count("  now: re-don:") == len(redo_script())
    assert "active calibration: rita-redo-" in out
    done = re.search(r"([0-9.]+) s of guided motion in ([0-9.]+) s \(budget 10 s\)", out)
    assert done is not None, out
    motion_s, user_time_s = float(done[1]), float(done[2])
    assert motion_s == script_duration_s(redo_script()) <= REDO_BUDGET_S  # no repeat past it
    assert user_time_s >= motion_s  # wall time: measured 8.2-9.1 s here, 11 s beside 2 CPU hogs
    assert "labels per joint" in out and "index_mcp" in out
    # The stream never stopped, and switched to the re-donned profile.
    assert gap_free(samples)
    ids = [s["calibration"] for s in samples]
    assert ids[0] == "rita-1" and ids[-1].startswith("rita-redo-")
    # The session is stored like any video session's, one segment per motion.
    stored = Session.open(next((tmp_path / "sessions").glob("rita-redo-*")))
    segments = stored.segments()
    assert stored.is_video
    assert [s.segment["name"] for s in segments] == [s.name for s in redo_script()]
    assert all(s.frames and len(s.t_ns) and s.images for s in segments)
    # Only the offsets were refitted.
    after, before = Profile.load(tmp_path / "rita.json"), Profile.from_dict(calibrated)
    assert after.id.startswith("rita-redo-")
    for joint, mapped in after.joints.items():
        assert mapped.coef == before.joints[joint].coef and mapped.gain == before.joints[joint].gain
    glove = GLOVE_MODELS["cg2-22"]
    stale = held_out_score(before, again, glove, 300, 0)["rmse_deg"]
    redone = held_out_score(after, again, glove, 300, 0)["rmse_deg"]
    # RMS over held-out poses, 14 runs on this 2-core VM at load 5-8 (10-50 frames labelled):
    # stale all 3.5°, flexion 4.5°; re-donned all 1.3-2.2°, flexion 1.0-1.9° (one run beside two
    # CPU hogs, a handful of frames: all 3.6°); before the re-donning all 1.0°, flexion 0.9°.
    # Abduction is not bounded: paired at an unknown latency during the fast spreads, a few
    # frames move it either way (1.9-4.0° against 2.9° stale).
    assert redone["flexion"] <= 0.5 * stale["flexion"], (redone, stale)
    assert redone["all"] <= 0.75 * stale["all"], (redone, stale)


def test_the_guidance_line_names_the_least_certain_labelled_joints_and_the_unlabelled_apart():
    """What ``calibrate`` prints once the script is played: the least certain joints the
    session labelled (a part can sharpen them), and apart the ones nothing played labels (they
    keep the population's spread: no part can help them)."""
    from handeyed.commands.calibrate import _guidance_line

    progress = {"judging_s": 0.34, "remaining": ["curl-ulnar#again", "spread#again-2"],
                "uncertainty_deg": {"thumb_tm_flex": 13.8, "ring_pip": 0.7, "pinky_mcp": 0.9,
                                    "index_mcp": 0.3, "middle_mcp": 0.2},
                "labels": {"ring_pip": {"count": 50}, "pinky_mcp": {"count": 9},
                           "index_mcp": {"count": 100}, "middle_mcp": {"count": 3}}}  # fmt: skip
    assert _guidance_line(progress) == (
        "    guidance: the session so far fitted in 0.34 s; least certain pinky_mcp ±0.9°, "
        "ring_pip ±0.7°, index_mcp ±0.3°; 2 part(s) to play again; not labelled by what was "
        "played: thumb_tm_flex")
