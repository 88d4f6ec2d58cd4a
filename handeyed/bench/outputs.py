"""Bench section ``outputs``: what each output costs per record, beside the JSON Zenoh sink.

* per sink (µs per record, the sink's own work as it runs on its thread or the loop): every
  built-in sink of :data:`MEASURED` that this build has, with its default options, publishing
  on a real Zenoh session on loopback to a subscriber in another process (OSC: to a UDP
  socket on loopback); the JSON sink (``zenoh``) is the baseline of each;
* the pose's forward kinematics alone (:meth:`handeyed.pose.HandPoser.pose`), the OSC
  datagram encode beside python-osc's message builder doing the same message, and the ROS 2
  JointState encode beside rosbags' ``serialize_cdr`` (:mod:`handeyed.bench.ros2`);
* the pipeline with every sink on: parse + map + Kalman + the fan-out to every measured sink,
  as CPU time per record of the whole process (the loop, the blocking sinks' threads and
  Zenoh's own threads), beside the pipeline with the JSON sink alone.

Records are the average synthetic subject's random poses, 22 sensors, stamped at 100 Hz.
"""

from __future__ import annotations

import asyncio
import os
import socket
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from typing import Any

from handeyed.bench import Figure, Report

N_RECORDS = int(os.environ.get("HANDEYED_BENCH_OUTPUT_RECORDS", "4000"))
REPEATS = 5
#: The outputs measured, when this build has them (handeyed.sinks.BUILTIN).
MEASURED = ("zenoh", "pose", "osc", "ros2")
PER_RECORD_TARGET = "<= 100 µs"
#: A Zenoh client in its own process that counts what it receives on key expressions
#: (argv: endpoint, keys…): says "ready" once subscribed, prints the count when stdin closes.
SUBSCRIBER = """
import sys
from handeyed.transport.session import open_client, subscribe
count = [0]
with open_client([sys.argv[1]], wait_s=30) as session:
    for key in sys.argv[2:]:
        subscribe(session, key, lambda _: count.__setitem__(0, count[0] + 1))
    print("ready", flush=True)
    sys.stdin.read()
    print(count[0], flush=True)
"""


def _free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _median_us(run: Callable[[], int]) -> float:
    """Median over REPEATS runs of ``run`` (which returns how many records it did), µs each."""
    out = []
    for _ in range(REPEATS):
        t0 = time.perf_counter_ns()
        n = run()
        out.append((time.perf_counter_ns() - t0) / 1e3 / n)
    return statistics.median(out)


def _records(n: int) -> tuple[bytes, list[Any]]:
    """An ``S`` stream of ``n`` records and the same records parsed, stamped at 100 Hz."""
    import dataclasses

    from handeyed.bench.daemon import _records_bytes, parsed_records

    data, _ = _records_bytes(n)
    t0 = time.time_ns()
    records = [dataclasses.replace(r, t_ns=t0 + k * 10_000_000)
               for k, r in enumerate(parsed_records(data, n))]  # fmt: skip
    return data, records


def _pipeline() -> Any:
    from handeyed.filtering import JointKalman
    from handeyed.hand import JOINT_NAMES, SENSORS_22
    from handeyed.pipeline import Pipeline
    from handeyed.profile.mapper import Mapper
    from handeyed.profile.store import ProfileStore

    profile, _ = ProfileStore(None, "cg2-22").load("generic")
    return Pipeline(Mapper.from_profile(profile, SENSORS_22),
                    JointKalman(len(JOINT_NAMES), 0.01, 50.0, 1e-4), "bench")  # fmt: skip


def _build(names: tuple[str, ...], osc_port: int) -> list[Any]:
    """The sinks ``names`` with their default options (OSC to ``osc_port`` on loopback)."""
    from handeyed.config import OutputConfig
    from handeyed.sinks import build_sinks

    options = {"osc": {"target": f"127.0.0.1:{osc_port}"}}
    return build_sinks([OutputConfig(n, options=options.get(n, {})) for n in names], "bench")


