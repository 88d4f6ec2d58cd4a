"""``handeyed record -o FILE``: the daemon's raw (and joint) stream to a file."""

from __future__ import annotations

import argparse
import queue
import signal
import sys
import threading
import time

from handeyed.commands._daemon_client import add_daemon_arguments, connect


def register(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "record",
        help="record the live stream to a file",
        description=(
            "Subscribe to a running daemon's raw and joints streams and write every message, "
            "with its arrival time, to a recording: JSON Lines (handeyed/recording.py), or "
            "MCAP when FILE ends in .mcap (handeyed/recording_mcap.py: also the joints as "
            "sensor_msgs/JointState, the pose stream, and the active calibration profile; "
            "Foxglove, Lichtblick and rosbags open it). Stops on Ctrl-C, after --duration "
            "seconds or --count messages. Replay it with 'handeyed replay FILE', or as the "
            "glove through the live pipeline with 'handeyed run --replay FILE'."
        ),
    )
    p.add_argument("-o", "--output", required=True, metavar="FILE",
                   help="recording to write (FILE.mcap: MCAP, else JSON Lines)")  # fmt: skip
    add_daemon_arguments(p)
    p.add_argument(
        "--streams",
        default=None,
        help="comma-separated: raw, joints, and in MCAP pose (default: all of them)",
    )
    p.add_argument("--duration", type=float, default=0.0, metavar="S", help="stop after S seconds")
    p.add_argument("--count", type=int, default=0, metavar="N", help="stop after N messages")
    return p


def main(args: argparse.Namespace) -> int:
    from handeyed.errors import ConfigError
    from handeyed.recording import STREAMS
    from handeyed.recording_formats import is_mcap, open_writer
    from handeyed.transport.payloads import decode
    from handeyed.transport.session import get, subscribe

    mcap = is_mcap(args.output)
    known = (*STREAMS, "pose") if mcap else STREAMS
    streams = [s.strip() for s in (args.streams or ",".join(known)).split(",") if s.strip()]
    bad = [s for s in streams if s not in known]
    if bad or not streams:
        raise ConfigError(
            f"unknown stream(s) {bad}; choose from {', '.join(known)}", key="--streams"
        )
    inbox: queue.Queue[tuple[str, int, bytes]] = queue.Queue()
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())

    def subscriber(stream: str):
        def on_payload(payload: bytes) -> None:  # zenoh's thread: stamp and hand over
            inbox.put((stream, time.time_ns(), payload))

        return on_payload

    bad_poses = 0
    with connect(args) as daemon:
        stream_keys = [daemon.keys.key(s) for s in streams]
        started = time.monotonic()
        last_report = started
        with open_writer(args.output, source=daemon.keys.prefix, keys=daemon.keys,
                         streams=streams) as writer:  # fmt: skip
            for stream, key in zip(streams, stream_keys, strict=True):
                subscribe(daemon.session, key, subscriber(stream))
            if mcap:
                profile = [body for ok, body in get(daemon.session, daemon.keys.calibration)
                           if ok]  # fmt: skip
                if profile:
                    writer.attach_calibration(profile[0])
                else:
                    print(f"no answer on {daemon.keys.calibration}: recording without the "
                          "calibration profile", file=sys.stderr)  # fmt: skip
            print(f"recording {', '.join(stream_keys)} to {args.output} (Ctrl-C to stop)",
                  file=sys.stderr)  # fmt: skip
            while not stop.is_set():
                if args.duration and time.monotonic() - started >= args.duration:
                    break
                if args.count and writer.count >= args.count:
                    break
                try:
                    stream, rx_ns, payload = inbox.get(timeout=0.1)
                except queue.Empty:
                    continue
                if stream == "pose":
                    bad_poses += not writer.write_pose(payload, rx_ns)
                else:
                    writer.write(stream, decode(payload, stream), rx_ns)
                now = time.monotonic()
                if now - last_report >= 1.0:
                    print(f"  {writer.count} messages", file=sys.stderr, flush=True)
                    last_report = now
            count = writer.count
    if bad_poses:
        print(f"skipped {bad_poses} pose payloads that were not {daemon.keys.key('pose')}'s "
              "856-byte HEHP v1 layout", file=sys.stderr)  # fmt: skip
    print(f"wrote {count} messages to {args.output}", file=sys.stderr)
    return 0
