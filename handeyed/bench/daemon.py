"""Bench section ``daemon``: the streaming daemon's figures (DESIGN §7), each beside a baseline.

* end-to-end latency: glove record (``t_ns``, last byte read) → subscriber callback in another
  process, at 100 Hz, beside a raw TCP loopback socket carrying the same rate and size;
* the per-record pipeline (parse + map + Kalman + encode) on one core, beside the same work done
  the plain way (a per-joint Python loop and filterpy's ``KalmanFilter``);
* the Kalman step and the mapper (from :mod:`handeyed.bench.filter_bench`);
* daemon CPU at 100 Hz with filtering, beside a plain blocking pyserial poll loop on the same
  emulated glove;
* poll period jitter at 100 Hz, beside that pyserial loop's;
* calibration reload latency (file replaced → first record with the new profile) and records
  lost during reloads, beside watchfiles' own notification latency;
* daemon memory (RSS) in steady state, and RSS growth over many records in-process.

The emulated glove paces its bytes like a 115200-baud line with the glove's sampling time, so
no figure here is one a real glove would not allow.
"""

from __future__ import annotations

import asyncio
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import textwrap
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from handeyed.bench import Figure, Report, median, percentile
from handeyed.procstat import cpu_s as _cpu_s
from handeyed.procstat import rss_mb as _rss_mb

if TYPE_CHECKING:
    from handeyed.records import RawRecord

RATE_HZ = 100.0
LATENCY_S = float(os.environ.get("HANDEYED_BENCH_SECONDS", "8"))
STRESS_RECORDS = int(os.environ.get("HANDEYED_BENCH_RECORDS", "200000"))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _client(endpoint: str, timeout: float = 30.0):  # -> zenoh.Session
    from handeyed.transport.session import open_client

    return open_client([endpoint], wait_s=timeout)


def _status(session, prefix: str) -> dict | None:
    from handeyed.transport.session import get

    for ok, payload in get(session, f"{prefix}/status", timeout=2.0):
        if ok:
            return json.loads(payload)
    return None


def _wait_running(session, prefix: str, timeout: float = 30.0) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        st = _status(session, prefix)
        if st and st.get("state") == "running" and st.get("frames", 0) > 10:
            return st
        time.sleep(0.1)
    raise RuntimeError("the daemon did not start streaming")


class _Joints:
    """Subscriber callback: copy what is needed, nothing else (Zenoh's thread)."""

    def __init__(self) -> None:
        self.rows: list[tuple[int, int, int, str]] = []  # rx_ns, t_ns, seq, calibration
        self.lock = threading.Lock()

    def __call__(self, payload: bytes) -> None:
        rx = time.time_ns()
        msg = json.loads(payload)
        with self.lock:
            self.rows.append((rx, msg["t_ns"], msg["seq"], msg["calibration"]))

    def snapshot(self) -> list[tuple[int, int, int, str]]:
        with self.lock:
            return list(self.rows)


def _write_profile(src: dict, path: Path, profile_id: str) -> None:
    data = dict(src, id=profile_id)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data))
    os.replace(tmp, path)


# --- end to end ----------------------------------------------------------------------------------


