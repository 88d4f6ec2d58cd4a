"""The operator's commands against a live daemon: status, profile, reload, gain, calibrate
--cancel; the endpoint from the daemon's own config; the glove found without --glove; the
active profile surviving a restart."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from conftest import free_tcp_port
from daemon_harness import (
    Collector,
    DaemonProcess,
    client,
    copy_profile,
    query,
    subscribe,
    wait_status,
)

from handeyed.profile.store import shipped_dir

pytestmark = pytest.mark.slow


def cli(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "handeyed", *args], capture_output=True,
                          text=True, timeout=timeout)  # fmt: skip


def running(endpoint: str, prefix: str = "handeyed/right") -> dict:
    with client(endpoint) as session:
        return wait_status(session, f"{prefix}/status", lambda s: s["state"] == "running" and s["frames"] > 5)


def test_operator_commands_against_a_live_daemon(zenoh_endpoint, tmp_path):
    copy_profile(shipped_dir() / "generic.json", tmp_path / "bob.json", id="bob-1")
    at = ["--connect", zenoh_endpoint]
    with DaemonProcess(zenoh_endpoint, "--emulate", "--profile-dir", str(tmp_path)) as daemon:
        running(zenoh_endpoint)
        out = cli("status", *at)
        assert out.returncode == 0, out.stderr
        assert "handeyed/right: running" in out.stdout and "generic-cg2-22" in out.stdout
        status = json.loads(cli("status", "--json", *at).stdout)
        assert status["glove"]["model"] == "cg2-22" and status["outputs"]["zenoh"]["alive"]

        switched = cli("profile", "bob", *at)
        assert switched.returncode == 0 and "bob-1" in switched.stdout, switched.stderr
        missing = cli("profile", "nobody", *at)
        assert missing.returncode == 2
        assert len(missing.stderr.strip().splitlines()) == 1 and "no such profile" in missing.stderr
        assert cli("reload", *at).returncode == 0

        trimmed = cli("gain", "index_mcp", "1.5", "--save", *at)
        assert trimmed.returncode == 0 and "(saved)" in trimmed.stdout, trimmed.stderr
        assert json.loads((tmp_path / "bob.json").read_text())["joints"]["index_mcp"]["gain"] == 1.5
        bad = cli("gain", "index_mcp", "-3", *at)
        assert bad.returncode == 2 and "'gain' must be" in bad.stderr

        cancelled = cli("calibrate", "--cancel", *at)
        assert cancelled.returncode == 0 and "(none open)" in cancelled.stdout, cancelled.stderr
        code, err = daemon.stop()
    assert code == 0, err


def test_the_active_profile_survives_a_restart_until_the_config_changes(zenoh_endpoint, tmp_path):
    copy_profile(shipped_dir() / "generic.json", tmp_path / "alice.json", id="alice-1")
    with DaemonProcess(zenoh_endpoint, "--emulate", "--profile-dir", str(tmp_path)) as daemon:
        running(zenoh_endpoint)
        with client(zenoh_endpoint) as session:
            assert query(session, "handeyed/right/control/profile", '{"name": "alice"}')[0][0] == "ok"
        daemon.stop()
    assert (tmp_path / ".handeyed-active").exists()
    with DaemonProcess(zenoh_endpoint, "--emulate", "--profile-dir", str(tmp_path)) as daemon:
        cal = running(zenoh_endpoint)["calibration"]
        assert (cal["name"], cal["id"]) == ("alice", "alice-1")
        assert cal["source"].startswith("remembered")
        daemon.stop()
    # an explicit choice in the config (or on the command line) wins over the remembered one
    with DaemonProcess(zenoh_endpoint, "--emulate", "--profile-dir", str(tmp_path),
                       "--profile", "generic") as daemon:  # fmt: skip
        cal = running(zenoh_endpoint)["calibration"]
        assert (cal["name"], cal["source"]) == ("generic", "config (command line)")
        daemon.stop()


def test_client_commands_find_the_daemon_from_its_config_and_a_left_glove_by_itself(
    zenoh_endpoint, tmp_path
):
    subject = tmp_path / "left.toml"
    made = cli("subject", "new", "--seed", "7", "--hand", "left")
    subject.write_text(made.stdout)
    config = tmp_path / "handeyed.toml"
    config.write_text(f'[zenoh]\nlisten = ["{zenoh_endpoint}"]\n')
    with DaemonProcess(zenoh_endpoint, "--emulate", str(subject), "--config", str(config),
                       "--profile-dir", str(tmp_path)) as daemon:  # fmt: skip
        running(zenoh_endpoint, "handeyed/left")
        # no --connect, no --glove: the endpoint is the config's, the glove the one serving
        out = cli("watch", "--config", str(config), "--count", "3", "--plain", "--timeout", "30")
        assert out.returncode == 0, out.stderr
        lines = [json.loads(line) for line in out.stdout.splitlines()]
        assert len(lines) == 3 and {m["glove"] for m in lines} == {"left"}
        status = cli("status", "--config", str(config))
        assert "handeyed/left: running" in status.stdout, status.stderr
        daemon.stop()


def test_two_gloves_need_two_listen_ports_and_a_client_of_one_sees_both(zenoh_endpoint, tmp_path):
    """The template unit's two instances: a second daemon on the first one's port exits 2
    naming zenoh.listen; on its own port, connected to the first, both gloves reach a client of
    the first."""
    subject = tmp_path / "left.toml"
    subject.write_text(cli("subject", "new", "--seed", "7", "--hand", "left").stdout)
    with DaemonProcess(zenoh_endpoint, "--emulate") as right:
        running(zenoh_endpoint)
        with DaemonProcess(zenoh_endpoint, "--emulate", str(subject)) as clash:
            clash.proc.wait(timeout=30.0)  # it exits by itself
            code, err = clash.stop()
        assert code == 2 and "zenoh.listen:" in err and "is in use" in err, err
        second = f"tcp/127.0.0.1:{free_tcp_port()}"
        config = tmp_path / "left-daemon.toml"
        config.write_text(f'[zenoh]\nconnect = ["{zenoh_endpoint}"]\n')
        with DaemonProcess(second, "--emulate", str(subject), "--config", str(config)) as left:
            gloves = Collector()
            with client(zenoh_endpoint) as session:
                subscribe(session, "handeyed/*/joints", gloves)
                gloves.wait_for(lambda got: {m["glove"] for m in got} == {"left", "right"}, timeout=30)
            left.stop()
        right.stop()


def test_a_client_with_no_daemon_gives_up_with_one_line(zenoh_endpoint):
    out = cli("status", "--connect", zenoh_endpoint, "--wait", "1")
    assert out.returncode == 1
    assert len(out.stderr.strip().splitlines()) <= 2 and "Traceback" not in out.stderr


def test_ctrl_c_in_calibrate_ends_the_session_and_a_new_one_starts_at_once(zenoh_endpoint, tmp_path):
    import signal

    at = ["--connect", zenoh_endpoint]
    with DaemonProcess(zenoh_endpoint, "--emulate", "--profile-dir", str(tmp_path)) as daemon:
        running(zenoh_endpoint)
        proc = subprocess.Popen([sys.executable, "-m", "handeyed", "calibrate", "--subject", "eve",
                                 "--quick", *at], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)  # fmt: skip
        assert proc.stdout is not None
        for line in proc.stdout:  # the first prompt is up: a capture is under way
            if line.startswith("[1/"):
                break
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
        assert proc.returncode == 130 and "cancelled" in err, err
        with client(zenoh_endpoint) as session:
            state = query(session, "handeyed/right/status")[0][1]["calibration_mode"]["state"]
            assert state == "idle"
            again = query(session, "handeyed/right/control/calibrate/start", '{"subject": "eve"}')
            assert again[0][0] == "ok", again
            # A second terminal's calibrate is refused and leaves eve's session alone.
            other = cli("calibrate", "--subject", "bob", *at)
            assert other.returncode == 2 and "cancel it first" in other.stderr, other.stderr
            mode = query(session, "handeyed/right/status")[0][1]["calibration_mode"]
            assert (mode["state"], mode["subject"]) == ("capturing", "eve")
            query(session, "handeyed/right/control/calibrate/cancel")
        code, err = daemon.stop()
    assert code == 0, err
