"""Test harness: a real ``handeyed run --emulate`` process and a Zenoh client beside it."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from handeyed.transport.session import Session, get, open_client, subscribe

__all__ = ["CalibrationRun", "Collector", "DaemonProcess", "calibrate_on_daemon", "client",
           "copy_profile", "gap_free", "query", "subscribe", "wait_status"]


class Collector:
    """Collects JSON samples from one key on Zenoh's thread (copy only, never block); give it
    to ``subscribe(session, key, collector)``."""

    def __init__(self) -> None:
        self.samples: list[dict] = []
        self.lock = threading.Lock()
        self.arrived = threading.Condition(self.lock)

    def __call__(self, payload: bytes) -> None:
        msg = json.loads(payload)
        msg["_rx_ns"] = time.time_ns()
        with self.arrived:
            self.samples.append(msg)
            self.arrived.notify_all()

    def wait_for(self, predicate, timeout: float = 10.0) -> list[dict]:
        deadline = time.monotonic() + timeout
        with self.arrived:
            while not predicate(self.samples):
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"condition not met within {timeout} s; {len(self.samples)} samples")
                self.arrived.wait(left)
            return list(self.samples)

    def count(self) -> int:
        with self.lock:
            return len(self.samples)


class DaemonProcess:
    """``handeyed run`` in a subprocess, listening on ``endpoint`` (None: where its config
    says); stops it on exit."""

    def __init__(self, endpoint: str | None, *args: str, env: dict[str, str] | None = None) -> None:
        self.endpoint = endpoint
        self.args = [*(["--listen", endpoint] if endpoint else []), *args]
        self.env = {**os.environ, **(env or {})}
        self.proc: subprocess.Popen[str] | None = None

    def __enter__(self) -> DaemonProcess:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "handeyed", "run", *self.args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=self.env,
        )
        return self

    def signal(self, sig: int) -> None:
        assert self.proc is not None
        self.proc.send_signal(sig)

    def stop(self, timeout: float = 10.0) -> tuple[int, str]:
        assert self.proc is not None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            _, err = self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            _, err = self.proc.communicate()
        return self.proc.returncode, err

    def __exit__(self, *exc: object) -> None:
        self.stop()


def gap_free(samples: list[dict]) -> bool:
    """True when the ``seq`` of consecutive messages never skips or repeats."""
    seqs = [s["seq"] for s in samples]
    return all(b == a + 1 for a, b in zip(seqs, seqs[1:], strict=False))


def query(session: Session, key: str, payload: bytes | str | None = None, timeout: float = 5.0):
    """``[("ok"|"err", decoded JSON)]`` for a get on ``key``."""
    return [("ok" if ok else "err", json.loads(body)) for ok, body in get(session, key, payload, timeout=timeout)]


def wait_status(session: Session, key: str, predicate, timeout: float = 20.0) -> dict:
    """Poll the status queryable until ``predicate(status)`` holds."""
    deadline = time.monotonic() + timeout
    last = None
    while time.monotonic() < deadline:
        replies = query(session, key, timeout=1.0)
        if replies and replies[0][0] == "ok":
            last = replies[0][1]
            if predicate(last):
                return last
        time.sleep(0.05)
    raise AssertionError(f"status never satisfied the condition; last: {last}")


def client(endpoint: str, timeout: float = 30.0) -> Session:
    """A client session to the daemon, retrying while the daemon starts up."""
    return open_client([endpoint], wait_s=timeout)


def copy_profile(src: Path, dst: Path, **changes: object) -> dict:
    data = json.loads(src.read_text())
    data.update(changes)
    tmp = dst.with_suffix(".tmp")
    tmp.write_text(json.dumps(data))
    os.replace(tmp, dst)
    return data


@dataclass
class CalibrationRun:
    """What :func:`calibrate_on_daemon` saw: the ``calibrate`` command's result, every joints
    sample until the subject's new profile streamed, and the daemon's status then."""

    run: subprocess.CompletedProcess[str]
    samples: list[dict]
    status: dict


def calibrate_on_daemon(endpoint: str, profile_dir: Path, subject: str, *args: str,
                        prefix: str = "handeyed/right", timeout: float = 300) -> CalibrationRun:  # fmt: skip
    """``handeyed calibrate --subject SUBJECT *args`` against a ``handeyed run --emulate`` on
    ``endpoint`` keeping its profiles in ``profile_dir``, with a subscriber on the joints
    throughout; the command must succeed and the daemon stop cleanly (asserted)."""
    joints = Collector()
    with DaemonProcess(endpoint, "--emulate", "--profile-dir", str(profile_dir)) as daemon:
        with client(endpoint) as session:
            wait_status(session, f"{prefix}/status", lambda s: s["state"] == "running")
            subscribe(session, f"{prefix}/joints", joints)
            run = subprocess.run(
                [sys.executable, "-m", "handeyed", "calibrate", "--subject", subject, *args,
                 "--connect", endpoint],
                capture_output=True, text=True, timeout=timeout,
            )  # fmt: skip
            assert run.returncode == 0, run.stdout + run.stderr
            samples = joints.wait_for(lambda s: s[-1]["calibration"].startswith(f"{subject}-"))
            status = query(session, f"{prefix}/status")[0][1]
        code, err = daemon.stop()
    assert code == 0, err
    return CalibrationRun(run, samples, status)
