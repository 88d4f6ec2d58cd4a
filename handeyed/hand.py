"""The hand model: sensor names, joints, the paper's sensor dependencies, and the skeleton.

Everything that knows what a joint *is* lives here: the glove driver (sensor order), the mapping
and fitting (which sensors a joint depends on), the synthetic subject (ranges of motion), and
the renderer, synthetic camera and vision features (link lengths, joint axes, forward
kinematics). Angles are radians, flexion positive; lengths are fractions of hand length unless
a name says ``_mm``.

Frames. The hand frame has its origin at the wrist centre, ``+y`` along the middle finger's
metacarpal toward the fingertips, ``+z`` out of the back of the hand (dorsal) and ``+x`` toward
the thumb side for a right hand (the left hand is the mirror image in ``x``). Flexion bends a
link toward the palm (``-z``); abduction of a finger is positive toward the thumb (radial), so
the index spreads with positive and the pinky with negative abduction.
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Protocol

import numpy as np

FINGERS = ("thumb", "index", "middle", "ring", "pinky")
LONG_FINGERS = FINGERS[1:]

# --- sensors ------------------------------------------------------------------------------------

#: The 22-sensor record order (protocol notes §6; mask bits ascending, bit 7 never sent).
SENSORS_22: tuple[str, ...] = (
    "thumb_rotation", "thumb_mcp", "thumb_ip", "thumb_index_abd",
    "index_mcp", "index_pip", "index_dip",
    "middle_mcp", "middle_pip", "middle_dip", "index_middle_abd",
    "ring_mcp", "ring_pip", "ring_dip", "middle_ring_abd",
    "pinky_mcp", "pinky_pip", "pinky_dip", "ring_pinky_abd",
    "palm_arch", "wrist_pitch", "wrist_yaw",
)  # fmt: skip
#: The 18-sensor glove sends the same list without the four DIP sensors.
SENSORS_18: tuple[str, ...] = tuple(s for s in SENSORS_22 if not s.endswith("_dip"))

#: Software sensor-mask bit (protocol §6) of each sensor: bit = 4 * group + joint.
SENSOR_MASK_BIT: Mapping[str, int] = MappingProxyType(
    dict(zip(SENSORS_22, (0, 1, 2, 3, 4, 5, 6, 8, 9, 10, 11, 12, 13, 14, 15,
                          16, 17, 18, 19, 20, 21, 22), strict=True))
)  # fmt: skip
# --- joints -------------------------------------------------------------------------------------


class JointGroup(enum.Enum):
    """The groups calibration is scored by (DESIGN §6)."""

    FLEXION = "flexion"
    ABDUCTION = "abduction"
    THUMB = "thumb"
    DIP = "dip"
    WRIST = "wrist"


class Axis(enum.Enum):
    """The local axis a joint rotates about: flexion about ``x``, abduction about ``z``."""

    FLEX = "x"
    ABD = "z"


@dataclass(frozen=True, slots=True)
class Joint:
    """One published joint angle.

    ``lower``/``upper`` are the active range of motion in radians (calibration-literature §3);
    ``paper_sensors`` the sensors the paper's map uses (Table 2), empty for the DIP joints, which
    the paper derives from PIP; ``paper`` the paper's symbol.
    """

    name: str
    finger: str  # one of FINGERS, or "wrist"
    axis: Axis
    group: JointGroup
    lower: float
    upper: float
    paper_sensors: tuple[str, ...]
    paper: str

    @property
    def posture(self) -> bool:
        """True for the 23 posture joints the paper fits (not the wrist)."""
        return self.group is not JointGroup.WRIST


def _deg(lo: float, hi: float) -> tuple[float, float]:
    return float(np.radians(lo)), float(np.radians(hi))


_F, _A = Axis.FLEX, Axis.ABD
_FL, _AB, _TH, _DIP, _WR = (JointGroup.FLEXION, JointGroup.ABDUCTION, JointGroup.THUMB,
                            JointGroup.DIP, JointGroup.WRIST)  # fmt: skip

JOINTS: tuple[Joint, ...] = (
    Joint("thumb_tm_flex", "thumb", _F, _TH, *_deg(-15, 50), ("thumb_rotation", "thumb_index_abd"), "θT_x^0"),
    Joint("thumb_tm_abd", "thumb", _A, _TH, *_deg(0, 60), ("thumb_rotation", "thumb_index_abd"), "θT_z^0"),
    Joint("thumb_mcp", "thumb", _F, _TH, *_deg(-10, 55), ("thumb_mcp",), "θT_x^1"),
    Joint("thumb_ip", "thumb", _F, _TH, *_deg(-15, 80), ("thumb_ip",), "θT_x^2"),
    Joint("index_cmc", "index", _F, _FL, *_deg(0, 5), ("palm_arch",), "θI_x^0"),
    Joint("index_mcp", "index", _F, _FL, *_deg(-20, 90), ("index_mcp",), "θI_x^1"),
    Joint("index_pip", "index", _F, _FL, *_deg(0, 100), ("index_pip",), "θI_x^2"),
    Joint("index_dip", "index", _F, _DIP, *_deg(0, 80), (), "θI_x^3"),
    Joint("index_abd", "index", _A, _AB, *_deg(-10, 20), ("index_middle_abd",), "θI_z^1"),
    Joint("middle_mcp", "middle", _F, _FL, *_deg(-20, 90), ("middle_mcp",), "θM_x^1"),
    Joint("middle_pip", "middle", _F, _FL, *_deg(0, 100), ("middle_pip",), "θM_x^2"),
    Joint("middle_dip", "middle", _F, _DIP, *_deg(0, 80), (), "θM_x^3"),
    Joint("middle_abd", "middle", _A, _AB, *_deg(-10, 10), ("index_middle_abd", "middle_ring_abd"), "θM_z^1"),
    Joint("ring_cmc", "ring", _F, _FL, *_deg(0, 15), ("palm_arch",), "θR_x^0"),
    Joint("ring_mcp", "ring", _F, _FL, *_deg(-20, 90), ("ring_mcp",), "θR_x^1"),
    Joint("ring_pip", "ring", _F, _FL, *_deg(0, 100), ("ring_pip",), "θR_x^2"),
    Joint("ring_dip", "ring", _F, _DIP, *_deg(0, 80), (), "θR_x^3"),
    Joint("ring_abd", "ring", _A, _AB, *_deg(-15, 10), ("middle_ring_abd", "ring_pinky_abd"), "θR_z^1"),
    Joint("pinky_cmc", "pinky", _F, _FL, *_deg(0, 25), ("palm_arch",), "θP_x^0"),
    Joint("pinky_mcp", "pinky", _F, _FL, *_deg(-20, 90), ("pinky_mcp",), "θP_x^1"),
    Joint("pinky_pip", "pinky", _F, _FL, *_deg(0, 100), ("pinky_pip",), "θP_x^2"),
    Joint("pinky_dip", "pinky", _F, _DIP, *_deg(0, 80), (), "θP_x^3"),
    Joint("pinky_abd", "pinky", _A, _AB, *_deg(-25, 5), ("ring_pinky_abd",), "θP_z^1"),
    Joint("wrist_pitch", "wrist", _F, _WR, *_deg(-70, 60), ("wrist_pitch",), "wrist pitch"),
    Joint("wrist_yaw", "wrist", _A, _WR, *_deg(-20, 30), ("wrist_yaw",), "wrist yaw"),
)  # fmt: skip

JOINT_NAMES: tuple[str, ...] = tuple(j.name for j in JOINTS)
POSTURE_JOINTS: tuple[str, ...] = tuple(j.name for j in JOINTS if j.posture)
JOINT_INDEX: Mapping[str, int] = MappingProxyType({n: i for i, n in enumerate(JOINT_NAMES)})
JOINT_BY_NAME: Mapping[str, Joint] = MappingProxyType({j.name: j for j in JOINTS})
#: Lower and upper range of motion, radians, in JOINT_NAMES order.
JOINT_LOWER = np.array([j.lower for j in JOINTS])
JOINT_UPPER = np.array([j.upper for j in JOINTS])

#: The paper's default DIP/PIP coupling (DIP ≈ 2/3 PIP, calibration-literature §3).
DEFAULT_DIP_RATIO = 2.0 / 3.0
#: DIP joint → the PIP joint it is coupled to.
DIP_OF_PIP: Mapping[str, str] = MappingProxyType({f"{f}_dip": f"{f}_pip" for f in LONG_FINGERS})

#: The palm arch moves the three CMC joints together; weights relative to the pinky CMC. The
#: synthetic subject follows this synergy and the paper maps all three from one sensor.
ARCH_WEIGHTS: Mapping[str, float] = MappingProxyType(
    {"index_cmc": 0.2, "ring_cmc": 0.6, "pinky_cmc": 1.0}
)


class _SensesDip(Protocol):
    @property
    def measures_dip(self) -> bool: ...


def paper_sensors(joint: str, model: _SensesDip) -> tuple[str, ...]:
    """The sensors the paper's map uses for ``joint`` on ``model`` (a
    :class:`~handeyed.gloves.GloveModel`).

    DIP joints use their own sensor on 22-sensor gloves, and none on 18-sensor gloves (there they
    are ``dip_ratio`` × PIP).
    """
    j = JOINT_BY_NAME[joint]
    if j.group is JointGroup.DIP:
        return (joint,) if model.measures_dip else ()
    return j.paper_sensors


#: What each sensor physically measures, as a weighted sum of joint angles (the "joint under the
#: sensor" that a subject's per-sensor ``gain`` multiplies). Abduction sensors measure the spread
#: between two neighbouring fingers; the thumb-index sensor mostly the TM abduction.
SENSOR_PRIMARY: Mapping[str, Mapping[str, float]] = MappingProxyType(
    {
        "thumb_rotation": {"thumb_tm_flex": 1.0},
        "thumb_mcp": {"thumb_mcp": 1.0},
        "thumb_ip": {"thumb_ip": 1.0},
        "thumb_index_abd": {"thumb_tm_abd": 1.0},
        "index_mcp": {"index_mcp": 1.0},
        "index_pip": {"index_pip": 1.0},
        "index_dip": {"index_dip": 1.0},
        "middle_mcp": {"middle_mcp": 1.0},
        "middle_pip": {"middle_pip": 1.0},
        "middle_dip": {"middle_dip": 1.0},
        "index_middle_abd": {"index_abd": 1.0, "middle_abd": -1.0},
        "ring_mcp": {"ring_mcp": 1.0},
        "ring_pip": {"ring_pip": 1.0},
        "ring_dip": {"ring_dip": 1.0},
        "middle_ring_abd": {"middle_abd": 1.0, "ring_abd": -1.0},
        "pinky_mcp": {"pinky_mcp": 1.0},
        "pinky_pip": {"pinky_pip": 1.0},
        "pinky_dip": {"pinky_dip": 1.0},
        "ring_pinky_abd": {"ring_abd": 1.0, "pinky_abd": -1.0},
        "palm_arch": {"pinky_cmc": 1.0},
        "wrist_pitch": {"wrist_pitch": 1.0},
        "wrist_yaw": {"wrist_yaw": 1.0},
    }
)


def sensor_primary_matrix(sensors: tuple[str, ...] = SENSORS_22) -> np.ndarray:
    """Matrix ``A`` (len(sensors) × 25) with ``A @ angles`` = what each sensor measures, rad."""
    a = np.zeros((len(sensors), len(JOINT_NAMES)))
    for i, s in enumerate(sensors):
        for joint, w in SENSOR_PRIMARY[s].items():
            a[i, JOINT_INDEX[joint]] = w
    return a


# --- skeleton -----------------------------------------------------------------------------------

#: Link lengths as fractions of hand length (wrist crease to middle fingertip), after
#: Buchholz, Armstrong & Goldstein (1992) "Anthropometric data for describing the kinematics of
#: the human hand", Ergonomics 35(3). Order: metacarpal, proximal, middle, distal (thumb: no
#: middle phalanx, so metacarpal, proximal, distal).
LINK_LENGTHS: Mapping[str, tuple[float, ...]] = MappingProxyType(
    {
        "thumb": (0.251, 0.196, 0.158),
        "index": (0.374, 0.265, 0.143, 0.097),
        "middle": (0.373, 0.277, 0.170, 0.108),
        "ring": (0.336, 0.259, 0.165, 0.107),
        "pinky": (0.295, 0.206, 0.117, 0.093),
    }
)
#: Carpometacarpal base of each finger in the hand frame (right hand), fractions of hand length.
CMC_BASE: Mapping[str, tuple[float, float, float]] = MappingProxyType(
    {
        "thumb": (0.070, 0.060, -0.030),
        "index": (0.045, 0.020, 0.0),
        "middle": (0.012, 0.020, 0.0),
        "ring": (-0.020, 0.018, 0.0),
        "pinky": (-0.048, 0.012, 0.0),
    }
)
#: Metacarpal direction at rest (unit-normalised when used): the long fingers fan out slightly,
#: the thumb metacarpal points radially and a little palmar.
REST_DIRECTION: Mapping[str, tuple[float, float, float]] = MappingProxyType(
    {
        "thumb": (0.62, 0.76, -0.20),
        "index": (0.17, 1.0, 0.0),
        "middle": (0.04, 1.0, 0.0),
        "ring": (-0.08, 1.0, 0.0),
        "pinky": (-0.20, 1.0, 0.0),
    }
)
#: The thumb's nail faces partly sideways: its flexion axes are rolled by this much (radians)
#: about the metacarpal, so that thumb flexion moves across the palm.
THUMB_ROLL = float(np.radians(60.0))
#: Radius of each link cylinder, fraction of hand length (renderer and synthetic camera).
LINK_RADIUS: Mapping[str, float] = MappingProxyType(
    {"thumb": 0.050, "index": 0.042, "middle": 0.044, "ring": 0.041, "pinky": 0.036}
)

#: Names of the joint points of each finger's chain, base first. The last is the fingertip.
CHAIN_POINTS: Mapping[str, tuple[str, ...]] = MappingProxyType(
    {
        "thumb": ("thumb_cmc", "thumb_mcp", "thumb_ip", "thumb_tip"),
        **{f: (f"{f}_cmc", f"{f}_mcp", f"{f}_pip", f"{f}_dip", f"{f}_tip") for f in LONG_FINGERS},
    }
)
POINT_NAMES: tuple[str, ...] = ("wrist", *(p for f in FINGERS for p in CHAIN_POINTS[f]))


def _rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _frame_along(direction: tuple[float, float, float]) -> np.ndarray:
    """A rotation whose local ``+y`` is ``direction`` and local ``+z`` stays as dorsal as possible."""
    y = np.asarray(direction, float)
    y = y / np.linalg.norm(y)
    z0 = np.array([0.0, 0.0, 1.0])
    x = np.cross(y, z0)
    x /= np.linalg.norm(x)
    z = np.cross(x, y)
    return np.column_stack([x, y, z])


def angles_vector(angles: Mapping[str, float] | np.ndarray) -> np.ndarray:
    """A float array of all 25 joint angles (radians) in JOINT_NAMES order.

    Accepts that array itself or a mapping by name (missing joints are 0).
    """
    if isinstance(angles, np.ndarray):
        if angles.shape != (len(JOINT_NAMES),):
            raise ValueError(f"expected {len(JOINT_NAMES)} angles, got shape {angles.shape}")
        return angles.astype(float, copy=False)
    v = np.zeros(len(JOINT_NAMES))
    for name, value in angles.items():
        v[JOINT_INDEX[name]] = value
    return v


def link_table(link_scale: Mapping[str, tuple[float, ...]] | None = None) -> np.ndarray:
    """Link lengths as a (5, 4) array, fingers in :data:`FINGERS` order, metacarpal first
    (fractions of hand length; the thumb's fourth link, which it lacks, is 0).
    ``link_scale`` overrides :data:`LINK_LENGTHS` per finger."""
    lengths = {**LINK_LENGTHS, **(link_scale or {})}
    table = np.zeros((len(FINGERS), 4))
    for i, finger in enumerate(FINGERS):
        table[i, : len(lengths[finger])] = lengths[finger]
    return table


@dataclass(frozen=True, slots=True, eq=False)
class SkeletonPose:
    """The posed skeleton in the hand frame.

    ``points`` is (25, 3): every point of :data:`POINT_NAMES`, in units of the hand length
    given. ``links`` is (5, 4, 3, 3): per finger (:data:`FINGERS` order) the rotation of each
    link, metacarpal first (the thumb's fourth is its distal phalanx again). A link's local
    ``+y`` runs along the bone toward the fingertip, ``+z`` out of its dorsal side (the nail
    side) and ``+x`` is its flexion axis; for a left hand the frames are mirrored like the
    points (``+y`` and ``+z`` mirrored in ``x``, ``+x`` their cross product).
    """

    points: np.ndarray
    links: np.ndarray


def _angle_rows() -> np.ndarray:
    """The constant matrix ``A`` (30 × 25) with ``A @ angles`` = every rotation angle of the
    chains (radians): per finger (FINGERS order) the thumb's half abduction (local z), the
    metacarpal's flexion (local x: the thumb's TM flexion, a long finger's CMC arch), a long
    finger's abduction (local z), then the three cumulative flexions down the chain."""
    rows = np.zeros((30, len(JOINT_NAMES)))
    for i, finger in enumerate(FINGERS):
        if finger == "thumb":
            rows[i, JOINT_INDEX["thumb_tm_abd"]] = -0.5
            rows[5 + i, JOINT_INDEX["thumb_tm_flex"]] = -1.0
            flex: tuple[str, ...] = ("thumb_mcp", "thumb_ip")
        else:
            if f"{finger}_cmc" in JOINT_INDEX:  # the middle finger has no CMC joint
                rows[5 + i, JOINT_INDEX[f"{finger}_cmc"]] = -1.0
            rows[10 + i, JOINT_INDEX[f"{finger}_abd"]] = -1.0
            flex = (f"{finger}_mcp", f"{finger}_pip", f"{finger}_dip")
        for k in range(3):
            for name in flex[: k + 1]:
                rows[15 + 3 * i + k, JOINT_INDEX[name]] = -1.0
    return rows


def _rotation_slots(axes: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Rotations about ``axes`` (0: x, 1: y, 2: z), n of them, as a template (n, 3, 3) with the
    fixed 1 and 0 entries, and the flat indices of its varying entries: ``R.flat[slots] =
    (cos θ, cos θ, -sin θ, sin θ)`` (each a block of n values) makes ``R[k]`` the rotation by
    ``θ[k]``."""
    n = len(axes)
    template = np.zeros((n, 3, 3))
    slots = np.zeros((4, n), dtype=np.intp)
    for k, axis in enumerate(axes):
        i, j = [(1, 2), (2, 0), (0, 1)][axis]
        template[k, axis, axis] = 1.0
        slots[:, k] = [9 * k + 3 * a + b for a, b in ((i, i), (j, j), (i, j), (j, i))]
    return template, slots.ravel()


#: The chains' constant parts, per finger: the metacarpal's rest frame, the base point, the
#: thumb's roll (identity for the long fingers), and the default link lengths.
_REST = np.stack([_frame_along(REST_DIRECTION[f]) for f in FINGERS])
_BASE = np.array([CMC_BASE[f] for f in FINGERS])
_ROLL = np.stack([_rot_y(THUMB_ROLL) if f == "thumb" else np.eye(3) for f in FINGERS])
_LINKS = link_table()
_ANGLES = _angle_rows()
_ROT, _ROT_SLOTS = _rotation_slots((2,) * 5 + (0,) * 5 + (2,) * 5 + (0,) * 15)


def _point_sums(links: np.ndarray) -> np.ndarray:
    """The constant matrix ``P`` (25 × 20) with ``P @ Y`` = every point of POINT_NAMES less its
    finger's base, where ``Y`` (20 × 3) holds the links' unit directions (finger by finger,
    metacarpal first) and ``links`` a :func:`link_table`: each point is the sum of the links
    before it, each scaled by its length."""
    sums = np.zeros((len(POINT_NAMES), 4 * len(FINGERS)))
    row = 1  # the wrist's row stays 0
    for i, finger in enumerate(FINGERS):
        for k in range(len(CHAIN_POINTS[finger])):
            sums[row, 4 * i : 4 * i + k] = links[i, :k]
            row += 1
    return sums


#: Every point's finger base, POINT_NAMES order (the wrist at the origin).
_POINT_BASE = np.array([(0.0, 0.0, 0.0)] + [CMC_BASE[f] for f in FINGERS for _ in CHAIN_POINTS[f]])
_POINT_SUMS = _point_sums(_LINKS)
_LEFT = np.array([-1.0, 1.0, 1.0])


def skeleton_pose(
    angles: Mapping[str, float] | np.ndarray,
    *,
    hand_length: float = 1.0,
    hand: str = "right",
    links: np.ndarray | None = None,
) -> SkeletonPose:
    """The hand posed at ``angles`` (radians; the wrist angles are ignored: the hand frame
    moves with the hand): every point and every link's rotation (:class:`SkeletonPose`).

    The forward kinematics of the hand, vectorised over the five fingers. Each finger's
    metacarpal starts at its rest frame; the thumb's TM joint swings it radially by half its
    abduction (local ``z``), rolls it by :data:`THUMB_ROLL` (local ``y``), flexes it across the
    palm (local ``x``) and swings it by the other half; a long finger's metacarpal flexes with
    the palm arch. A long finger's abduction then turns the chain about the metacarpal's ``z``
    and each flexion bends the next link toward the palm about its ``x``. ``links`` is a
    :func:`link_table` (default :data:`LINK_LENGTHS`), ``hand_length`` the unit of ``points``.
    """
    theta = _ANGLES @ angles_vector(angles)
    cos, sin = np.cos(theta), np.sin(theta)
    rot = _ROT.copy()
    rot.ravel()[_ROT_SLOTS] = np.concatenate((cos, cos, -sin, sin))
    half_abd, meta_flex, abd = rot[:5], rot[5:10], rot[10:15]
    frames = np.empty((5, 4, 3, 3))
    meta = frames[:, 0] = _REST @ half_abd @ _ROLL @ meta_flex @ half_abd
    # Consecutive flexions about the same local x add up: link k is the chain frame (the
    # metacarpal turned by the abduction) turned about its x by the sum of the flexions before.
    frames[:, 1:] = (meta @ abd)[:, None] @ rot[15:].reshape(5, 3, 3, 3)
    sums = _POINT_SUMS if links is None else _point_sums(links)
    points = sums @ frames[..., 1].reshape(20, 3) + _POINT_BASE
    points *= float(hand_length)
    if hand == "left":
        points *= _LEFT
        frames *= _MIRROR_FRAME
    return SkeletonPose(points, frames)


#: Mirroring a rotation R in x (D R D, D = diag(-1, 1, 1)) negates these entries.
_MIRROR_FRAME = np.array([[1.0, -1.0, -1.0], [-1.0, 1.0, 1.0], [-1.0, 1.0, 1.0]])


def forward_kinematics(
    angles: Mapping[str, float] | np.ndarray,
    *,
    hand_length: float = 1.0,
    hand: str = "right",
    link_scale: Mapping[str, tuple[float, ...]] | None = None,
) -> dict[str, np.ndarray]:
    """3-D positions of every point in :data:`POINT_NAMES`, in the hand frame.

    ``angles`` are radians (wrist angles are ignored: the hand frame moves with the hand).
    Positions are in units of ``hand_length`` (pass millimetres to get millimetres).
    ``link_scale`` optionally overrides :data:`LINK_LENGTHS` per finger (a subject's own
    proportions). A left hand is the mirror image in ``x``. (:func:`skeleton_pose` gives the
    same points as one array, and the links' rotations.)
    """
    links = link_table(link_scale) if link_scale else None
    pose = skeleton_pose(angles, hand_length=hand_length, hand=hand, links=links)
    return dict(zip(POINT_NAMES, pose.points, strict=True))


def forearm_frame(pitch: float | np.ndarray, yaw: float | np.ndarray) -> np.ndarray:
    """The forearm's axes in the hand frame (right hand) at wrist ``pitch`` and ``yaw`` (radians,
    scalars or arrays of one shape S): a 3×3 (S×3×3) rotation whose columns are ``x`` (the
    wrist's flexion axis), ``y`` (along the forearm toward the hand: the elbow is at ``-y``) and
    ``z`` (out of the back of the forearm); the identity at 0, 0.

    The hand is the forearm turned about the forearm's ``x`` by ``-pitch`` (flexion bends the
    palm toward the forearm's front, as a finger flexes), then about the hand's own ``z``
    (the axis through the back of the hand) by ``-yaw`` (positive toward the thumb, as a
    finger's abduction), so the forearm's frame in the hand's is ``R_z(yaw) R_x(pitch)``.
    """
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    zero = np.zeros_like(cp)
    rows = ((cy, -sy * cp, sy * sp), (sy, cy * cp, -cy * sp), (zero, sp, cp))
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def wrist_angles(forearm_y: np.ndarray) -> tuple[float, float]:
    """(pitch, yaw), radians: the inverse of :func:`forearm_frame` for the forearm's axis
    ``forearm_y`` (a unit 3-vector in the right hand's frame, pointing from the elbow to the
    wrist). Pitch is the axis' elevation out of the back-of-hand plane, yaw its turn within it.
    """
    x, y, z = (float(v) for v in forearm_y)
    return float(np.arcsin(np.clip(z, -1.0, 1.0))), float(np.arctan2(-x, y))


def clip_to_range(angles: np.ndarray) -> np.ndarray:
    """``angles`` (radians, JOINT_NAMES order) clipped to the active range of motion."""
    return np.clip(angles, JOINT_LOWER, JOINT_UPPER)


def within_range(joint: str, value: float, margin: float = 0.0) -> bool:
    """Whether ``value`` (radians) lies within ``margin`` (radians) of ``joint``'s range of
    motion."""
    j = JOINT_BY_NAME[joint]
    return j.lower - margin <= value <= j.upper + margin
