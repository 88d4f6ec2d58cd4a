"""The gloved hand as the renderer and the vision features both see it.

One place turns joint angles (radians) into the geometry everyone shares: the capsules
(linked cylinders, paper §8) that make up the skeleton and the glove, and the coloured markers
stuck on the glove (paper §6.1).

Marker layout. Only four colours exist (the paper's red, green, blue, yellow), so a marker's
colour says its *joint level* and its finger comes from where it sits in the view:

==============  ======  =================================================================
marker          colour  where
==============  ======  =================================================================
``F_meta``      yellow  back of the hand over each long finger's metacarpal, 60% of the
                        way from its base to the knuckle (the middle one is the palm
                        reference)
``F_mcp``       red     dorsal knuckle of each MCP joint (thumb too)
``F_pip``       green   dorsal knuckle of each PIP joint (thumb: the IP joint, ``thumb_ip``)
``F_dip``       blue    dorsal knuckle of each DIP joint
``thumb_meta``  blue    back of the thumb metacarpal, 60% along (the thumb has no DIP)
``F_nail``      yellow  the nail: back of each distal phalanx, 55% of the way to the tip
``cuff_distal``  green  the glove's cuff, on its back but 40° round toward the thumb
                        (halfway to the thumb's side of the forearm), 0.10 hand lengths
                        behind the wrist crease
``cuff_proximal`` green the same line along the forearm, 0.30 hand lengths behind it
==============  ======  =================================================================

Knuckle markers sit on the dorsal surface over the joint, along the bisector of the two links
that meet there (where a sticker on a knuckle ends up when the joint bends); ``meta`` and
``nail`` markers sit straight above their bone. So every marker of a finger lies in that
finger's flexion plane. Yellow is used twice (metacarpals, nails): the two are far apart in
every view, so layout tells them apart. The fingertip itself carries no marker (paper §6.4: a
marker there would hang off the finger); it is found from the edge map.

The two cuff markers give the forearm's axis (the line through them is parallel to it), so the
wrist's pitch and yaw are the turn of that line against the hand's metacarpals. They sit on the
back of the cuff turned toward the thumb so that both the back view (yaw turns them about the
back of the hand: they keep facing it) and the thumb-side view (pitch turns them about the
axis that view looks along, 40° off: they keep facing it from full extension to full
flexion; straight on the back they turned away from it past 40° of flexion) see them. They
are green like the PIP knuckles, which are always most of a hand length away. The hand frame
moves with the hand, so a bent wrist turns the cuff (and the forearm behind it) in that frame
(:func:`handeyed.hand.forearm_frame`), never the hand.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from handeyed import hand

#: Marker colours, BGR (what the glove's stickers reflect under white light).
COLOURS: Mapping[str, tuple[int, int, int]] = MappingProxyType(
    {"red": (40, 35, 215), "green": (50, 190, 40), "blue": (205, 80, 30), "yellow": (35, 210, 225)}
)
COLOUR_NAMES: tuple[str, ...] = tuple(COLOURS)

#: Marker name → colour; the order is the marker index used by the renderer's id buffer.
MARKERS: Mapping[str, str] = MappingProxyType(
    {
        "thumb_meta": "blue",
        "thumb_mcp": "red",
        "thumb_ip": "green",
        "thumb_nail": "yellow",
        **{
            f"{f}_{lvl}": colour
            for f in hand.LONG_FINGERS
            for lvl, colour in (("meta", "yellow"), ("mcp", "red"), ("pip", "green"),
                                ("dip", "blue"), ("nail", "yellow"))
        },
        "cuff_distal": "green",
        "cuff_proximal": "green",
    }
)  # fmt: skip
MARKER_NAMES: tuple[str, ...] = tuple(MARKERS)
#: The forearm's two markers on the back of the cuff, wrist side first; the rest are the hand's.
CUFF_MARKERS: tuple[str, ...] = ("cuff_distal", "cuff_proximal")
HAND_MARKERS: tuple[str, ...] = tuple(n for n in MARKER_NAMES if n not in CUFF_MARKERS)

#: The marker chain of each finger, proximal first; the chain's fingertip follows it.
FINGER_MARKERS: Mapping[str, tuple[str, ...]] = MappingProxyType(
    {
        "thumb": ("thumb_meta", "thumb_mcp", "thumb_ip", "thumb_nail"),
        **{
            f: (f"{f}_meta", f"{f}_mcp", f"{f}_pip", f"{f}_dip", f"{f}_nail")
            for f in hand.LONG_FINGERS
        },
    }
)

#: Where along the metacarpal (base 0, knuckle 1) the yellow/thumb marker sits: distal enough
#: that neighbouring metacarpals' markers do not touch.
META_AT = 0.6
#: Where along the distal phalanx the nail marker sits.
NAIL_AT = 0.55
#: Marker disc radius, fraction of hand length (≈ 3.5 mm stickers on a 185 mm hand).
MARKER_RADIUS = 0.019
#: Metacarpals are drawn fatter than the finger so that they merge into a palm.
METACARPAL_SCALE = 1.15
#: Glove cuff (forearm) radius and length, fractions of hand length.
CUFF_RADIUS = 0.15
CUFF_LENGTH = 0.45
#: Where the cuff markers sit along the forearm behind the wrist centre, fractions of hand
#: length (:data:`CUFF_MARKERS` order): far enough apart for a line, both in the side views
#: and the ``back_wrist`` view.
CUFF_MARKER_AT = (0.10, 0.30)
#: And how far round the cuff from its back toward the thumb, radians.
CUFF_MARKER_TURN = float(np.radians(40.0))
#: The cuff's round end reaches this far past the wrist centre onto the hand (hand lengths).
CUFF_OVERLAP = 0.02


def metacarpal_radius(finger: str) -> float:
    """Radius of a finger's metacarpal capsule, fraction of hand length."""
    return hand.LINK_RADIUS[finger] * METACARPAL_SCALE


