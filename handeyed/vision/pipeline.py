"""The vision pipeline: one frame in, a :class:`~handeyed.vision.result.VisionResult` out.

``measure(image, view)`` runs colour filtering (§6.2), marker identification by layout, and
feature extraction (§6.4, with LoG edges §6.3 around the fingertips and, where markers face
away, along the phalanges' outlines). Bad input (not an image,
empty, wrong shape, unknown view) and frames with no usable marker (no hand, wrong colours) raise
:class:`~handeyed.errors.VisionError` with the reason; a frame with some markers missing or
ambiguous yields the angles it can and says, per joint, why it cannot measure the rest.
"""

from __future__ import annotations

import numpy as np

from handeyed.errors import VisionError
from handeyed.vision.intrinsics import NOMINAL, CameraSetup
from handeyed.vision.markers import DEFAULT_THRESHOLDS, ColourThresholds, check_image, find_markers
from handeyed.vision.result import VisionResult


def measure(
    image: np.ndarray,
    view: str,
    *,
    hand: str = "right",
    prompt: np.ndarray | None = None,
    hand_length_mm: float = 185.0,
    thresholds: ColourThresholds = DEFAULT_THRESHOLDS,
    setup: CameraSetup = NOMINAL,
    outlines: bool = True,
) -> VisionResult:
    """Measure the joint angles (radians) that ``view`` shows in ``image`` (BGR uint8).

    ``prompt`` is the posture the user was asked to hold (25 angles, radians; the flat hand if
    None): it predicts where each marker should be, which is how the four colours are told apart
    by finger. ``hand_length_mm`` is the user's hand length if known. ``setup`` is the camera
    (its lens intrinsics and distance; default the nominal webcam): a distorted lens's image is
    undistorted first. ``outlines`` measures the links whose markers are hidden (curled
    fingers) from their parallel outline edges (:mod:`~handeyed.vision.links`); False gives the
    marker labels alone.
    """
    from handeyed.vision.features import extract
    from handeyed.vision.identify import expected_layout, identify
    from handeyed.vision.views import VIEWS

    if view not in VIEWS:
        raise VisionError(f"unknown view {view!r} (known: {', '.join(VIEWS)})")
    if hand not in ("right", "left"):
        raise VisionError(f"hand must be 'right' or 'left', got {hand!r}")
    check_image(image)
    h, w = image.shape[:2]
    image, setup = setup.undistorted(image)
    layout = expected_layout(view, hand=hand, prompt=prompt, hand_length=hand_length_mm,
                             width=w, height=h, setup=setup)  # fmt: skip
    blobs, rejected = find_markers(image, thresholds, marker_area=np.pi * layout.marker_px**2)
    if not blobs:
        extra = f" ({'; '.join(rejected[:3])})" if rejected else ""
        raise VisionError(
            f"no marker found in the {w}×{h} frame{extra}: is the gloved hand in view, lit, and "
            "are the markers red, green, blue and yellow?"
        )
    ident = identify(blobs, layout)
    if not ident.points:
        raise VisionError(
            f"{len(blobs)} coloured blob(s) found but none matches the marker layout of view "
            f"{view!r} (wrong colours, wrong view, or the hand far from the prompted pose)"
        )
    m = extract(image, layout, ident, outlines=outlines)
    markers = list(ident.points.values())
    notes = [*ident.notes, *rejected]
    return VisionResult(view=view, markers=markers, angles=m.angles, confidence=m.confidence,
                        unmeasured=m.unmeasured, link_lengths=m.link_lengths,
                        fingertip=m.fingertip, notes=notes,
                        observations=m.observations)  # fmt: skip