def _daemon_run(report: Report) -> dict[str, Figure]:
    from handeyed.profile.store import shipped_dir
    from handeyed.transport.session import subscribe

    port = _free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    prefix = "handeyed/right"
    figures: dict[str, Figure] = {}
    with tempfile.TemporaryDirectory(prefix="handeyed-bench-") as tmp:
        profile_dir = Path(tmp)
        generic = json.loads((shipped_dir() / "generic.json").read_text())
        _write_profile(generic, profile_dir / "bench.json", "bench-0")
        cmd = [
            sys.executable,
            "-m",
            "handeyed",
            "run",
            "--emulate",
            "--listen",
            endpoint,
            "--profile-dir",
            str(profile_dir),
            "--profile",
            "bench",
            "--rate",
            str(RATE_HZ),
        ]
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            session = _client(endpoint)
            try:
                joints = _Joints()
                _wait_running(session, prefix)
                subscribe(session, f"{prefix}/joints", joints)
                time.sleep(1.0)  # warm-up, discarded
                start = len(joints.snapshot())
                report(f"  end-to-end latency at {RATE_HZ:.0f} Hz for {LATENCY_S:.0f} s …")
                cpu0, t0 = _cpu_s(proc.pid), time.monotonic()
                time.sleep(LATENCY_S)
                cpu1, t1 = _cpu_s(proc.pid), time.monotonic()
                rows = joints.snapshot()[start:]
                rss = _rss_mb(proc.pid)
                lat_ms = [(rx - t) / 1e6 for rx, t, _, _ in rows]
                periods_ms = np.diff([t for _, t, _, _ in rows]) / 1e6
                figures["latency_record_to_subscriber_p50"] = Figure(
                    percentile(lat_ms, 50), "ms", target="<= 1 ms"
                )
                figures["latency_record_to_subscriber_p99"] = Figure(
                    percentile(lat_ms, 99), "ms", target="<= 3 ms"
                )
                figures["received_rate"] = Figure(
                    (len(rows) - 1) / max(1e-9, (rows[-1][1] - rows[0][1]) / 1e9),
                    "Hz",
                    note=f"{len(rows)} records",
                )
                jitter = np.abs(periods_ms - 1000.0 / RATE_HZ)
                figures["poll_period_jitter_p99"] = Figure(
                    float(np.percentile(jitter, 99)),
                    "ms",
                    target="<= 1 ms",
                    note="|period - 10 ms| of t_ns at the subscriber; includes the emulator",
                )
                figures["daemon_cpu_with_emulator"] = Figure(
                    100.0 * (cpu1 - cpu0) / (t1 - t0),
                    "% core",
                    note="the emulated glove runs inside this process; see daemon_cpu",
                )
                figures["daemon_rss"] = Figure(
                    rss, "MB", target="<= 120 MB", note="with the emulated glove in-process"
                )

                # Reloads: replace the file, time until the first record with the new id.
                report("  reload latency (10 profile replaces) …")
                reload_ms = []
                seq_before = joints.snapshot()[-1][2]
                for i in range(1, 11):
                    new_id = f"bench-{i}"
                    n0 = len(joints.snapshot())
                    t_write = time.time_ns()
                    _write_profile(generic, profile_dir / "bench.json", new_id)
                    deadline = time.monotonic() + 5.0
                    seen = None
                    while time.monotonic() < deadline and seen is None:
                        time.sleep(0.002)
                        for rx, _, _, cal in joints.snapshot()[n0:]:
                            if cal == new_id:
                                seen = rx
                                break
                    if seen is not None:
                        reload_ms.append((seen - t_write) / 1e6)
                    time.sleep(0.2)
                rows = [r for r in joints.snapshot() if r[2] >= seq_before]
                seqs = [r[2] for r in rows]
                lost = sum(b - a - 1 for a, b in zip(seqs, seqs[1:], strict=False) if b > a + 1)
                figures["reload_file_to_first_record_p50"] = Figure(
                    percentile(reload_ms, 50),
                    "ms",
                    baseline=_watchfiles_latency_ms(),
                    target="<= 100 ms",
                    note=f"{len(reload_ms)}/10 seen; baseline: watchfiles' "
                    "own notification latency (directory watch, 20 ms debounce)",
                )
                figures["reload_file_to_first_record_max"] = Figure(
                    max(reload_ms) if reload_ms else float("nan"), "ms", target="<= 100 ms"
                )
                figures["records_lost_during_reloads"] = Figure(float(lost), "records", target="0")
            finally:
                session.close()
        finally:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.communicate()
    tcp = _tcp_baseline(report)
    figures["latency_record_to_subscriber_p50"] = _with_baseline(
        figures["latency_record_to_subscriber_p50"], tcp, 50
    )
    figures["latency_record_to_subscriber_p99"] = _with_baseline(
        figures["latency_record_to_subscriber_p99"], tcp, 99
    )
    return figures


def _with_baseline(fig: Figure, samples: list[float], q: float) -> Figure:
    return Figure(
        fig.value,
        fig.unit,
        baseline=percentile(samples, q),
        target=fig.target,
        note="baseline: a raw TCP loopback socket between two processes, same rate "
        "and payload size",
    )


