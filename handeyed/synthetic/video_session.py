"""A video calibration of the synthetic world, on virtual time: the same score for the same seed.

The world's glove is the in-process virtual glove, read by the real driver through the
``virtual`` port on a :class:`~handeyed.clock.VirtualTimeLoop`; the simulated user mirrors each
segment's animation on it; the synthetic video camera (:class:`~handeyed.vision.sources.
SyntheticVideoSource`) takes the hand's pose at each frame's exposure as virtual time passes.
After each segment its frames are rendered and measured (on worker threads, in frame order:
virtual time does not move meanwhile, so the result does not depend on the machine), stored in
the session, and the guidance (:class:`~handeyed.calibration.guidance.Plan`) decides what comes
next. Every step is the daemon's own code except who moves the hand and how frames are lit.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

from handeyed.calibration.guidance import Plan
from handeyed.calibration.motion import Segment
from handeyed.calibration.session import Session
from handeyed.calibration.video import (
    KEYFRAMES,
    WORKERS,
    FrameLabel,
    SegmentTake,
    measure_frame,
    prompt_for,
    store_take,
)
from handeyed.clock import run_virtual
from handeyed.glove import GloveDriver
from handeyed.records import RawRecord
from handeyed.synthetic.world import SyntheticWorld
from handeyed.vision.synthetic import CameraTiming

#: Virtual time the glove runs before the first prompt (s): the driver probes and configures.
SETTLE_S = 1.0
#: After a segment's last frame, wait this long for the records around it (s).
TAIL_S = 0.05


@dataclass(frozen=True)
class VideoRun:
    """What a synthetic video session did: the takes' summaries, the camera ``timing`` (its
    latency is the truth the estimate is scored against), ``user_time_s`` (first prompt to the
    last frame, virtual seconds), the plan (what was played, the parts played again among it)
    and ``glove_delay_s``: how long after sampling the glove's records were stamped (median;
    the camera's latency relative to the glove is ``timing.latency_s - glove_delay_s``)."""

    takes: list[dict[str, Any]]
    timing: CameraTiming
    user_time_s: float
    plan: Plan
    glove_delay_s: float


#: How a session's frames become labels: ``(camera, slots, prompt, **measure)`` → one
#: :class:`FrameLabel` per slot, in order. The default renders and measures each frame.
Labeller = Callable[..., list[FrameLabel]]


