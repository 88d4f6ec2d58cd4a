"""Thumb TM flexion and abduction from two views of one pose.

Each view measures one TM angle well and needs the other to invert it: the back view sees the
thumb metacarpal's swing away from the index (abduction) through the hand model at some TM
flexion, the thumb view its turn across the palm (flexion) about an axis set by the TM
abduction. Alone, each takes the other angle from the prompt, so a user whose thumb is off the
prompt in one angle carries that error into the other. Given both views' results of the same
pose, :func:`combine_thumb_tm` solves the two inversions together (a fixed point: abduction
from the back view at the current flexion, flexion from the thumb view at that abduction).
"""

from __future__ import annotations

from dataclasses import dataclass

from handeyed.errors import VisionError
from handeyed.vision.result import VisionResult

#: Fixed-point passes (each changes the angles by a fraction of the last; 4 settle to < 0.01°).
PASSES = 4


@dataclass(frozen=True, slots=True)
class ThumbTM:
    """TM flexion and abduction (radians) from two views, and their confidences (0..1)."""

    flex: float
    abd: float
    flex_confidence: float
    abd_confidence: float


def combine_thumb_tm(back: VisionResult, thumb: VisionResult) -> ThumbTM:
    """TM flexion and abduction of one pose from its ``back`` and ``thumb`` (or
    ``thumb_bent``) view results.

    Each confidence is its view's; the abduction's drops to 0.2 of it when the back view's
    angle lies outside what the hand model can show at the solved flexion.
    Raises :class:`VisionError` when either view did not measure its TM angle.
    """
    from handeyed.vision.features import (
        OUTSIDE_TM_ABD_CONFIDENCE,
        tm_abd_from_observation,
        tm_flex_from_observation,
    )

    if back.view != "back" or thumb.view not in ("thumb", "thumb_bent"):
        raise VisionError(
            f"the TM angles combine a 'back' and a 'thumb' view, got {back.view!r} and "
            f"{thumb.view!r}"
        )
    for result, joint in ((back, "thumb_tm_abd"), (thumb, "thumb_tm_flex")):
        if joint not in result.angles or joint not in result.observations:
            why = result.unmeasured.get(joint, "no observation stored")
            raise VisionError(f"the {result.view} view did not measure {joint}: {why}")
    seen_abd = float(back.observations["thumb_tm_abd"][0])
    seen_flex = thumb.observations["thumb_tm_flex"]
    flex = float(thumb.angles["thumb_tm_flex"])
    abd, inside = float(back.angles["thumb_tm_abd"]), True
    for _ in range(PASSES):
        abd, inside = tm_abd_from_observation(seen_abd, flex)
        flex = tm_flex_from_observation(seen_flex, abd)
    abd_conf = back.confidence["thumb_tm_abd"]
    if not inside:
        abd_conf = min(abd_conf, OUTSIDE_TM_ABD_CONFIDENCE)
    return ThumbTM(flex, abd, thumb.confidence["thumb_tm_flex"], abd_conf)