@dataclass(frozen=True, slots=True, eq=False)
class HandGeometry:
    """The posed hand, in the hand frame, millimetres.

    ``points``: joint positions by :data:`handeyed.hand.POINT_NAMES`. Capsules are ``cap_a`` →
    ``cap_b`` (N×3) with ``cap_r`` (N) radii and ``cap_part`` names (``"index_1"`` = the index
    proximal phalanx, ``_0`` the metacarpal, ``"cuff"``). Markers: ``marker_pos``,
    ``marker_normal`` (M×3, unit, outward) in :data:`MARKER_NAMES` order. ``flex_axis``: each
    finger's flexion axis (unit, hand frame; right-hand sense, mirrored for a left hand).
    """

    hand_length: float
    hand: str
    points: dict[str, np.ndarray]
    cap_a: np.ndarray
    cap_b: np.ndarray
    cap_r: np.ndarray
    cap_part: tuple[str, ...]
    marker_pos: np.ndarray
    marker_normal: np.ndarray
    flex_axis: dict[str, np.ndarray]


def finger_axes(angles: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per finger (right hand): (flexion axis of the phalanges, dorsal normal of the metacarpal).

    The phalanges of a finger all flex about one axis (the FK's local ``x`` after abduction);
    for the thumb that is the MCP/IP axis after the TM rotations (its metacarpal's ``x``).
    """
    links = hand.skeleton_pose(angles).links
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for i, f in enumerate(hand.FINGERS):
        meta = links[i, 0]
        axis = meta[:, 0] if f == "thumb" else links[i, 1][:, 0]
        out[f] = (axis.copy(), meta[:, 2].copy())
    return out


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def cuff_markers(frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The cuff markers' positions and outward normals (right-hand frame, hand lengths, about
    the wrist centre) for forearm ``frames`` (:func:`handeyed.hand.forearm_frame`, 3×3 or
    N×3×3): arrays (…, 2, 3) in :data:`CUFF_MARKERS` order, on the cuff's surface."""
    f = np.asarray(frames, float)
    along = -np.asarray(CUFF_MARKER_AT)[:, None] * f[..., None, :, 1]
    out = f @ np.array([np.sin(CUFF_MARKER_TURN), 0.0, np.cos(CUFF_MARKER_TURN)])
    normal = np.broadcast_to(out[..., None, :], along.shape)
    return along + CUFF_RADIUS * normal, normal.copy()


def wrist_frame(angles: np.ndarray) -> np.ndarray:
    """The forearm's frame (:func:`handeyed.hand.forearm_frame`) at the wrist angles of
    ``angles`` (25, radians)."""
    return hand.forearm_frame(float(angles[hand.JOINT_INDEX["wrist_pitch"]]),
                              float(angles[hand.JOINT_INDEX["wrist_yaw"]]))  # fmt: skip


def hand_geometry(
    angles: Mapping[str, float] | np.ndarray,
    *,
    hand_length: float = 185.0,
    side: str = "right",
    radius_scale: float = 1.0,
) -> HandGeometry:
    """The capsules and markers of the hand posed at ``angles`` (radians), in millimetres.

    ``radius_scale`` thins the links (the prompt's skeleton look); markers stay on the surface.
    """
    a = hand.angles_vector(angles)
    pts = hand.forward_kinematics(a, hand_length=1.0, hand="right")
    axes = finger_axes(a)
    cap_a, cap_b, cap_r, parts = [], [], [], []
    marker: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for f in hand.FINGERS:
        chain = [pts[n] for n in hand.CHAIN_POINTS[f]]
        axis, meta_dorsal = axes[f]
        r_f = hand.LINK_RADIUS[f] * radius_scale
        r_m = metacarpal_radius(f) * radius_scale
        for k in range(len(chain) - 1):
            cap_a.append(chain[k])
            cap_b.append(chain[k + 1])
            cap_r.append(r_m if k == 0 else r_f)
            parts.append(f"{f}_{k}")
        dirs = [_unit(chain[k + 1] - chain[k]) for k in range(len(chain) - 1)]
        # Dorsal normal of each link: the metacarpal's own, the phalanges' from their axis.
        normals = [meta_dorsal if f != "thumb" else _unit(np.cross(axis, dirs[0]))]
        normals += [_unit(np.cross(axis, d)) for d in dirs[1:]]
        names = FINGER_MARKERS[f]
        mid = chain[0] + META_AT * (chain[1] - chain[0])
        marker[names[0]] = (mid + r_m * normals[0], normals[0])
        for k, name in enumerate(names[1:-1], start=1):
            b = _unit(normals[k - 1] + normals[k])
            r = r_m if k == 1 else r_f  # the MCP knuckle is the metacarpal's head
            marker[name] = (chain[k] + r * b, b)
        nail = chain[-2] + NAIL_AT * (chain[-1] - chain[-2])
        marker[names[-1]] = (nail + r_f * normals[-1], normals[-1])
    # The cuff: the glove's wrist band over the forearm, behind the wrist, turned by the
    # wrist's pitch and yaw (the hand frame moves with the hand).
    wrist = pts["wrist"]
    forearm = wrist_frame(a)
    cap_a.append(wrist + CUFF_OVERLAP * forearm[:, 1])
    cap_b.append(wrist - CUFF_LENGTH * forearm[:, 1])
    cap_r.append(CUFF_RADIUS * radius_scale)
    parts.append("cuff")
    for name, pos, nrm in zip(CUFF_MARKERS, *cuff_markers(forearm), strict=True):
        # On the thinner prompt skeleton the markers stay on its surface.
        marker[name] = (wrist + pos - CUFF_RADIUS * (1.0 - radius_scale) * nrm, nrm)
    # A transverse capsule across the carpus closes the palm between thumb and pinky.
    cap_a.append(pts["thumb_cmc"] * np.array([1.0, 1.0, 0.0]))
    cap_b.append(pts["pinky_cmc"])
    cap_r.append(hand.LINK_RADIUS["thumb"] * radius_scale)
    parts.append("carpus")

    mirror = np.array([-1.0, 1.0, 1.0]) if side == "left" else np.ones(3)
    s = hand_length
    m_pos = np.array([marker[n][0] for n in MARKER_NAMES]) * s * mirror
    m_nrm = np.array([marker[n][1] for n in MARKER_NAMES]) * mirror
    return HandGeometry(
        hand_length=hand_length,
        hand=side,
        points={k: v * s * mirror for k, v in pts.items()},
        cap_a=np.array(cap_a) * s * mirror,
        cap_b=np.array(cap_b) * s * mirror,
        cap_r=np.array(cap_r) * s,
        cap_part=tuple(parts),
        marker_pos=m_pos,
        marker_normal=m_nrm,
        flex_axis={f: axes[f][0] * mirror for f in hand.FINGERS},
    )
