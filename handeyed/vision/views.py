"""The camera views a calibration pose can ask for, in one place.

Each :class:`View` is a camera pose relative to the hand (right-hand frame of
:mod:`handeyed.hand`; a left hand uses the mirror image) and the joints the vision features can
measure from it. Angles are measured in 2-D from marker lines after rectifying the image onto
the plane the joint moves in, so a view only needs that plane to face the camera well.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from handeyed import hand
from handeyed.vision.camera import PinholeCamera
from handeyed.vision.intrinsics import NOMINAL, CameraSetup

_LONG_FLEX = tuple(f"{f}_{j}" for f in hand.LONG_FINGERS for j in ("mcp", "pip", "dip"))
#: The palm arch (CMC joints) each side view measures, against the middle metacarpal.
_RADIAL_CMC = ("index_cmc",)
_ULNAR_CMC = ("ring_cmc", "pinky_cmc")


@dataclass(frozen=True, slots=True)
class View:
    """A camera pose: ``direction`` from the hand toward the camera, ``up`` toward image top.

    ``distance`` is in hand lengths from ``target`` (a point in hand lengths, hand frame).
    ``measures`` lists the joints the features can measure in this view.
    """

    name: str
    direction: tuple[float, float, float]
    up: tuple[float, float, float]
    distance: float
    target: tuple[float, float, float]
    measures: tuple[str, ...]
    description: str
    #: The finger the camera follows from the prompt (see :func:`view_geometry`); None: fixed.
    follows: str | None = None


def _oblique(
    axis: np.ndarray, dorsal: np.ndarray, distal: np.ndarray, lean_deg: float
) -> tuple[float, float, float]:
    """A direction ``lean_deg`` off a flexion ``axis``, toward the back of the finger and its tip.

    Straight along the axis the dorsal markers would be seen edge-on, and as a finger curls its
    markers turn distally; leaning toward both keeps them in sight, and the features rectify
    the foreshortening away.
    """
    lean = np.radians(lean_deg)
    toward = np.cos(np.radians(35.0)) * dorsal + np.sin(np.radians(35.0)) * distal
    d = np.cos(lean) * axis + np.sin(lean) * toward / np.linalg.norm(toward)
    return tuple(float(x) for x in d / np.linalg.norm(d))  # type: ignore[return-value]


def _thumb_view_direction() -> tuple[float, float, float]:
    from handeyed.vision.layout import finger_axes

    axis, dorsal = finger_axes(np.zeros(len(hand.JOINT_NAMES)))["thumb"]
    if axis[2] < 0:  # of the axis' two ends, look from the back-of-hand side
        axis = -axis
    distal = np.cross(dorsal, axis)
    if distal @ np.asarray(hand.REST_DIRECTION["thumb"]) < 0:
        distal = -distal
    # 45°: at 40° the thumb's nail marker is too often seen too edge-on to trust.
    return _oblique(axis, dorsal, distal, 45.0)


_Y, _Z = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])
# 40°: leaning further shows curled fingers' markers better but makes MCP flexion more
# sensitive to the finger's abduction being off the prompt (measured: 45° → 3.5° RMS MCP
# error, 40° → 2.7°, with 3° joint deviations).
_RADIAL = _oblique(np.array([1.0, 0.0, 0.0]), _Z, _Y, 40.0)
_ULNAR = _oblique(np.array([-1.0, 0.0, 0.0]), _Z, _Y, 40.0)
# The wrist's side view leans toward the back of the hand and the elbow: leaning toward the
# tips as well (the fingers' side views) turns the cuff's markers away from it once the wrist
# flexes past ≈ 40°. Measured on 80 held synthetic frames over the range (pitch median, max,
# RMS, frames labelled): 40° toward the back 1.4°, 9.0°, 2.3°, 73; 25° 0.6°, 12.9°, 2.2°, 60
# (nearer the hand's side its metacarpal markers crowd and are taken for one another); 25°
# and 20° toward the elbow 0.8°, 4.2°, 1.4°, 78 (the crowded markers spread along the hand).
# Leaning toward the back makes a sideways-turned forearm (yaw) look like pitch, × tan(lean).
_WRIST_SIDE = np.array([np.cos(np.radians(25.0)), -np.sin(np.radians(20.0)),
                        np.sin(np.radians(25.0))])  # fmt: skip
_SIDE_WRIST = (
    float(_WRIST_SIDE[0] / np.linalg.norm(_WRIST_SIDE)),
    float(_WRIST_SIDE[1] / np.linalg.norm(_WRIST_SIDE)),
    float(_WRIST_SIDE[2] / np.linalg.norm(_WRIST_SIDE)),
)

VIEWS: Mapping[str, View] = MappingProxyType(
    {
        "back": View(
            "back", (0.0, 0.0, 1.0), (0.0, 1.0, 0.0), 1.6, (0.0, 0.42, 0.0),
            ("index_abd", "middle_abd", "ring_abd", "pinky_abd", "thumb_tm_abd"),
            "dorsal view, fingers up: abduction lies in the image plane",
        ),
        "side_radial": View(
            "side_radial", _RADIAL,
            (0.0, 0.0, 1.0), 1.65, (0.0, 0.5, -0.05), _LONG_FLEX + _RADIAL_CMC,
            "from the thumb side, 40° toward the back and tips: flexion of the long fingers",
        ),
        "side_ulnar": View(
            "side_ulnar", _ULNAR,
            (0.0, 0.0, 1.0), 1.65, (0.0, 0.5, -0.05), _LONG_FLEX + _ULNAR_CMC,
            "from the little-finger side, 40° toward back and tips: flexion of the long fingers",
        ),
        "thumb": View(
            "thumb", _thumb_view_direction(), (0.0, 1.0, 0.0), 1.5, (0.17, 0.36, -0.06),
            ("thumb_tm_flex", "thumb_mcp", "thumb_ip"),
            "45° off the thumb's MCP/IP axis: thumb flexion",
        ),
        "thumb_bent": View(
            "thumb_bent", _thumb_view_direction(), (0.0, 1.0, 0.0), 1.5, (0.17, 0.36, -0.06),
            ("thumb_tm_flex", "thumb_mcp", "thumb_ip"),
            "the thumb view carried with the prompted TM abduction: bent thumb MCP and IP "
            "(TM flexion less accurate than in 'thumb')",
            "thumb",
        ),
        "side_wrist": View(
            "side_wrist", _SIDE_WRIST, (0.0, 0.0, 1.0), 1.65, (0.0, 0.05, 0.0),
            ("wrist_pitch",),
            "from the thumb side, 25° toward the back and 20° toward the elbow, framed on the "
            "wrist: the wrist's pitch (the cuff's markers face it at every pitch)",
        ),
        "back_wrist": View(
            "back_wrist", (0.0, 0.0, 1.0), (0.0, 1.0, 0.0), 1.6, (0.0, 0.12, 0.0),
            ("wrist_yaw",),
            "the back view framed on the wrist (the metacarpals and the cuff; the fingertips "
            "leave the picture): the wrist's yaw",
        ),
    }
)  # fmt: skip


def get_view(name: str) -> View:
    """The :class:`View` called ``name``; ``KeyError`` lists the known views."""
    try:
        return VIEWS[name]
    except KeyError:
        raise KeyError(f"unknown view {name!r} (known: {', '.join(VIEWS)})") from None


#: The joints that carry a followed view with its finger: the finger's base moving *away*
#: (abduction), not curling. Carrying the thumb view with the TM flexion as well was measured
#: worse (TM flexion labels 5.8° RMS against 5.5°, fewer MCP/IP labels).
_CARRY = {"thumb": ("thumb_tm_abd",), **{f: (f"{f}_abd",) for f in hand.LONG_FINGERS}}


def _finger_frame(angles: np.ndarray, finger: str) -> np.ndarray:
    """Columns: the finger's flexion axis, its metacarpal's dorsal normal, and distal (right)."""
    from handeyed.vision.layout import finger_axes

    axis, dorsal = finger_axes(angles)[finger]
    dorsal = dorsal - (dorsal @ axis) * axis
    dorsal = dorsal / np.linalg.norm(dorsal)
    return np.column_stack([axis, dorsal, np.cross(dorsal, axis)])


@functools.lru_cache(maxsize=256)
def _follow(name: str, prompt_bytes: bytes) -> tuple[np.ndarray, np.ndarray]:
    v = VIEWS[name]
    assert v.follows is not None
    prompt = np.frombuffer(prompt_bytes, dtype=float)
    flat = np.zeros(len(hand.JOINT_NAMES))
    moved = flat.copy()
    for joint in _CARRY[v.follows]:
        moved[hand.JOINT_INDEX[joint]] = prompt[hand.JOINT_INDEX[joint]]
    # Carry the nominal direction along with the finger's base moving away.
    turn = _finger_frame(moved, v.follows) @ _finger_frame(flat, v.follows).T
    direction = turn @ np.asarray(v.direction)
    target = np.asarray(v.target, float)
    return direction / np.linalg.norm(direction), target


def _up_for(v: View, direction: np.ndarray) -> np.ndarray:
    up = np.asarray(v.up, float)
    if abs(float(up @ direction)) > 0.95:  # turned nearly onto 'up': use the finger's distal way
        up = np.array([0.0, 1.0, 0.0]) if abs(up[1]) < 0.5 else np.array([0.0, 0.0, 1.0])
    return up


def view_geometry(
    view: str | View, prompt: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The camera ``direction`` (unit, from the hand) and look-at ``target`` (hand lengths) of
    ``view`` for the prompted pose (right-hand frame).

    A fixed view ignores the prompt. A view that ``follows`` a finger is carried along with
    that finger's base moving away (the thumb's TM abduction), so a thumb swung away from the
    index keeps its bent MCP/IP markers in sight (aiming the camera at the prompted finger as
    well was measured to gain nothing).
    The user is shown the prompt from this camera, so they present the hand turned that way.
    """
    v = get_view(view) if isinstance(view, str) else view
    if v.follows is None or prompt is None or v.name not in VIEWS:
        return np.asarray(v.direction, float), np.asarray(v.target, float)
    p = np.ascontiguousarray(hand.angles_vector(np.asarray(prompt, float)), float)
    direction, target = _follow(v.name, p.tobytes())
    return direction.copy(), target.copy()