_TCP_SENDER = """
import json, socket, sys, time
s = socket.create_connection(("127.0.0.1", int(sys.argv[1])))
s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
period, n = 1.0 / float(sys.argv[2]), int(sys.argv[3])
t0 = time.monotonic()
pad = "x" * 900
for k in range(n):
    while time.monotonic() < t0 + k * period:
        time.sleep(max(0.0, t0 + k * period - time.monotonic()))
    line = json.dumps({"t_ns": time.time_ns(), "pad": pad}) + "\\n"
    s.sendall(line.encode())
s.close()
"""


def _tcp_baseline(report: Report) -> list[float]:
    """One-way latency (ms) of newline-delimited JSON over raw TCP loopback, two processes."""
    report("  baseline: raw TCP loopback at the same rate …")
    n = int(LATENCY_S * RATE_HZ)
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen(1)
        port = server.getsockname()[1]
        proc = subprocess.Popen(
            [sys.executable, "-c", _TCP_SENDER, str(port), str(RATE_HZ), str(n)]
        )
        conn, _ = server.accept()
        samples: list[float] = []
        with conn, conn.makefile("rb") as f:
            for line in f:
                rx = time.time_ns()
                samples.append((rx - json.loads(line)["t_ns"]) / 1e6)
        proc.wait(timeout=30)
    return samples[int(RATE_HZ) :]  # drop the first second


def _watchfiles_latency_ms() -> float:
    """Median time from ``os.replace`` to watchfiles' notification, same debounce as the daemon."""
    import watchfiles

    async def measure() -> list[float]:
        out: list[float] = []
        with tempfile.TemporaryDirectory() as tmp:
            stop = asyncio.Event()
            path = Path(tmp) / "p.json"
            path.write_text("{}")
            marks: list[int] = []

            async def writer() -> None:
                await asyncio.sleep(0.3)
                for i in range(10):
                    marks.append(time.time_ns())
                    tmpfile = Path(tmp) / f".p{i}.tmp"
                    tmpfile.write_text(json.dumps({"i": i}))
                    os.replace(tmpfile, path)
                    await asyncio.sleep(0.2)
                stop.set()

            task = asyncio.create_task(writer())
            async for _ in watchfiles.awatch(
                tmp, debounce=20, step=10, stop_event=stop, recursive=False
            ):
                if marks and len(out) < len(marks):
                    out.append((time.time_ns() - marks[len(out)]) / 1e6)
            await task
        return out

    samples = asyncio.run(measure())
    return median(samples) if samples else float("nan")


# --- CPU against a plain pyserial loop ------------------------------------------------------------


def _poll_loop(setup: str, on_reply: str, finish: str) -> str:
    """A script: a blocking pyserial G-poll loop at a fixed rate (argv: port, rate Hz,
    seconds), running ``setup`` before the port opens, ``on_reply`` after each reply (``rec``
    its bytes, ``k`` its slot) and ``finish`` at the end. The bench's loops differ only there."""
    return f"""import serial, sys, time
port, rate, seconds = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
{setup}
s = serial.Serial(port, 115200, timeout=0.2)
period = 1.0 / rate
t0 = time.monotonic(); k = 0
while time.monotonic() - t0 < seconds:
    due = t0 + k * period
    delay = due - time.monotonic()
    if delay > 0:
        time.sleep(delay)
    s.write(b"G")
    rec = s.read(24)
{textwrap.indent(on_reply, "    ")}
    k += 1
{finish}
"""


# The baseline: polls and reads, nothing more; prints the reply stamps (for its jitter).
_PYSERIAL_LOOP = _poll_loop(
    "stamps = []", "stamps.append(time.time_ns())", "import json\nprint(json.dumps(stamps))"
)