def _encode_figures(report: Report, samples: list[Any], json_us: float) -> dict[str, Figure]:
    from pythonosc.osc_message_builder import OscMessageBuilder

    from handeyed.pose import HandPoser
    from handeyed.sinks.osc import OscEncoder

    report("  pose forward kinematics, OSC encode …")
    poser = HandPoser()

    def pose() -> int:
        for s in samples:
            poser.pose(s.angles)
        return len(samples)

    encoder = OscEncoder("/handeyed/right/joints", per_joint=False)
    bundler = OscEncoder("/handeyed/right/joints", per_joint=True)

    def ours() -> int:
        for s in samples:
            encoder.encode(s.angles, s.t_ns)
        return len(samples)

    def ours_bundle() -> int:
        for s in samples:
            bundler.encode(s.angles, s.t_ns)
        return len(samples)

    def python_osc() -> int:
        for s in samples:
            builder = OscMessageBuilder("/handeyed/right/joints")
            for v in s.angles.tolist():
                builder.add_arg(v, "f")
            assert builder.build().dgram
        return len(samples)

    py_us = _median_us(python_osc)
    figures = _ros2_encode_figures(report)
    return figures | {
        "pose_forward_kinematics": Figure(
            _median_us(pose), "µs", baseline=json_us,
            note="26 OpenXR joints (positions, quaternions, radii) from 25 angles; "
                 "baseline: the JSON sink per record"),
        "osc_encode_message": Figure(
            _median_us(ours), "µs", baseline=py_us,
            note="25 float32 into python-osc's datagram layout; baseline: python-osc's "
                 "OscMessageBuilder building the same message each record"),
        "osc_encode_per_joint_bundle": Figure(
            _median_us(ours_bundle), "µs", baseline=py_us,
            note="25 messages in a bundle time-tagged by t_ns; baseline as above"),
    }  # fmt: skip


def _ros2_encode_figures(report: Report) -> dict[str, Figure]:
    """The JointState encode (+ rmw_zenoh attachment) beside rosbags' ``serialize_cdr``, when
    rosbags (the ``reference`` extra) is installed."""
    try:
        from handeyed.bench.ros2 import measure_joint_state_encode
    except ModuleNotFoundError:  # pragma: no cover - an older build without the ros2 output
        return {}
    try:
        import rosbags  # noqa: F401
    except ModuleNotFoundError:
        report("  rosbags is not installed (pip install 'handeyed[reference]'): no ROS 2 figure")
        return {}
    report("  ROS 2 JointState encode …")
    ours, theirs = measure_joint_state_encode()
    return {
        "ros2_encode_joint_state": Figure(
            ours, "µs", baseline=theirs,
            note="25 joints with velocities, CDR + rmw_zenoh attachment; baseline: rosbags' "
                 "serialize_cdr of the same message, prebuilt; same bytes"),
    }  # fmt: skip


def _compute_per_record(data: bytes, n: int) -> tuple[float, float]:
    """µs per record of the per-record computation with every output (and with JSON alone),
    I/O left out: what the loop and the sinks' threads compute for each record."""
    from handeyed.bench.daemon import parsed_records
    from handeyed.hand import JOINT_NAMES
    from handeyed.pose import HandPoser, pack
    from handeyed.sinks.osc import OscEncoder
    from handeyed.transport.payloads import JointsEncoder, encode_raw
    from handeyed.transport.ros2_cdr import JointStateEncoder
    from handeyed.transport.ros2_graph import attachment

    pipe, encoder = _pipeline(), JointsEncoder("bench")
    poser, osc = HandPoser(), OscEncoder("/handeyed/right/joints", per_joint=False)
    joint_state, gid = JointStateEncoder("handeyed_right", JOINT_NAMES), bytes(16)

    def json_only() -> int:
        for record in parsed_records(data, n):
            encoder.encode(pipe.process(record))
            encode_raw(record, "bench")
        return n

    def every() -> int:
        for record in parsed_records(data, n):
            sample = pipe.process(record)
            encoder.encode(sample)
            encode_raw(record, "bench")
            pack(sample.seq, sample.t_ns, poser.pose(sample.angles), filtered=True, left=False,
                 wrist_tracked=False)  # fmt: skip
            osc.encode(sample.angles, sample.t_ns)
            joint_state.encode(sample.t_ns, sample.angles, sample.rates)
            attachment(sample.seq + 1, sample.t_ns, gid)
        return n

    return _median_us(every), _median_us(json_only)


def run(report: Report) -> dict[str, Figure]:
    from handeyed.sinks import BUILTIN

    names = tuple(n for n in MEASURED if n in BUILTIN)
    report(f"  outputs measured: {', '.join(names)}; {N_RECORDS} records each …")
    data, records = _records(N_RECORDS)
    pipe = _pipeline()
    samples = [pipe.process(r) for r in records]
    return asyncio.run(_measure(report, names, data, records, samples))


async def _matched(sink: Any, timeout_s: float = 5.0) -> None:
    """Wait until each of ``sink``'s stream publishers sees the subscriber (a sink publishes
    nothing to a stream nobody listens to: the cost measured would be the skip's)."""
    from handeyed.transport.session import StreamPublisher

    publishers = [v for v in vars(sink).values() if isinstance(v, StreamPublisher)]
    deadline = time.monotonic() + timeout_s
    while not all(p.matching for p in publishers):
        if time.monotonic() > deadline:
            raise RuntimeError(f"sink {sink.name}: the subscriber never matched its publishers")
        await asyncio.sleep(0.01)