def camera_for(
    view: str | View,
    *,
    hand_side: str = "right",
    hand_length: float = 185.0,
    width: int = 640,
    height: int = 480,
    pose: np.ndarray | None = None,
    prompt: np.ndarray | None = None,
    setup: CameraSetup = NOMINAL,
) -> PinholeCamera:
    """The camera of ``view`` for a hand of ``hand_length`` mm.

    ``pose`` (4×4, optional) is a rigid motion of the hand (hand frame, mm) that the camera
    sees: the synthetic user's imperfect hold. ``prompt`` (25 angles, radians) is the posture
    asked for: a view that follows a finger turns with it (:func:`view_geometry`). ``setup``
    gives the lens (default: the nominal webcam, focal length scaling with the image width) and
    the distance to the back of the hand (the other views keep their ratio to it).
    """
    v = get_view(view) if isinstance(view, str) else view
    mirror = np.array([-1.0, 1.0, 1.0]) if hand_side == "left" else np.ones(3)
    direction, target_hl = view_geometry(v, prompt)
    target = target_hl * hand_length * mirror
    distance_mm = (
        setup.distance_mm * v.distance / VIEWS["back"].distance
        if setup.distance_mm > 0
        else v.distance * hand_length
    )
    eye = target + direction * mirror * distance_mm
    up = _up_for(v, direction) * mirror
    lens = setup.intrinsics_at(width, height)
    cam = PinholeCamera.look_at(eye, target, up, width=width, height=height)
    rot, trans = cam.R, cam.t
    if pose is not None:
        # Moving the hand by T is the same image as moving the camera by T⁻¹.
        rot, trans = cam.R @ pose[:3, :3], cam.R @ pose[:3, 3] + cam.t
    return PinholeCamera(lens.fx, lens.fy, lens.cx, lens.cy, width, height, rot, trans)
