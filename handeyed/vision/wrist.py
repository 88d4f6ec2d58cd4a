"""The wrist's pitch and yaw from the cuff's markers against the hand's metacarpal lines.

The two cuff markers (:data:`~handeyed.vision.layout.CUFF_MARKERS`) lie on a line parallel to the
forearm's axis. The hand's own lines are its metacarpals, marked by each long finger's ``meta``
marker and MCP knuckle (:data:`PALM_MARKERS`: for pitch the middle finger's alone).
The features back-project both onto the plane the wrist angle turns the forearm in, then:

* **pitch** (a side view): the plane normal to the forearm's flexion axis at the prompted yaw
  (:func:`handeyed.hand.forearm_frame`). The forearm line's angle in it, from the forearm's
  rest direction toward the back of the hand, is the pitch;
* **yaw** (the ``back_wrist`` view): planes parallel to the back of the hand (a cuff marker's
  depth does not change with yaw); the forearm line's turn in them from the hand's ``+y``
  toward the little finger's side is the yaw.

In each, the metacarpal markers' turn in the same plane from their prompted places (a 2-D
rotation fitted to them; a marker whose blob merged with a neighbour's, or that is as near
another blob, is left out: such a centroid moved the middle metacarpal's line by up to 10°
of pitch) is taken off: that is the user's hand (and the forearm with it) turned in the
camera, which turns both alike. Angles are radians in the right hand's
frame (:mod:`handeyed.hand`).

A side view also sees the forearm turned sideways (yaw) as a little pitch: the view leans
toward the back of the hand so the hand's markers show, and a yaw δ then looks like a pitch of
about ``δ · tan(lean)`` at a level wrist (``side_wrist`` leans 25°: ×0.47).
"""

from __future__ import annotations

import math

import numpy as np

from handeyed import hand as hand_model

#: A wrist angle farther than this (rad) outside the joint's range is not a label (a blob
#: taken for a cuff marker).
WRIST_MARGIN = float(np.radians(10.0))
#: The hand's reference markers for each wrist angle: for yaw every long finger's metacarpal
#: marker and MCP knuckle; for pitch the index and middle fingers' (seen from the thumb's side
#: the index is in front; the ring and pinky metacarpals fold toward the palm with the palm
#: arch, a turn about the very axis pitch turns about, which biased pitch by 0.7° and doubled
#: its spread).
PALM_MARKERS: dict[str, tuple[str, ...]] = {
    "wrist_pitch": ("middle_meta", "middle_mcp"),
    "wrist_yaw": tuple(f"{f}_{m}" for f in hand_model.LONG_FINGERS for m in ("meta", "mcp")),
}
#: The palm's turn needs at least this many of them.
MIN_PALM_MARKERS = {"wrist_pitch": 2, "wrist_yaw": 3}


def _turn(v: np.ndarray, e: np.ndarray, f: np.ndarray) -> float:
    """The angle (rad) of ``v`` in the plane spanned by unit ``e`` (0) and ``f`` (+π/2)."""
    return math.atan2(float(v @ f), float(v @ e))


def pitch_plane(yaw: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The plane the forearm's axis turns in with the pitch at wrist ``yaw`` (rad): its unit
    normal (the forearm's flexion axis) and in-plane axes ``e`` (the forearm at pitch 0, toward
    the hand) and ``f`` (the back of the hand's normal), right-hand frame."""
    frame = hand_model.forearm_frame(0.0, yaw)
    return frame[:, 0], frame[:, 1], frame[:, 2]


#: The yaw's plane: the back of the hand, angles from ``+y`` toward ``-x`` (yaw's sense).
YAW_PLANE = (np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0]), np.array([-1.0, 0.0, 0.0]))


def palm_turn(observed: np.ndarray, predicted: np.ndarray, e: np.ndarray, f: np.ndarray,
              weights: np.ndarray | None = None) -> float:  # fmt: skip
    """The rotation (rad, from ``e`` toward ``f``) that best takes the ``predicted`` marker
    points onto the ``observed`` ones (N×3 each, on planes spanned by unit ``e``, ``f``):
    weighted 2-D Procrustes about their centroids."""
    w = np.ones(len(observed)) if weights is None else np.asarray(weights, float)
    basis = np.column_stack([e, f])
    p, q = predicted @ basis, observed @ basis
    p = p - (w @ p) / w.sum()
    q = q - (w @ q) / w.sum()
    cross = float(w @ (p[:, 0] * q[:, 1] - p[:, 1] * q[:, 0]))
    dot = float(w @ (p[:, 0] * q[:, 0] + p[:, 1] * q[:, 1]))
    return math.atan2(cross, dot)


def wrist_angle(forearm: np.ndarray, turn: float, e: np.ndarray, f: np.ndarray) -> float:
    """The wrist angle (rad): the forearm's direction ``forearm`` (elbow → wrist, unit, on the
    plane spanned by ``e`` at 0 and ``f`` at +π/2) less the palm's ``turn`` in that plane."""
    return _turn(forearm, e, f) - turn
