"""The cost of one ROS 2 JointState message beside rosbags (a helper of ``bench outputs``).

:func:`measure_joint_state_encode` times what ``[outputs.ros2]`` does per record (25 joints,
positions and Kalman rates: :class:`~handeyed.transport.ros2_cdr.JointStateEncoder` plus the
rmw_zenoh attachment) against rosbags' ``serialize_cdr`` of the same message, already built as
a rosbags message object (the baseline leaves out building it, so it is rosbags at its
cheapest). Both give the same bytes; the bench checks that before timing. rosbags comes with
the ``reference`` extra.
"""

from __future__ import annotations

import time

import numpy as np

from handeyed.bench import median
from handeyed.hand import JOINT_NAMES
from handeyed.transport import ros2_graph
from handeyed.transport.ros2_cdr import JOINT_STATE_TYPE, JointStateEncoder

_MESSAGES = 20_000
_REPEATS = 5
_T_NS = 1_765_000_000_123_456_789


def _per_message_us(encode, n: int = _MESSAGES) -> float:
    """Median over repeats of the time per call of ``encode()``, µs."""
    runs = []
    for _ in range(_REPEATS):
        t0 = time.perf_counter_ns()
        for _ in range(n):
            encode()
        runs.append((time.perf_counter_ns() - t0) / n / 1e3)
    return median(runs)


def measure_joint_state_encode() -> tuple[float, float]:
    """``(handeyed µs, rosbags µs)`` per 25-joint JointState message with velocities."""
    from rosbags.typesys import Stores, get_typestore

    rng = np.random.default_rng(0)
    position, velocity = rng.normal(size=25), rng.normal(size=25)
    encoder = JointStateEncoder("handeyed_right", JOINT_NAMES)
    gid = bytes(16)

    store = get_typestore(Stores.ROS2_JAZZY)
    types = store.types
    message = types[JOINT_STATE_TYPE](
        header=types["std_msgs/msg/Header"](
            stamp=types["builtin_interfaces/msg/Time"](sec=_T_NS // 10**9, nanosec=_T_NS % 10**9),
            frame_id="handeyed_right",
        ),
        name=list(JOINT_NAMES), position=position, velocity=velocity, effort=np.zeros(0),
    )  # fmt: skip
    ours = encoder.encode(_T_NS, position, velocity)
    if bytes(store.serialize_cdr(message, JOINT_STATE_TYPE)) != ours:
        raise AssertionError("handeyed's JointState bytes differ from rosbags'")

    def handeyed() -> None:
        encoder.encode(_T_NS, position, velocity)
        ros2_graph.attachment(1, _T_NS, gid)

    def rosbags() -> None:
        store.serialize_cdr(message, JOINT_STATE_TYPE)

    return _per_message_us(handeyed), _per_message_us(rosbags)