async def _run(world: SyntheticWorld, session: Session, plan: Plan, *, seed: int,
               timing: CameraTiming, faults: dict[str, float] | None,
               progress: Callable[[str], None], keep_truth: bool,
               labeller: Labeller, keyframes: int) -> VideoRun:  # fmt: skip
    from handeyed.vision.render import encode_png
    from handeyed.vision.sources import SyntheticVideoSource

    loop = asyncio.get_running_loop()
    clock = loop.clock  # type: ignore[attr-defined]
    driver = GloveDriver(world.port(), model=world.model, rate_hz=100.0, mode="poll",
                         clock=clock)  # fmt: skip
    await driver.start()
    records: list[RawRecord] = []
    feeder = asyncio.create_task(driver.deliver(records.append))  # ends with driver.close()
    user = world.user(np.random.default_rng(seed))
    takes: list[dict[str, Any]] = []
    try:
        await asyncio.sleep(SETTLE_S)
        glove = world.glove
        camera = SyntheticVideoSource(glove.pose_at, seed=seed, hand=world.subject.hand,
                                      hand_length_mm=world.subject.hand_length_mm,
                                      timing=timing, clock=clock, faults=faults)  # fmt: skip
        period = timing.period_ns
        first_prompt = clock.time_ns()
        last_frame = first_prompt
        segment: Segment | None = plan.next()
        while segment is not None:
            if segment.why:
                progress(f"  again: {segment.prompt.split(':')[0]} — {segment.why}")
            start = clock.time_ns()
            end = start + round(segment.duration_s * 1e9)
            await user.perform(segment)
            slots = []
            k = first = -(-(start - camera.t0_ns) // period)  # the first frame exposed after it
            while (exposure := camera.t0_ns + k * period) <= end:
                wait_s = (exposure - clock.time_ns()) / 1e9
                if wait_s > 0:
                    await asyncio.sleep(wait_s)
                if not camera.dropped(k):
                    slots.append(camera.slot(k, segment.view))
                k += 1
            await asyncio.sleep(timing.latency_s + TAIL_S)
            last_frame = clock.time_ns()
            # Rendering and measuring block the loop: virtual time stands still meanwhile.
            labels = labeller(camera, slots, prompt_for(segment, start),
                                    hand=world.subject.hand, keep_truth=keep_truth,
                                    hand_length_mm=world.subject.hand_length_mm)  # fmt: skip
            usable = [s for s, lab in zip(slots, labels, strict=True) if lab.skipped is None]
            picks = sorted({round(i) for i in np.linspace(0, len(usable) - 1, keyframes)}
                           ) if usable and keyframes else []  # fmt: skip
            keys = [camera.render(usable[i]) for i in picks]
            seg_records = [r for r in records if start - 100_000_000 <= r.t_ns]
            take = SegmentTake(segment, start, labels, seg_records,
                               {"frames": len(slots), "dropped": k - first - len(slots),
                                "behind": 0},
                               [encode_png(f.image) for f in keys])  # fmt: skip
            records.clear()
            store_take(session, take)
            summary = take.summary()
            takes.append(summary)
            progress(describe_take(summary, segment))
            plan.after(segment, labels, (clock.time_ns() - start) / 1e9)
            segment = plan.next()
        user_time = (last_frame - first_prompt) / 1e9
        delays = [e.sent_ns - e.sample_ns for e in glove.emitted() if e.sent_ns]
        glove_delay_s = float(np.median(delays)) / 1e9 if delays else 0.0
    finally:
        await driver.close()
        await feeder
        user.release()
    return VideoRun(takes, timing, user_time, plan, glove_delay_s)


def describe_take(summary: dict[str, Any], segment: Segment) -> str:
    """A progress line for one played segment."""
    skipped = summary["skipped"]
    line = (f"  {segment.name} ({segment.view}, {segment.duration_s:.1f} s): "
            f"{summary['labelled']}/{summary['frames']} frames labelled")  # fmt: skip
    return line + (f", skipped {skipped}" if skipped else "")


def render_and_measure(camera: Any, slots: list[Any], prompt: Callable[[int], np.ndarray],
                   **measure: Any) -> list[FrameLabel]:  # fmt: skip
    """Render and measure every slot on worker threads, in slot order (pure per slot)."""

    def one(slot: Any) -> FrameLabel:
        frame = camera.render(slot)
        return measure_frame(frame, prompt(frame.t_ns), **measure)

    with ThreadPoolExecutor(WORKERS, thread_name_prefix="handeyed-render") as pool:
        return list(pool.map(one, slots))


def run_video_session(world: SyntheticWorld, session: Session, plan: Plan, *, seed: int,
                      timing: CameraTiming | None = None,
                      faults: dict[str, float] | None = None,
                      progress: Callable[[str], None] = lambda _: None,
                      keep_truth: bool = True,
                      labeller: Labeller | None = None,
                      keyframes: int = KEYFRAMES) -> VideoRun:  # fmt: skip
    """Run ``plan`` on ``world`` (a ``link="virtual"`` world) into ``session``, on a fresh
    virtual-time loop (see the module docstring). ``timing`` defaults to a camera whose
    latency is drawn from ``seed``; ``labeller`` to :func:`render_and_measure`."""
    if world.link != "virtual":
        raise ValueError("a deterministic video session needs the world's virtual glove")
    timing = timing if timing is not None else CameraTiming.drawn(seed)
    return run_virtual(_run(world, session, plan, seed=seed, timing=timing, faults=faults,
                            progress=progress, keep_truth=keep_truth,
                            labeller=labeller or render_and_measure,
                            keyframes=keyframes))  # fmt: skip
