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
    proportions). A left hand is the mirror image in ``x``.
    """
    a = angles_vector(angles)
    q = {name: float(a[i]) for name, i in JOINT_INDEX.items()}
    lengths = link_scale or LINK_LENGTHS
    points: dict[str, np.ndarray] = {"wrist": np.zeros(3)}
    for finger in FINGERS:
        names = CHAIN_POINTS[finger]
        base = np.asarray(CMC_BASE[finger], float)
        rot = _frame_along(REST_DIRECTION[finger])
        links = lengths[finger]
        points[names[0]] = base
        if finger == "thumb":
            # TM joint: abduction swings the metacarpal radially (about local z), flexion
            # carries it across the palm (about the rolled local x).
            rot = rot @ _rot_z(-q["thumb_tm_abd"] * 0.5) @ _rot_y(THUMB_ROLL)
            rot = rot @ _rot_x(-q["thumb_tm_flex"]) @ _rot_z(-q["thumb_tm_abd"] * 0.5)
            flex: tuple[float, ...] = (q["thumb_mcp"], q["thumb_ip"])
        else:
            cmc = q.get(f"{finger}_cmc", 0.0)
            rot = rot @ _rot_x(-cmc)
            flex = (q[f"{finger}_mcp"], q[f"{finger}_pip"], q[f"{finger}_dip"])
        pos = base + rot[:, 1] * links[0]
        points[names[1]] = pos
        if finger != "thumb":
            rot = rot @ _rot_z(-q[f"{finger}_abd"])
        for k, theta in enumerate(flex):
            rot = rot @ _rot_x(-theta)
            pos = pos + rot[:, 1] * links[k + 1]
            points[names[k + 2]] = pos
    scale = float(hand_length)
    mirror = np.array([-1.0, 1.0, 1.0]) if hand == "left" else np.ones(3)
    return {k: v * scale * mirror for k, v in points.items()}


def clip_to_range(angles: np.ndarray) -> np.ndarray:
    """``angles`` (radians, JOINT_NAMES order) clipped to the active range of motion."""
    return np.clip(angles, JOINT_LOWER, JOINT_UPPER)
