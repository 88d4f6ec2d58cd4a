"""The prompts clients show, kept (handeyed.calibration.prompts): each made once, at most a
bound of them, a failed one tried again; a repeat's animation is not its original's."""

from __future__ import annotations

import asyncio

import pytest

from handeyed.calibration.motion import default_script
from handeyed.calibration.prompts import Kept, segment_key


async def test_a_prompt_is_made_once_however_many_ask_while_it_is_made():
    made = []
    release = asyncio.Event()

    async def make():
        made.append(1)
        await release.wait()
        return b"frames"

    kept: Kept[bytes] = Kept(4)
    waiting = [asyncio.ensure_future(kept.get("curl", make)) for _ in range(3)]
    await asyncio.sleep(0)  # every request is waiting now
    release.set()
    assert await asyncio.gather(*waiting) == [b"frames"] * 3
    assert await kept.get("curl", make) == b"frames"
    assert made == [1]


async def test_at_most_the_bound_are_kept_the_least_recently_asked_going_first():
    made = []

    def maker(key):
        async def make():
            made.append(key)
            return key

        return make

    kept: Kept[str] = Kept(2)
    for key in ("a", "b", "a", "c"):  # "a" asked again: "b" is the oldest when "c" comes
        assert await kept.get(key, maker(key)) == key
    assert len(kept) == 2
    await kept.get("a", maker("a"))
    await kept.get("b", maker("b"))
    assert made == ["a", "b", "c", "b"]


async def test_a_failed_making_is_not_kept():
    attempts = []

    async def make():
        attempts.append(1)
        if len(attempts) == 1:
            raise OSError("renderer out of memory")
        return b"ok"

    kept: Kept[bytes] = Kept(2)
    with pytest.raises(OSError, match="out of memory"):
        await kept.get("x", make)
    assert len(kept) == 0
    assert await kept.get("x", make) == b"ok" and len(attempts) == 2


async def test_a_request_that_gives_up_leaves_the_making_to_the_others():
    release = asyncio.Event()

    async def make():
        await release.wait()
        return b"frames"

    kept: Kept[bytes] = Kept(2)
    impatient = asyncio.ensure_future(kept.get("x", make))
    patient = asyncio.ensure_future(kept.get("x", make))
    await asyncio.sleep(0)
    impatient.cancel()
    release.set()
    assert await patient == b"frames"
    assert impatient.cancelled()


def test_an_animation_is_keyed_by_its_motion_not_its_name_or_words():
    curl = default_script()[0]
    again = curl.part(0, 2, "the ring finger's knuckle is still uncertain (±0.7°)")
    told_otherwise = curl.part(0, 2, "the little finger's end joint is still uncertain (±1.1°)")
    shorter = curl.part(0, 1, "the ring finger's knuckle is still uncertain (±0.7°)")
    assert segment_key(told_otherwise, "right") == segment_key(again, "right")  # words only
    # another part of the same segment keeps its name, not its motion
    assert again.name == shorter.name and shorter.duration_s < again.duration_s
    assert segment_key(shorter, "right") != segment_key(again, "right")
    assert segment_key(curl, "left") != segment_key(curl, "right")