# The same loop doing, per record, the least the daemon must: the daemon's own Pipeline (map,
# Kalman, clamp) and JSON encoder, and a Zenoh put to a subscriber ("pipeline"); or only the
# put, of the first record's payload again ("put"). No asyncio, no status, no sinks: the floors
# under any Python design of the daemon, and under any design that publishes each record over
# Zenoh from Python. argv after the loop's: endpoint, key, mode.
_FLOOR_LOOP = _poll_loop(
    """from handeyed.filtering import JointKalman
from handeyed.gloves import GLOVE_MODELS
from handeyed.hand import JOINT_NAMES
from handeyed.pipeline import Pipeline
from handeyed.profile.mapper import Mapper
from handeyed.profile.store import ProfileStore
from handeyed.records import RawRecord
from handeyed.transport.payloads import JointsEncoder
from handeyed.transport.session import open_session, session_config, stream_publisher
endpoint, key, mode = sys.argv[4], sys.argv[5], sys.argv[6]
sensors = tuple(GLOVE_MODELS["cg2-22"].sensors)
profile, _ = ProfileStore(None, "cg2-22").load("generic")
kalman = JointKalman(len(JOINT_NAMES), 1.0 / rate, 50.0, 1e-4)
pipe = Pipeline(Mapper.from_profile(profile, sensors), kalman, "right")
encoder = JointsEncoder("right")
session = open_session(session_config("peer", listen=[endpoint]))
pub = stream_publisher(session, key)
payload = None
print("ready", flush=True)
sys.stdin.readline()  # the bench's subscriber is there""",
    """if len(rec) == 24:
    if payload is None or mode == "pipeline":
        record = RawRecord(k, time.time_ns(), tuple(rec[1:23]))
        payload = encoder.encode(pipe.process(record))
    pub.put(payload)""",
    'print("done", flush=True)\nsession.close()',
)


_IDLE_LOOP = """
import asyncio, sys, time
from handeyed.transport.session import open_session, session_config
async def main():
    session = open_session(session_config("peer", listen=[sys.argv[1]]))
    loop = asyncio.get_running_loop()
    t0 = loop.time(); c0 = time.process_time(); n = int(float(sys.argv[2]) * 100)
    for k in range(n):
        await asyncio.sleep(max(0.0, t0 + k * 0.01 - loop.time()))
    print(100.0 * (time.process_time() - c0) / (loop.time() - t0))
    session.close()
asyncio.run(main())
"""


