"""What the vision saw, drawn over the frame: the check a person makes before calibrating.

Each marker found is ringed in white with its name; each marker the layout expected in sight
but not found is a grey cross at its predicted place with its name; each measured joint shows
its angle (degrees) beside its marker; a header line counts markers and joints. The same
picture serves ``handeyed camera check`` (one frame, or one saved every second).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from handeyed.errors import VisionError
from handeyed.vision.identify import ExpectedLayout
from handeyed.vision.intrinsics import NOMINAL, CameraSetup
from handeyed.vision.layout import MARKER_NAMES
from handeyed.vision.result import VisionResult

_WHITE, _GREY, _BLACK = (255, 255, 255), (160, 160, 160), (0, 0, 0)


@dataclass(frozen=True, slots=True)
class MarkerCheck:
    """Of the markers ``layout`` expects in sight: those ``found`` and those ``missing``."""

    expected: tuple[str, ...]
    found: tuple[str, ...]
    missing: tuple[str, ...]
    #: Markers identified that the layout predicted hidden (seen anyway: fine).
    bonus: tuple[str, ...]


def check_markers(layout: ExpectedLayout, result: VisionResult | None) -> MarkerCheck:
    expected = tuple(n for n, v in zip(MARKER_NAMES, layout.visible, strict=True) if v)
    seen = {m.point for m in (result.markers if result else []) if m.point}
    return MarkerCheck(
        expected=expected,
        found=tuple(n for n in expected if n in seen),
        missing=tuple(n for n in expected if n not in seen),
        bonus=tuple(n for n in MARKER_NAMES if n in seen and n not in expected),
    )


def _marker_of_joint(joint: str) -> str:
    """The marker a joint's angle is written beside."""
    if joint.startswith("thumb_tm"):
        return "thumb_mcp"
    if joint.startswith("wrist"):
        return "cuff_distal"
    if joint.endswith("_abd"):
        return joint.replace("_abd", "_mcp")
    return joint


def _text(image: np.ndarray, text: str, xy: tuple[int, int], colour: tuple[int, int, int],
          scale: float) -> None:  # fmt: skip
    import cv2

    for c, t in ((_BLACK, 2), (colour, 1)):  # outlined, legible on any background
        cv2.putText(image, text, xy, cv2.FONT_HERSHEY_SIMPLEX, scale, c, t, cv2.LINE_AA)


def draw_overlay(image: np.ndarray, layout: ExpectedLayout, result: VisionResult | None,
                 *, error: str | None = None) -> np.ndarray:  # fmt: skip
    """A copy of ``image`` (BGR uint8) with the check drawn on it (``error``: why the vision
    measured nothing, written in the header)."""
    import cv2

    out = np.ascontiguousarray(image.copy())
    scale = max(0.35, out.shape[1] / 1600.0)
    r = max(4, int(round(layout.marker_px * 1.8)))
    check = check_markers(layout, result)
    where: dict[str, tuple[int, int]] = {}
    for m in result.markers if result else []:
        if m.point is None:
            continue
        xy = (int(round(m.x_px)), int(round(m.y_px)))
        where[m.point] = xy
        cv2.circle(out, xy, r, _WHITE, 1, cv2.LINE_AA)
        _text(out, m.point, (xy[0] + r + 2, xy[1] - 2), _WHITE, scale)
    for name in check.missing:
        u, v = layout.uv[MARKER_NAMES.index(name)]
        xy = (int(round(u)), int(round(v)))
        cv2.drawMarker(out, xy, _GREY, cv2.MARKER_TILTED_CROSS, 2 * r, 1, cv2.LINE_AA)
        _text(out, f"{name}?", (xy[0] + r + 2, xy[1] + 12), _GREY, scale)
    for joint, angle in result.angles.items() if result else []:
        at = where.get(_marker_of_joint(joint))
        if at is not None:
            text = f"{np.degrees(angle):.0f} deg"
            _text(out, text, (at[0] - r - 10, at[1] + r + 14), (0, 255, 255), scale)
    joints = len(result.angles) if result else 0
    header = (f"view {layout.view}: {len(check.found)}/{len(check.expected)} expected markers, "
              f"{joints} joint(s) measured")  # fmt: skip
    _text(out, header, (8, int(22 * scale / 0.4)), _WHITE, scale * 1.2)
    if error:
        _text(out, error[:110], (8, int(44 * scale / 0.4)), (80, 80, 255), scale)
    return out


def check_frame(
    image: np.ndarray, view: str, *, prompt: np.ndarray | None = None, hand: str = "right",
    hand_length_mm: float = 185.0, setup: CameraSetup = NOMINAL,
) -> tuple[dict[str, Any], np.ndarray]:  # fmt: skip
    """The vision's result on one frame of ``view`` held as ``prompt`` (radians), as a report
    (JSON-ready: markers expected, found, missing; angles measured) and an overlay image.
    ``handeyed camera check`` and the console's camera view both show it."""
    from handeyed.vision.identify import expected_layout
    from handeyed.vision.markers import check_image
    from handeyed.vision.pipeline import measure

    check_image(image)
    h, w = image.shape[:2]
    # Undistorted once: the overlay is drawn on, and the vision measures, the same image.
    shown, setup = setup.undistorted(image)
    layout = expected_layout(view, hand=hand, prompt=prompt, hand_length=hand_length_mm,
                             width=w, height=h, setup=setup)  # fmt: skip
    result, error = None, None
    try:
        result = measure(shown, view, hand=hand, prompt=prompt, hand_length_mm=hand_length_mm,
                         setup=setup)  # fmt: skip
    except VisionError as err:
        error = str(err)
    markers = check_markers(layout, result)
    report: dict[str, Any] = {
        "view": view, "size": [w, h], "error": error,
        "expected": list(markers.expected), "found": list(markers.found),
        "missing": list(markers.missing), "also_found": list(markers.bonus),
        "angles": dict(result.angles) if result else {},
        "unmeasured": dict(result.unmeasured) if result else {},
        "notes": list(result.notes) if result else [],
    }  # fmt: skip
    return report, draw_overlay(shown, layout, result, error=error)
