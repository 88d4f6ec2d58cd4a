"""Which marker blob is which marker: identification by layout (four colours, 24 markers).

A colour only says a marker's joint level (see :mod:`handeyed.vision.layout`); its finger
comes from where it sits. The pipeline knows the view and, in calibration, the prompted pose,
so it predicts where every marker should appear (projecting the prompt's markers through the
view's camera, with an occlusion test against the capsules), aligns that prediction to the
blobs with a 2-D similarity (the user's hand is never exactly where the prompt put it), then
assigns blobs to predicted markers colour by colour (Hungarian, gated). A marker whose blob is
missing, too far from its prediction, or in a tie with another blob is reported, not guessed.

The cuff's two markers are not part of that alignment: the wrist is what they measure, and it
may be far from the prompt (a person mirroring a wrist bend lags it by tens of degrees). They
are found after the hand, among the blobs of their colour the hand left over
(:func:`handeyed.vision.cuff.find_cuff`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from handeyed import hand as hand_model
from handeyed.vision.camera import PinholeCamera
from handeyed.vision.cuff import CUFF_INDEX, find_cuff
from handeyed.vision.intrinsics import NOMINAL, CameraSetup
from handeyed.vision.layout import (
    COLOUR_NAMES,
    MARKER_NAMES,
    MARKER_RADIUS,
    MARKERS,
    HandGeometry,
    finger_axes,
    hand_geometry,
)
from handeyed.vision.result import Marker
from handeyed.vision.views import VIEWS, camera_for

#: Gate (pixels at 640 px width): a blob farther than this from its aligned prediction is not it.
GATE_PX = 22.0
#: A second blob within this factor of the assigned one's distance makes the marker ambiguous.
AMBIGUITY_RATIO = 1.35
#: Cost added for predicting a marker the occlusion test hid (it may still show).
OCCLUDED_PENALTY_PX = 8.0
WRIST_JOINTS = frozenset({"wrist_pitch", "wrist_yaw"})
_HAND = np.array([k for k in range(len(MARKER_NAMES)) if k not in CUFF_INDEX])
#: Per colour, the hand's markers of that colour (indices into MARKER_NAMES, ascending).
_HAND_BY_COLOUR = {
    colour: np.array([k for k in _HAND.tolist() if MARKERS[MARKER_NAMES[k]] == colour])
    for colour in COLOUR_NAMES
}


@dataclass(frozen=True, slots=True, eq=False)
class ExpectedLayout:
    """Where the markers of ``prompt`` should appear in ``view``: ``uv`` (M×2 px), ``visible``."""

    view: str
    hand: str
    prompt: np.ndarray
    hand_length: float
    camera: PinholeCamera
    geometry: HandGeometry
    uv: np.ndarray
    visible: np.ndarray
    marker_px: float  # expected marker radius, pixels
    axes: dict[str, tuple[np.ndarray, np.ndarray]]  # finger_axes(prompt), right-hand frame
    #: Each marker's expected blob area (pixels): its disc at its depth, foreshortened by how
    #: obliquely it faces the camera.
    area_px: np.ndarray


def _occluded(geom: HandGeometry, cam: PinholeCamera) -> np.ndarray:
    from handeyed.vision.render import _capsule_hit

    ro = cam.centre
    to = geom.marker_pos - ro
    dist = np.linalg.norm(to, axis=1)
    rd = to / dist[:, None]
    hidden = np.zeros(len(dist), bool)
    for i in range(len(geom.cap_r)):
        t, _ = _capsule_hit(ro, rd, geom.cap_a[i], geom.cap_b[i], float(geom.cap_r[i]))
        hidden |= t < dist - 1.5  # mm: the marker's own surface is at its distance
    facing = np.einsum("ij,ij->i", geom.marker_normal, -rd) > 0.05
    return hidden | ~facing


@functools.lru_cache(maxsize=64)
def _cached_layout(
    view: str,
    hand: str,
    prompt_bytes: bytes,
    hand_length: float,
    width: int,
    height: int,
    setup: CameraSetup,
) -> ExpectedLayout:
    prompt = np.frombuffer(prompt_bytes, dtype=float).copy()
    geom = hand_geometry(prompt, hand_length=hand_length, side=hand)
    cam = camera_for(view, hand_side=hand, hand_length=hand_length, width=width, height=height,
                     prompt=prompt, setup=setup)  # fmt: skip
    uv, z = cam.project(geom.marker_pos)
    visible = ~_occluded(geom, cam)
    visible &= (uv[:, 0] >= 0) & (uv[:, 0] < width) & (uv[:, 1] >= 0) & (uv[:, 1] < height)
    marker_px = float(cam.fx * MARKER_RADIUS * hand_length / np.median(z))
    to_eye = cam.centre - geom.marker_pos
    facing = np.abs(np.einsum("ij,ij->i", geom.marker_normal, to_eye))
    area = np.pi * (cam.fx * MARKER_RADIUS * hand_length / z) ** 2 * facing
    area /= np.linalg.norm(to_eye, axis=1)
    return ExpectedLayout(view, hand, prompt, hand_length, cam, geom, uv, visible, marker_px,
                          finger_axes(prompt), area)  # fmt: skip


def expected_layout(
    view: str,
    *,
    hand: str = "right",
    prompt: np.ndarray | None = None,
    hand_length: float = 185.0,
    width: int = 640,
    height: int = 480,
    setup: CameraSetup = NOMINAL,
) -> ExpectedLayout:
    """The predicted marker layout (cached per view, hand, prompt, frame size and camera)."""
    p = (
        np.zeros(len(hand_model.JOINT_NAMES))
        if prompt is None
        else hand_model.angles_vector(np.asarray(prompt, float))
    )
    return _cached_layout(view, hand, np.ascontiguousarray(p, float).tobytes(),
                          float(hand_length), int(width), int(height), setup)  # fmt: skip


@dataclass(frozen=True, slots=True)
class Identification:
    """Blobs identified as markers: ``points`` name → Marker, ``quality`` name → 0..1,
    ``missing`` name → reason, ``notes`` for the frame, ``ambiguous`` the markers with two
    blobs about equally near (their quality halved)."""

    points: dict[str, Marker]
    quality: dict[str, float]
    missing: dict[str, str]
    notes: list[str]
    ambiguous: frozenset[str] = frozenset()


def _similarity(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Scale, rotation (2×2) and translation with ``dst ≈ s·R·src + t`` (least squares)."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    a, b = src - mu_s, dst - mu_d
    if len(src) < 2 or (a * a).sum() < 1e-9:
        return 1.0, np.eye(2), mu_d - mu_s
    u, sv, vt = np.linalg.svd(b.T @ a)
    d = np.sign(np.linalg.det(u @ vt))
    rot = u @ np.diag([1.0, d]) @ vt
    scale = float((sv * np.array([1.0, d])).sum() / (a * a).sum())
    scale = min(max(scale, 0.85), 1.15)  # the user's distance varies only a little
    return scale, rot, mu_d - scale * rot @ mu_s


def identify(markers: list[Marker], layout: ExpectedLayout) -> Identification:
    """Assign ``markers`` (blobs) to the layout's markers; see the module docstring."""
    from scipy.optimize import linear_sum_assignment

    gate = GATE_PX * layout.camera.width / 640.0
    colours = [MARKERS[n] for n in MARKER_NAMES]
    obs = np.array([[m.x_px, m.y_px] for m in markers]) if markers else np.zeros((0, 2))
    obs_colour = [m.colour for m in markers]
    penalty = np.where(layout.visible, 0.0, OCCLUDED_PENALTY_PX)
    groups = []  # per colour: predicted marker indices, blob indices
    for colour in COLOUR_NAMES:
        ei = _HAND_BY_COLOUR[colour]
        oi = np.array([k for k, c in enumerate(obs_colour) if c == colour], int)
        if len(ei) and len(oi):
            groups.append((ei, oi))

    def assign(
        pred_uv: np.ndarray, gate_px: float
    ) -> tuple[dict[int, tuple[int, float]], dict[int, np.ndarray]]:
        out: dict[int, tuple[int, float]] = {}
        rows_d: dict[int, np.ndarray] = {}  # predicted marker → its distances to same-colour blobs
        for ei, oi in groups:
            diff = pred_uv[ei][:, None, :] - obs[oi][None, :, :]
            d = np.sqrt((diff * diff).sum(axis=2))
            cost = np.where(d <= gate_px, d + penalty[ei][:, None], 1e6)
            rows, cols = linear_sum_assignment(cost)
            for r, c in zip(rows, cols, strict=True):
                if d[r, c] <= gate_px:
                    out[int(ei[r])] = (int(oi[c]), float(d[r, c]))
                    rows_d[int(ei[r])] = d[r]
        return out, rows_d

    # Coarse-to-fine: a wide gate to find the hand, a similarity fitted to those pairs, then
    # the real gate around the aligned prediction.
    match, _ = assign(layout.uv, 2.5 * gate)
    pred = layout.uv
    similarity = (np.eye(2), np.zeros(2))
    if len(match) >= 2:
        e_idx = np.array(list(match))
        o_idx = np.array([match[k][0] for k in e_idx])
        s, rot, t = _similarity(layout.uv[e_idx], obs[o_idx])
        similarity = (s * rot, t)
        pred = layout.uv @ similarity[0].T + t
    match, dists = assign(pred, gate)
    used = {match[k][0] for k in match}
    # Only a view that measures the wrist searches its angles for the cuff (≈ 0.7 ms); the
    # others take the cuff's markers at their prompted places, as the hand's.
    search = bool(WRIST_JOINTS & set(VIEWS[layout.view].measures))
    cuff = find_cuff(layout, obs, obs_colour, used, similarity, gate, search=search)
    for k, (blob, dist, row) in cuff.items():
        match[k] = (blob, dist)
        dists[k] = row

    points: dict[str, Marker] = {}
    quality: dict[str, float] = {}
    missing: dict[str, str] = {}
    notes: list[str] = []
    ambiguous: set[str] = set()
    expected_area = np.pi * layout.marker_px**2
    for k, name in enumerate(MARKER_NAMES):
        if k not in match:
            why = "predicted hidden" if not layout.visible[k] else "no blob near its place"
            if k in CUFF_INDEX and layout.visible[k]:
                why = "no pair of blobs along the forearm at any wrist angle"
            missing[name] = f"marker {name} ({colours[k]}) not found: {why}"
            continue
        blob, dist = match[k]
        m = markers[blob]
        q = min(max(1.0 - (dist / gate) ** 2, 0.2), 1.0)  # a scalar: np.clip costs 5 µs
        others = np.sort(dists[k])
        if len(others) > 1 and others[1] <= max(AMBIGUITY_RATIO * others[0], others[0] + 3.0):
            notes.append(f"marker {name}: two {colours[k]} blobs about equally near")
            ambiguous.add(name)
            q *= 0.5
        if m.area_px < 0.3 * expected_area:
            q *= 0.6  # partly hidden: its centroid is pulled toward the visible part
        finger = name.split("_")[0]
        points[name] = Marker(m.colour, m.x_px, m.y_px, m.area_px, point=name, finger=finger)
        quality[name] = q
    used = {match[k][0] for k in match}
    stray = [m for i, m in enumerate(markers) if i not in used]
    if stray:
        where = ", ".join(f"{m.colour}@({m.x_px:.0f},{m.y_px:.0f})" for m in stray[:5])
        notes.append(f"{len(stray)} blob(s) match no marker: {where}")
    return Identification(points, quality, missing, notes, frozenset(ambiguous))
