"""The prompts a client shows, as the one renderer draws them, rendered once and kept.

A still pose's prompt is one PNG (:func:`~handeyed.vision.render.render_prompt`); a video
segment's is its animation (:func:`~handeyed.vision.render.render_animation`) as JPEG frames at
:data:`ANIMATION_FPS`, :data:`ANIMATION_SIZE`. Rendering takes a second or more (a capsule
ray-cast per frame), so each runs on a worker thread, once: requests for the same prompt while
it renders wait for that one rendering. :class:`Kept` holds the results, at most a fixed number,
the least recently asked for going first.
"""

from __future__ import annotations

import asyncio
import hashlib
import json
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

from handeyed.calibration.motion import Segment
from handeyed.records import CapturePose

#: The animated prompt's frame rate (frames a second) and size (width, height, pixels): a
#: person mirrors a slow motion, and 10 small frames a second render in about a sixth of the
#: motion's time.
ANIMATION_FPS = 10.0
ANIMATION_SIZE = (320, 240)
#: Prompts kept at most: still poses (the full set and the re-don's), and animations (the
#: script's segments and their repeats).
PNGS_KEPT = 80
ANIMATIONS_KEPT = 16

T = TypeVar("T")


class Kept(Generic[T]):
    """At most ``size`` results by key, each made once by ``make()`` on first request (a
    request while it is being made waits for it). A failed making is not kept: the next
    request tries again. Used on one event loop."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._items: dict[str, asyncio.Future[T]] = {}

    def __len__(self) -> int:
        return len(self._items)

    async def get(self, key: str, make: Callable[[], Awaitable[T]]) -> T:
        future = self._items.pop(key, None)
        if future is None:
            future = asyncio.ensure_future(make())
        self._items[key] = future  # now the most recent
        while len(self._items) > self.size:
            del self._items[next(iter(self._items))]
        try:
            # shielded: a request that gives up does not stop the rendering others wait for
            return await asyncio.shield(future)
        except Exception:
            if self._items.get(key) is future:
                del self._items[key]
            raise


@dataclass(frozen=True)
class Animation:
    """A segment's animated prompt: ``frames`` (JPEG) at ``fps`` over ``duration_s`` seconds
    (the first ``lead_in_s`` holding the first posture), each ``size`` (width, height) pixels."""

    segment: str
    view: str
    fps: float
    duration_s: float
    lead_in_s: float
    size: tuple[int, int]
    frames: tuple[bytes, ...]


def segment_key(segment: Segment, hand: str) -> str:
    """What a segment's animation depends on (a repeat keeps its original's name but may be
    shortened, so the name alone does not say)."""
    motion = {k: v for k, v in segment.to_json().items() if k not in ("prompt", "why")}
    text = json.dumps({"hand": hand, **motion}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def render_segment(segment: Segment, *, hand: str = "right") -> Animation:
    """``segment``'s animation (blocking: a second or more; call it on a worker thread)."""
    from handeyed.vision.render import encode_jpeg, render_animation

    width, height = ANIMATION_SIZE
    images = render_animation(segment.target_at, segment.duration_s, segment.view,
                              fps=ANIMATION_FPS, hand=hand, width=width, height=height)  # fmt: skip
    return Animation(segment.name, segment.view, ANIMATION_FPS, segment.duration_s,
                     segment.lead_in_s, ANIMATION_SIZE,
                     tuple(encode_jpeg(i) for i in images))  # fmt: skip


def render_pose_png(pose: CapturePose, *, hand: str = "right") -> bytes:
    """``pose``'s prompt as a PNG (blocking)."""
    from handeyed.vision.render import encode_png, render_prompt

    return encode_png(render_prompt(pose.target, pose.view, hand=hand))


class Prompts:
    """The prompts of one glove's hand, kept: :meth:`png` of a still pose, :meth:`animation`
    of a video segment."""

    def __init__(self, hand: str) -> None:
        self.hand = hand
        self.pngs: Kept[bytes] = Kept(PNGS_KEPT)
        self.animations: Kept[Animation] = Kept(ANIMATIONS_KEPT)

    async def png(self, pose: CapturePose) -> bytes:
        key = json.dumps([self.hand, pose.to_json()], sort_keys=True, default=float)
        return await self.pngs.get(key, lambda: asyncio.to_thread(
            render_pose_png, pose, hand=self.hand))  # fmt: skip

    async def animation(self, segment: Segment) -> Animation:
        return await self.animations.get(segment_key(segment, self.hand), lambda: asyncio.to_thread(
            render_segment, segment, hand=self.hand))  # fmt: skip