async def _measure(report: Report, names: tuple[str, ...], data: bytes, records: list[Any],
                   samples: list[Any]) -> dict[str, Figure]:  # fmt: skip
    from handeyed.bench.daemon import parsed_records
    from handeyed.config import ZenohConfig
    from handeyed.glove import GloveInfo
    from handeyed.hand import SENSORS_22
    from handeyed.sinks import SinkContext, SinkSet
    from handeyed.transport.keys import Keys
    from handeyed.transport.session import ZenohSession

    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    zenoh = ZenohSession(ZenohConfig(listen=(endpoint,)))
    zenoh.open()
    glove = GloveInfo("cg2-22", 22, SENSORS_22, "right", "2.10", 3, "bench", "bench")
    keys = Keys("handeyed", "bench")
    context = SinkContext(glove, keys, filtered=True, zenoh=zenoh)
    osc_rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    osc_rx.bind(("127.0.0.1", 0))
    osc_port = osc_rx.getsockname()[1]
    subscriber = subprocess.Popen(
        # the glove's keys, and the ROS 2 topic keys (<domain>/<topic>/…) of the ros2 sink
        [sys.executable, "-c", SUBSCRIBER, endpoint, f"{keys.prefix}/**", f"*/{keys.prefix}/**"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)  # fmt: skip
    assert subscriber.stdout is not None and subscriber.stdin is not None
    figures: dict[str, Figure] = {}
    try:
        if subscriber.stdout.readline().strip() != "ready":
            raise RuntimeError("the subscriber process did not start")
        await asyncio.sleep(1.0)  # its subscription reaches this session's routing
        costs: dict[str, float] = {}
        for sink in _build(names, osc_port):
            report(f"  sink {sink.name} …")
            sink.open(context)
            await _matched(sink)

            def each(sink: Any = sink) -> int:
                for s, r in zip(samples, records, strict=True):
                    sink.on_sample(s)
                    sink.on_raw(r)
                return len(samples)

            try:
                costs[sink.name] = _median_us(each)
            finally:
                sink.close()
        json_us = costs["zenoh"]
        for name, us in costs.items():
            note = ("baseline: itself" if name == "zenoh" else
                    "its own work per record, on its thread or the loop; baseline: the JSON "
                    "zenoh sink")  # fmt: skip
            figures[f"sink_{name}_per_record"] = Figure(us, "µs", baseline=json_us, note=note)

        def pipeline_cpu_us(sink_names: tuple[str, ...]) -> float:
            """CPU µs per record, whole process: parse + pipeline + fan-out, drained."""
            pipe = _pipeline()
            sinks = SinkSet(_build(sink_names, osc_port))
            sinks.open(context)
            c0 = time.process_time_ns()
            try:
                for record in parsed_records(data, len(records)):
                    sinks.on_record(pipe.process(record), record)
            finally:
                sinks.close(timeout_s=60.0)
            return (time.process_time_ns() - c0) / 1e3 / len(records)

        report("  the pipeline with every sink, and with the JSON sink alone …")
        alone = statistics.median(pipeline_cpu_us(("zenoh",)) for _ in range(3))
        every = statistics.median(pipeline_cpu_us(names) for _ in range(3))
        figures["pipeline_every_sink_per_record"] = Figure(
            every, "µs", baseline=alone, target=PER_RECORD_TARGET,
            note=f"CPU per record of the whole process (parse, map, Kalman, {', '.join(names)} "
                 "with their Zenoh puts and UDP sends, Zenoh's own threads); baseline: the "
                 "same with the JSON sink alone")  # fmt: skip
        compute, compute_json = _compute_per_record(data, len(records))
        figures["pipeline_every_sink_compute_per_record"] = Figure(
            compute, "µs", baseline=compute_json, target=PER_RECORD_TARGET,
            note="what handeyed computes per record with every output on, without the I/O: "
                 "parse, map, Kalman, the JSON payloads, the pose (FK + pack), the OSC "
                 "datagram, the ROS 2 JointState; baseline: parse, map, Kalman, the JSON "
                 "payloads")  # fmt: skip
        figures.update(_encode_figures(report, samples, json_us))
        out, _ = subscriber.communicate(timeout=30)
        figures["zenoh_messages_received"] = Figure(
            float(out.split()[-1]), "messages",
            note="by the subscriber process, of everything the sinks published")  # fmt: skip
    finally:
        if subscriber.poll() is None:
            subscriber.kill()
            subscriber.wait()
        osc_rx.close()
        await zenoh.close()
    return figures