def _start_floor(mode: str, link: str, run_s: str) -> tuple[subprocess.Popen[str], str]:
    """A :data:`_FLOOR_LOOP` in ``mode`` on the emulated glove at ``link``, its Zenoh session
    listening (returned) and waiting for a line on stdin once a subscriber is there."""
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    proc = subprocess.Popen(
        [sys.executable, "-c", _FLOOR_LOOP, link, str(RATE_HZ), run_s, endpoint,
         "bench/floor/joints", mode],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    assert proc.stdout is not None
    if proc.stdout.readline().strip() != "ready":
        proc.kill()
        raise RuntimeError(f"the {mode} floor loop did not start")
    return proc, endpoint


def _idle_floor_cpu(seconds: float) -> float:
    """CPU % of an asyncio loop waking at 100 Hz with an open Zenoh session, doing nothing."""
    out = subprocess.run(
        [sys.executable, "-c", _IDLE_LOOP, f"tcp/127.0.0.1:{_free_port()}", str(seconds)],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    return float(out.stdout.strip().splitlines()[-1])


def _emulator(link: str) -> subprocess.Popen[str]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "handeyed", "emulate", "--model", "cg2-22", "--link", link],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    assert proc.stdout is not None
    proc.stdout.readline()  # the pty path: it is serving
    return proc


def _stop(proc: subprocess.Popen[str]) -> None:
    proc.send_signal(signal.SIGTERM)
    try:
        proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()


class _Counter:
    """A subscriber callback that counts what it got (on Zenoh's thread)."""

    def __init__(self) -> None:
        self.n = 0

    def __call__(self, payload: bytes) -> None:
        self.n += 1


def _cpu_over(pids: tuple[int, ...], seconds: float) -> tuple[float, ...]:
    """Each of ``pids``' CPU over the same ``seconds`` after a settling second, % of a core."""
    time.sleep(1.0)
    cpu0, t0 = [_cpu_s(p) for p in pids], time.monotonic()
    time.sleep(seconds)
    cpu1, t1 = [_cpu_s(p) for p in pids], time.monotonic()
    return tuple(100.0 * (b - a) / (t1 - t0) for a, b in zip(cpu0, cpu1, strict=True))


def _cpu_against_pyserial(report: Report) -> dict[str, Figure]:
    """The daemon, the bare pyserial loop and the floor loops (:data:`_FLOOR_LOOP`), each on its
    own emulated glove, measured over the same seconds (so a busy machine weighs on all
    alike)."""
    from handeyed.transport.session import subscribe

    seconds = max(4.0, LATENCY_S)
    with tempfile.TemporaryDirectory(prefix="handeyed-bench-") as tmp:
        names = ("glove", "glove-baseline", "glove-floor", "glove-put")
        links = [str(Path(tmp) / name) for name in names]
        report(f"  daemon CPU at {RATE_HZ:.0f} Hz beside a bare pyserial poll loop and the two "
               f"floor loops, each on its own emulated glove, over the same {seconds:.0f} s "
               "windows …")  # fmt: skip
        emulators = [_emulator(link) for link in links]
        procs: list[subprocess.Popen[str]] = []
        try:
            endpoint = f"tcp/127.0.0.1:{_free_port()}"
            daemon = subprocess.Popen(
                [sys.executable, "-m", "handeyed", "run", "--port", links[0], "--listen",
                 endpoint, "--rate", str(RATE_HZ)],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                text=True,
            )  # fmt: skip
            procs.append(daemon)
            run_s = str(2 * seconds + 3.0)
            floors = {mode: _start_floor(mode, link, run_s)
                      for mode, link in (("pipeline", links[2]), ("put", links[3]))}  # fmt: skip
            procs += [proc for proc, _ in floors.values()]
            session = _client(endpoint)
            floor_sessions = [_client(ep) for _, ep in floors.values()]
            try:
                _wait_running(session, "handeyed/right")
                floor_got = [_Counter() for _ in floors]
                subs = [subscribe(fs, "bench/floor/joints", got)
                        for fs, got in zip(floor_sessions, floor_got, strict=True)]  # fmt: skip
                for proc, _ in floors.values():
                    assert proc.stdin is not None
                    proc.stdin.write("go\n")
                    proc.stdin.flush()
                loop = subprocess.Popen(
                    [sys.executable, "-c", _PYSERIAL_LOOP, links[1], str(RATE_HZ), run_s],
                    stdout=subprocess.PIPE,
                    text=True,
                )  # fmt: skip
                procs.append(loop)
                # An engine's usual use: one subscriber, on the joints.
                joints = _Counter()
                subs.append(subscribe(session, "handeyed/right/joints", joints))
                pipeline_proc, put_proc = (proc for proc, _ in floors.values())
                daemon_cpu, loop_cpu, floor_cpu, put_cpu = _cpu_over(
                    (daemon.pid, loop.pid, pipeline_proc.pid, put_proc.pid), seconds
                )
                report("  … and with every stream subscribed (joints, raw, pose) …")
                others = _Counter()
                subs += [subscribe(session, f"handeyed/right/{k}", others)
                         for k in ("raw", "pose")]  # fmt: skip
                all_cpu, loop_cpu2 = _cpu_over((daemon.pid, loop.pid), seconds)
                rss = _rss_mb(daemon.pid)
                if not (joints.n and others.n and all(got.n for got in floor_got)):
                    raise RuntimeError("the bench's subscribers received nothing")
                for sub in subs:
                    sub.undeclare()
            finally:
                for zs in (session, *floor_sessions):
                    zs.close()
            out, _ = loop.communicate(timeout=30)
            for proc, _ in floors.values():
                proc.communicate(timeout=30)
        finally:
            daemon.send_signal(signal.SIGTERM)
            for proc in procs:
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
            for emu in emulators:
                _stop(emu)
        stamps = np.asarray(json.loads(out))
        loop_jitter = np.abs(np.diff(stamps) / 1e6 - 1000.0 / RATE_HZ)
    return {
        "daemon_cpu": Figure(
            daemon_cpu,
            "% core",
            baseline=loop_cpu,
            target="<= 3 %, <= 2x baseline",
            note="daemon with Kalman, one subscriber on the joints; baseline: a bare "
            "pyserial G-poll loop that does nothing with the records",
        ),
        "pipeline_loop_cpu": Figure(
            floor_cpu,
            "% core",
            baseline=loop_cpu,
            note="the floor: the bare loop plus, per record, the daemon's pipeline (map, "
            "Kalman, clamp), its JSON encoder and a Zenoh put to a subscriber; no asyncio",
        ),
        "put_loop_cpu": Figure(
            put_cpu,
            "% core",
            baseline=loop_cpu,
            note="the bare loop plus only the Zenoh put of a joints payload per record (no "
            "computation): the floor under publishing each record from Python",
        ),
        "daemon_cpu_every_stream": Figure(
            all_cpu,
            "% core",
            baseline=loop_cpu2,
            note="the same daemon with subscribers on joints, raw and pose",
        ),
        "daemon_rss_steady": Figure(rss, "MB", target="<= 120 MB"),
        "idle_loop_with_zenoh_cpu": Figure(
            _idle_floor_cpu(seconds),
            "% core",
            note="an asyncio loop waking at 100 Hz with an open Zenoh session and no work: "
            "the floor under daemon_cpu on this machine",
        ),
        "pyserial_loop_period_jitter_p99": Figure(
            float(np.percentile(loop_jitter, 99)),
            "ms",
            note="the baseline for poll_period_jitter_p99",
        ),
    }


# --- in-process pipeline -------------------------------------------------------------------------


def _records_bytes(n: int) -> tuple[bytes, np.ndarray]:
    """An 8-bit ``S`` stream of ``n`` records (22 sensors) from the average subject's motion."""
    from handeyed.emulator.subject import Subject
    from handeyed.gloves import GLOVE_MODELS
    from handeyed.poses import random_poses
    from handeyed.protocol.device import encode_record8

    subject = Subject.default()
    model = GLOVE_MODELS["cg2-22"]
    rng = np.random.default_rng(0)
    counts = subject.sensor_counts(random_poses(rng, n, subject=subject), model, rng)
    return b"".join(encode_record8("S", row.tolist()) for row in counts), counts


def parsed_records(data: bytes, limit: int) -> Iterator[RawRecord]:
    """The records of an ``S`` stream (:func:`_records_bytes`), parsed as the driver does, so
    that the parse is part of a per-record cost."""
    from handeyed.protocol.commands import StartStream
    from handeyed.protocol.host import NEED_DATA, HostCodec
    from handeyed.records import RawRecord

    codec = HostCodec(n_sensors=22)
    codec.send(StartStream())
    codec.receive_data(data, 0)
    done = 0
    while done < limit:
        ev = codec.next_event()
        if ev is NEED_DATA:
            return
        if isinstance(ev, RawRecord):
            done += 1
            yield ev


def _pipeline_figures(report: Report) -> dict[str, Figure]:
    from handeyed.filtering import JointKalman, reference_filter
    from handeyed.hand import JOINT_NAMES, SENSORS_22
    from handeyed.pipeline import Pipeline
    from handeyed.profile.mapper import Mapper
    from handeyed.profile.store import ProfileStore
    from handeyed.transport.payloads import JointsEncoder, encode_raw

    n = 20000
    report(f"  pipeline: parse + map + Kalman + encode, {n} records …")
    data, _ = _records_bytes(n)
    profile, _ = ProfileStore(None, "cg2-22").load("generic")

    def parsed(limit: int) -> Iterator[RawRecord]:
        return parsed_records(data, limit)

    def ours() -> float:
        mapper = Mapper.from_profile(profile, SENSORS_22)
        pipe = Pipeline(mapper, JointKalman(len(JOINT_NAMES), 0.01, 50.0, 1e-4), "right")
        encoder = JointsEncoder("right")
        t0 = time.perf_counter_ns()
        done = 0
        for ev in parsed(n):
            encoder.encode(pipe.process(ev))  # what the Zenoh sink publishes for each record
            encode_raw(ev, "right")
            done += 1
        return (time.perf_counter_ns() - t0) / 1e3 / done

    def plain() -> float:
        kf = reference_filter(len(JOINT_NAMES), 0.01, 50.0, 1e-4)
        joints = [(j, profile.joints.get(j)) for j in JOINT_NAMES]
        index = {s: i for i, s in enumerate(SENSORS_22)}
        from handeyed.profile.format import expand_features

        t0 = time.perf_counter_ns()
        done = 0
        for ev in parsed(4000):
            angles = []
            for _, jm in joints:
                if jm is None or not jm.sensors:  # the 22-sensor generic profile maps every joint
                    angles.append(0.0)
                    continue
                x = np.array([ev.sensors[index[s]] for s in jm.sensors], float)
                phi = expand_features(jm.features, x)
                angles.append(jm.gain * (jm.intercept + float(np.dot(jm.coef, phi))))
            kf.predict()
            kf.update(np.array(angles))
            json.dumps(
                {
                    "seq": ev.seq,
                    "t_ns": ev.t_ns,
                    "angles": dict(zip(JOINT_NAMES, kf.x[::2, 0].tolist(), strict=True)),
                }
            )
            json.dumps({"seq": ev.seq, "sensors": list(ev.sensors)})
            done += 1
        return (time.perf_counter_ns() - t0) / 1e3 / done

    ours_us = min(ours() for _ in range(3))
    plain_us = min(plain() for _ in range(2))
    return {
        "pipeline_per_record": Figure(
            ours_us,
            "µs",
            baseline=plain_us,
            target="<= 50 µs",
            note="baseline: per-joint Python loop + filterpy KalmanFilter",
        ),
        "pipeline_records_per_s": Figure(
            1e6 / ours_us, "records/s", baseline=1e6 / plain_us, target=">= 20000"
        ),
    }


def _memory_growth(report: Report) -> dict[str, Figure]:
    """RSS growth over many records through the pipeline and the Zenoh sink (a real session)."""
    from handeyed.config import ZenohConfig
    from handeyed.filtering import JointKalman
    from handeyed.glove import GloveInfo
    from handeyed.hand import JOINT_NAMES, SENSORS_22
    from handeyed.pipeline import Pipeline
    from handeyed.profile.mapper import Mapper
    from handeyed.profile.store import ProfileStore
    from handeyed.records import RawRecord
    from handeyed.sinks import SinkContext, SinkSet
    from handeyed.sinks.zenoh_json import ZenohJsonSink
    from handeyed.transport.keys import Keys
    from handeyed.transport.session import ZenohSession

    _, counts = _records_bytes(2000)
    profile, _ = ProfileStore(None, "cg2-22").load("generic")
    pipe = Pipeline(
        Mapper.from_profile(profile, SENSORS_22),
        JointKalman(len(JOINT_NAMES), 0.01, 50.0, 1e-4),
        "bench",
    )
    rows = [tuple(int(v) for v in row) for row in counts]
    glove = GloveInfo("cg2-22", 22, SENSORS_22, "right", "2.10", 3, "bench", "bench")
    report(f"  memory: {STRESS_RECORDS} records through pipeline + Zenoh sink …")

    async def run() -> tuple[float, float]:
        zenoh = ZenohSession(ZenohConfig(listen=(f"tcp/127.0.0.1:{_free_port()}",)))
        zenoh.open()
        sinks = SinkSet([ZenohJsonSink("zenoh")])
        sinks.open(SinkContext(glove, Keys("handeyed", "bench"), filtered=True, zenoh=zenoh))
        try:
            rss0 = 0.0
            warm = min(20000, STRESS_RECORDS // 5)
            for k in range(STRESS_RECORDS + warm):
                if k == warm:
                    rss0 = _rss_mb(os.getpid())
                rec = RawRecord(seq=k, t_ns=k, sensors=rows[k % len(rows)])
                sinks.on_record(pipe.process(rec), rec)
                if k % 5000 == 0:
                    await asyncio.sleep(0)
            return rss0, _rss_mb(os.getpid())
        finally:
            sinks.close()
            await zenoh.close()

    rss0, rss1 = asyncio.run(run())
    return {
        "rss_growth": Figure(
            rss1 - rss0,
            "MB",
            target="no growth",
            note=f"over {STRESS_RECORDS} records after warm-up "
            "(HANDEYED_BENCH_RECORDS=1000000 for the full 10^6)",
        ),
    }


def run(report: Report) -> dict[str, Figure]:
    from handeyed.bench.filter_bench import measure_filter, measure_mapper

    figures: dict[str, Figure] = {}
    steps: list[Callable[[Report], dict[str, Figure]]] = [
        _pipeline_figures,
        measure_filter,
        measure_mapper,
        _daemon_run,
        _cpu_against_pyserial,
        _memory_growth,
    ]
    for step in steps:
        figures.update(step(report))
    return figures


if __name__ == "__main__":  # pragma: no cover - manual use
    for name, fig in run(lambda s: print(s, file=sys.stderr)).items():
        print(name, fig)
