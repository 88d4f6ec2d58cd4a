"""Fit a user's sensor→angle map from calibration captures (Hand-Eye paper §7, and beyond).

A calibration session gives, per capture, the glove counts (mean over the hold) and the joint
angles vision measured. :func:`fit_profile` fits every joint with every requested model,
scores each by K-fold cross-validated RMSE, keeps the best per joint, and returns a profile dict
in the calibration-file format of DESIGN §4.4 together with the per-model scores.

Models (angle = gain × (intercept + coef · φ(sensors)), counts raw):

- ``linear``  — one sensor, the paper's eqs 6-8 (Table 2 one-to-one joints);
- ``linear2`` — two sensors, the paper's eqs 12-15 (Table 2 one-to-two joints);
- ``ridge``   — linear features over *all* live sensors of the glove (many-to-many), penalty
  chosen by exact leave-one-out inside each training set;
- ``poly``    — quadratic features over the joint's paper sensors and its neighbours
  (:data:`POLY_SENSORS`), ridge-penalised the same way, so it cannot run away on few captures;
- ``ratio``   — the DIP joints of 18-sensor gloves: DIP = ``dip_ratio`` × PIP, the ratio fitted
  by least squares through the origin on the captures where vision measured both.

The per-joint choice: the model with the lowest CV RMSE wins, unless a simpler model (order
``linear``/``linear2`` < ``ridge`` < ``poly``) is within one standard error of the paired
per-capture difference in squared error — then the simpler one is kept (the one-SE rule).

Pure and CPU-bound: callers on the event loop run it with ``asyncio.to_thread``.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

import numpy as np

from handeyed.calibration.fit_models import (
    Standardiser,
    feature_map,
    fit_features,
    fit_linear2_paper,
    fit_linear_paper,
)
from handeyed.calibration.fit_prior import (
    ABDUCTION_MCP_SD,
    THUMB_CROSS_SD,
    Posterior,
    Prior,
    build_prior,
    cross_validate,
    mapped_var,
    posterior,
    sensor_scales,
    to_raw,
)
from handeyed.calibration.fit_robust import gross_labels
from handeyed.calibration.sensor_faults import find_sensor_faults
from handeyed.errors import CalibrationError
from handeyed.gloves import GLOVE_MODELS
from handeyed.hand import (
    ARCH_WEIGHTS,
    DEFAULT_DIP_RATIO,
    DIP_OF_PIP,
    JOINT_BY_NAME,
    JOINT_NAMES,
    LONG_FINGERS,
    SENSOR_PRIMARY,
    SENSORS_22,
    JointGroup,
)
from handeyed.profile.format import JointMap, Profile
from handeyed.profile.store import shipped_generic_path

__all__ = [
    "MODELS",
    "POLY_SENSORS",
    "FitData",
    "FitResult",
    "JointFit",
    "JointPosterior",
    "fit_joint",
    "fit_linear2_paper",
    "fit_linear_paper",
    "fit_profile",
    "profile_for_model",
]

#: Models :func:`fit_profile` knows, simplest first (the order the one-SE rule prefers).
#: ``coupled`` is linear over the joint's cross-coupling neighbourhood (:data:`POLY_SENSORS`):
#: the paper's sensors plus the ones known to leak into them (the correction-terms idea of
#: the literature). A glove's cross-talk is close to linear in the neighbouring joints, so
#: this extrapolates as well as the paper's map while removing the coupling. It is written to
#: the calibration file as a ``ridge`` model over those sensors.
MODELS: tuple[str, ...] = ("linear", "linear2", "coupled", "ridge", "poly")
#: ``implied`` is not requested: it is the map of a joint whose own sensors are faulty, linear
#: over the sensors of the joints it follows (:data:`PROXY_JOINT`) and its neighbourhood.
_SIMPLICITY = {
    "linear": 0, "linear2": 0, "ratio": 0, "implied": 0, "coupled": 1, "ridge": 2, "poly": 3,
}  # fmt: skip
#: The calibration file's model name for a fitter model (the file knows four).
FILE_MODEL = {"coupled": "ridge", "implied": "ridge"}
#: The labelled captures a joint needs before its folds are cross-validated at all.
MIN_CAPTURES = 4
#: The labels a joint needs before richer models compete with the paper's map by
#: cross-validation; with fewer, it keeps the posterior of the paper's map (the prior carries
#: it; with no label at all it is the population's map). Measured on saved ``handeyed
#: evaluate`` sessions (5–18 vision labels per joint): letting every prior-regularised model
#: compete made the held-out error worse than the paper's posterior on 3 of 4 subjects
#: (all joints 2.71 → 2.97°, 3.18 → 3.81°), choosing by evidence instead worse still; with the
#: oracle's 55 labels per joint the choice helps. A video session has hundreds.
CHOICE_MIN_LABELS = 30
#: A model richer than the paper's competes only with at least this many labels per
#: coefficient. The prior keeps a rich model from swinging on few labels, but cross-validation
#: scores it only inside the poses the calibration covered: on saved sessions with true angles
#: (55 prompted captures), `ridge` over 22 sensors won CV for ring and pinky abduction
#: (1.9° vs `coupled` 2.1°) yet was worse on held-out random poses (2.7° vs 1.3°).
ROWS_PER_COEF = 3
#: A simpler model within this fraction of the best CV mean squared error (on top of one
#: standard error) is kept: a 1 % (0.5 % of RMSE) gain is not worth a richer map, and with the
#: robust loss the paired per-label errors can be nearly identical, making the SE vanish.
CHOICE_TIE_FRACTION = 0.01
#: Weight of the prior DIP/PIP ratio (2/3) when fitting a finger's ratio, in rad² of PIP: as
#: much as three captures with the PIP at 30°.
RATIO_PRIOR_RAD2 = 3 * np.radians(30.0) ** 2
#: A capture whose labels are gross on at least this fraction of its labelled joints (and on
#: three or more) is a wrong pose or a glove/vision mismatch: it is excluded as a whole.
WHOLE_CAPTURE_FRACTION = 0.5


def _poly_neighbourhoods() -> dict[str, tuple[str, ...]]:
    """Sensors of each joint's ``poly`` model: its paper sensors first, then the neighbours.

    Why these neighbours (calibration-literature §2, "known cross-couplings"): abduction
    sensors move with the flexion of the neighbouring MCPs and with the next abduction sensor
    (whose own MCPs then matter too); the thumb's rotation and abduction sensors mix with each
    other, with thumb MCP flexion, and the thumb-index web sensor with index MCP flexion;
    the palm-arch sensor is pulled by ring and pinky MCP flexion; a flexion sensor's fabric is
    pulled by the next joint of the same finger.
    """
    mcps = ("index_mcp", "middle_mcp", "ring_mcp", "pinky_mcp")
    table: dict[str, tuple[str, ...]] = {
        "thumb_tm_flex": ("thumb_rotation", "thumb_index_abd", "thumb_mcp", "index_mcp"),
        "thumb_tm_abd": ("thumb_rotation", "thumb_index_abd", "thumb_mcp", "index_mcp"),
        "thumb_mcp": ("thumb_mcp", "thumb_rotation", "thumb_ip"),
        "thumb_ip": ("thumb_ip", "thumb_mcp"),
        "index_abd": ("index_middle_abd", "middle_ring_abd", *mcps[:3]),
        "middle_abd": ("index_middle_abd", "middle_ring_abd", *mcps[:3]),
        "ring_abd": ("middle_ring_abd", "ring_pinky_abd", *mcps[1:]),
        "pinky_abd": ("ring_pinky_abd", "middle_ring_abd", *mcps[1:]),
        "wrist_pitch": ("wrist_pitch", "wrist_yaw"),
        "wrist_yaw": ("wrist_yaw", "wrist_pitch"),
    }
    for cmc in ("index_cmc", "ring_cmc", "pinky_cmc"):
        table[cmc] = ("palm_arch", "ring_mcp", "pinky_mcp")
    for f in LONG_FINGERS:
        table[f"{f}_mcp"] = (f"{f}_mcp", f"{f}_pip")
        table[f"{f}_pip"] = (f"{f}_pip", f"{f}_mcp", f"{f}_dip")
        table[f"{f}_dip"] = (f"{f}_dip", f"{f}_pip")
    return table


#: Joint → sensors of its ``poly`` model (those the glove has and that are alive are used).
POLY_SENSORS: dict[str, tuple[str, ...]] = _poly_neighbourhoods()


def _coupled_neighbourhoods() -> dict[str, tuple[str, ...]]:
    """Sensors of each joint's ``coupled`` model: the paper's, then the direct leaks into them.

    Leaner than the ``poly`` neighbourhoods, so the model stays fittable from the few captures
    one view provides: an abduction sensor sits between two fingers and is pulled by *their*
    MCP flexion, and measures a spread, so a finger's own angle also needs the next spread
    sensor; the palm arch by ring and pinky MCP flexion.
    """
    # The thumb: the rotation and thumb-index sensors mix the two TM axes and feel thumb MCP
    # and index MCP flexion (docs/subject.md); the prior keeps the terms the views do not
    # identify at the population's (zero) instead of letting them extrapolate.
    thumb = ("thumb_rotation", "thumb_index_abd", "thumb_mcp", "index_mcp")
    table = {
        "thumb_tm_flex": thumb,
        "thumb_tm_abd": thumb,
        "thumb_ip": ("thumb_ip", "thumb_mcp"),
        "index_abd": ("index_middle_abd", "middle_ring_abd", "index_mcp", "middle_mcp"),
        # The middle and ring fingers sit between two spread sensors already: only their
        # own MCP is added (the neighbours' MCPs overfit the few back-view captures).
        "middle_abd": ("index_middle_abd", "middle_ring_abd", "middle_mcp"),
        "ring_abd": ("middle_ring_abd", "ring_pinky_abd", "ring_mcp"),
        "pinky_abd": ("ring_pinky_abd", "middle_ring_abd", "ring_mcp", "pinky_mcp"),
    }  # fmt: skip
    for cmc in ("index_cmc", "ring_cmc", "pinky_cmc"):
        table[cmc] = ("palm_arch", "ring_mcp", "pinky_mcp")
    return table


#: Joint → sensors of its ``coupled`` model; joints not listed have no ``coupled`` candidate.
COUPLED_SENSORS: dict[str, tuple[str, ...]] = _coupled_neighbourhoods()


def _proxy_joints() -> dict[str, str]:
    """The joint whose population map stands in for a joint whose own sensors are faulty.

    The long fingers share one closure level (docs/subject.md, synergies), so a finger's MCP or
    PIP follows its neighbour's; the thumb's MCP and IP flex together. (On a glove with DIP
    sensors a PIP follows its own DIP first: PIP = DIP / the fitted ratio.) Abduction, the CMC
    joints and the wrist have no such partner: their implied map has a zero-mean prior and
    rests on the labels and the neighbourhood's sensors alone.
    """
    partner = {"index": "middle", "middle": "ring", "ring": "middle", "pinky": "ring"}
    table = {"thumb_mcp": "thumb_ip", "thumb_ip": "thumb_mcp"}
    for f, g in partner.items():
        table[f"{f}_mcp"] = f"{g}_mcp"
        table[f"{f}_pip"] = f"{g}_pip"
    return table


#: Joint → the joint whose population map its implied map starts from (see above).
PROXY_JOINT: dict[str, str] = _proxy_joints()


# --- value types ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class FitData:
    """What a calibration session gives the fitter.

    ``counts`` ``(n, S)``: the glove counts per capture (mean over the hold), columns in
    ``sensors`` (record) order. ``angles`` ``(n, 25)``: measured joint angles in radians, columns
    in :data:`handeyed.hand.JOINT_NAMES` order, NaN where not measured. ``weights`` ``(n, 25)``:
    vision confidence 0..1 per label (0 = ignore), ``None`` = all 1. ``groups`` ``(n,)``:
    rows that are not independent share a group id (frames of the same second of video) and
    are held out together in cross-validation; ``None`` = every row its own. ``stamps_ns``
    ``(n,)``: a video frame's camera stamp (ns), -1 for a still capture; ``None`` = no video.
    """

    sensors: tuple[str, ...]
    counts: np.ndarray
    angles: np.ndarray
    weights: np.ndarray | None = None
    glove_model: str = "cg2-22"
    hand: str = "right"
    subject: str = ""
    groups: np.ndarray | None = None
    stamps_ns: np.ndarray | None = None

    def __post_init__(self) -> None:
        unknown = [s for s in self.sensors if s not in SENSORS_22]
        if unknown:
            raise CalibrationError(f"fit data: unknown sensor name(s) {unknown}")
        if len(set(self.sensors)) != len(self.sensors):
            raise CalibrationError("fit data: sensor names repeat")
        n = np.shape(self.counts)[0] if np.ndim(self.counts) == 2 else -1
        if np.shape(self.counts) != (n, len(self.sensors)):
            raise CalibrationError(
                f"fit data: counts must be (captures, {len(self.sensors)} sensors), "
                f"got {np.shape(self.counts)}"
            )
        if np.shape(self.angles) != (n, len(JOINT_NAMES)):
            raise CalibrationError(
                f"fit data: angles must be ({n} captures, {len(JOINT_NAMES)} joints), "
                f"got {np.shape(self.angles)}"
            )
        if self.weights is not None and np.shape(self.weights) != (n, len(JOINT_NAMES)):
            raise CalibrationError(
                f"fit data: weights must be the shape of angles {(n, len(JOINT_NAMES))}, "
                f"got {np.shape(self.weights)}"
            )
        if self.groups is not None and np.shape(self.groups) != (n,):
            raise CalibrationError(
                f"fit data: groups must be one id per capture ({n},), got {np.shape(self.groups)}"
            )
        if self.stamps_ns is not None and np.shape(self.stamps_ns) != (n,):
            raise CalibrationError(
                f"fit data: stamps must be one per capture ({n},), got {np.shape(self.stamps_ns)}"
            )
        if not np.all(np.isfinite(self.counts)):
            raise CalibrationError("fit data: counts contain NaN or infinity")
        if self.hand not in ("right", "left"):
            raise CalibrationError(f"fit data: hand must be 'right' or 'left', got {self.hand!r}")

    @property
    def n(self) -> int:
        """Number of captures."""
        return int(np.shape(self.counts)[0])

    @property
    def measures_dip(self) -> bool:
        return "index_dip" in self.sensors

    @property
    def max_count(self) -> int:
        """Largest count a healthy channel sends (255 for 8-bit gloves, 4094 for the CG III)."""
        model = GLOVE_MODELS.get(self.glove_model)
        if model is not None:
            return model.max_count
        return 255 if float(np.max(self.counts, initial=0.0)) <= 255.0 else 4094

    @property
    def bits(self) -> int:
        model = GLOVE_MODELS.get(self.glove_model)
        if model is not None:
            return model.bits
        return 8 if self.max_count == 255 else 12


@dataclass(frozen=True)
class JointFit:
    """One model fitted to one joint.

    ``intercept`` (radians) and ``coef`` (radians per count, per count² for the quadratic
    terms) are in the profile's layout over ``features`` of ``sensors``. ``n`` labelled
    captures used; ``rmse_deg`` in-sample and ``cv_rmse_deg`` K-fold cross-validated RMSE in
    degrees; ``r2`` in-sample coefficient of determination; ``lam`` the ridge penalty chosen
    (on standardised features, 0 for plain least squares; the prior's fits leave it 0);
    ``note`` why the model differs from what was asked (faulty sensor fallbacks), else empty;
    ``sd_deg`` the posterior sd of the mapped angle in degrees, RMS over every capture of the
    session (the map's own uncertainty: the prior's spread where labels are few, shrinking as
    they add up); ``noise_deg`` the label noise sd the evidence chose; ``downweighted`` the
    labels the robust loss gave less than half their weight.
    """

    model: str
    sensors: tuple[str, ...]
    features: str
    intercept: float
    coef: tuple[float, ...]
    n: int
    rmse_deg: float
    r2: float
    cv_rmse_deg: float
    lam: float = 0.0
    note: str = ""
    sd_deg: float = 0.0
    noise_deg: float = 0.0
    downweighted: int = 0
    log_evidence: float = 0.0

    def entry(self, gain: float = 1.0) -> dict[str, Any]:
        """This fit as a ``joints`` entry of the calibration file."""
        return {
            "model": FILE_MODEL.get(self.model, self.model),
            "sensors": list(self.sensors),
            "features": self.features,
            "intercept": float(self.intercept),
            "coef": [float(c) for c in self.coef],
            "gain": float(gain),
            "fit": {
                "n": int(self.n),
                "rmse_deg": _finite(self.rmse_deg),
                "r2": _finite(self.r2),
                "cv_rmse_deg": _finite(self.cv_rmse_deg),
                "sd_deg": _finite(self.sd_deg),
                "noise_deg": _finite(self.noise_deg),
                **({"fitter_model": self.model} if self.model in FILE_MODEL else {}),
            },
        }


@dataclass(frozen=True)
class JointPosterior:
    """The posterior of one joint's chosen map, in its prior's centred coordinates: what it
    would take to know the map better (:mod:`handeyed.calibration.uncertainty`).

    ``design`` ``(n, 1 + p)``: the map's design row at every capture of the fit's data (the
    poses the session visited); ``rows`` the captures labelled for the joint and ``weights``
    their label weights (confidence × robust weight); ``cov`` the posterior covariance of
    the coefficients (radians² for the angle at the centre, per count or count² for the
    slopes and curvatures); ``precision`` what a label of weight 1 adds to the
    coefficients' precision per design row outer product: 1 / (noise variance × design
    effect), rad⁻² (0 without labels); ``theta`` the posterior mean of the coefficients
    (the mapped angle is ``design @ theta``, radians) and ``noise_rad`` the labels' noise sd
    at weight 1 (None: not kept).
    """

    design: np.ndarray
    rows: np.ndarray
    weights: np.ndarray
    cov: np.ndarray
    precision: float
    theta: np.ndarray | None = None
    noise_rad: float | None = None

    def reading_rad(self) -> np.ndarray:
        """The map's angle (radians) at every capture of the fit's data: what the glove reads
        there (ValueError when the posterior's mean was not kept)."""
        if self.theta is None:
            raise ValueError("the posterior's mean is not kept: no reading")
        return np.asarray(self.design @ self.theta)

    def variance_rad2(self) -> np.ndarray:
        """The posterior variance (radians²) of the map's angle at every capture."""
        return mapped_var(self.design, self.cov)

    @functools.cached_property
    def moments(self) -> np.ndarray:
        """The mean outer product of the design rows, ``(1 + p, 1 + p)``: the mean posterior
        variance of the mapped angle over the poses is ``sum(cov * moments)``."""
        n = max(len(self.design), 1)
        return np.asarray(self.design.T @ self.design / n)

    @classmethod
    def of(cls, post: Posterior, design: np.ndarray, rows: np.ndarray,
           w: np.ndarray) -> JointPosterior:  # fmt: skip
        """From a joint's ``post`` given the labels of ``rows`` (weights ``w``), with the
        ``design`` rows of every capture."""
        noise2 = post.noise_rad**2 * post.design_effect
        return cls(design, rows, w * post.robust, post.cov, 1.0 / noise2 if noise2 > 0 else 0.0,
                   post.theta, post.noise_rad)  # fmt: skip


@dataclass(frozen=True)
class FitResult:
    """Everything :func:`fit_profile` found.

    ``profile`` the draft calibration file (JSON-ready dict) with the chosen model per joint
    (:func:`handeyed.calibration.refit.fit_session` validates it into a
    :class:`~handeyed.profile.Profile`); ``per_model``
    ``{model: {joint: JointFit}}`` for every model that could be fitted to each joint;
    ``chosen`` ``{joint: model}``; ``paper`` ``{joint: model}`` naming the ``per_model`` entry
    that stands for the paper's map (``linear``/``linear2`` per Table 2, or the fallback when its
    sensors are dead); ``excluded_captures`` ``[(capture index, reason)]``; ``dead_sensors``
    ``[(sensor, reason)]`` every faulty sensor (dead, stuck, or not following its joint:
    :mod:`handeyed.calibration.sensor_faults`); ``dip_ratio`` per long finger;
    ``unfitted`` ``[(joint, reason)]`` for joints left out of the profile; ``notes``
    ``{joint: text}`` for fallbacks;
    ``excluded_labels`` every ``(capture, joint)`` label left out as gross; ``n_captures`` and
    ``folds`` what the fit saw; ``posteriors`` ``{joint: JointPosterior}`` of the chosen map of
    every joint fitted by a posterior (not a DIP ratio).
    """

    profile: dict[str, Any]
    per_model: dict[str, dict[str, JointFit]]
    chosen: dict[str, str]
    paper: dict[str, str]
    excluded_captures: list[tuple[int, str]]
    dead_sensors: list[tuple[str, str]]
    dip_ratio: dict[str, float]
    unfitted: list[tuple[str, str]] = field(default_factory=list)
    notes: dict[str, str] = field(default_factory=dict)
    excluded_labels: list[tuple[int, str]] = field(default_factory=list)
    n_captures: int = 0
    folds: int = 0
    posteriors: dict[str, JointPosterior] = field(default_factory=dict)

    def fit_of(self, joint: str, model: str | None = None) -> JointFit:
        """The fit of ``joint`` under ``model`` (default: the chosen one)."""
        name = model or self.chosen[joint]
        return self.per_model[name][joint]


Progress = Callable[[int, int, str], None]


def _finite(v: float) -> float:
    # JSON has no NaN: a statistic that cannot be computed (one capture, no spread) is 0
    return float(v) if np.isfinite(v) else 0.0


# --- one joint, one model ------------------------------------------------------------------------


def fit_joint(
    model: str, x: np.ndarray, y: np.ndarray, w: np.ndarray | None = None
) -> tuple[float, np.ndarray]:
    """Fit one model to one joint: ``(intercept, coef)`` in the profile's raw-count layout.

    ``x`` counts of the model's sensors ``(n, k)`` (``(n,)`` for one sensor), ``y`` angles in
    radians ``(n,)`` (NaN = not measured, skipped), ``w`` confidence weights or ``None``.
    ``linear`` needs one sensor, ``linear2`` two; unweighted they are the paper's closed forms
    (eqs 7-8, 13-15); ``ridge`` uses linear features of all given sensors, ``poly`` quadratic
    features, both with the penalty chosen by leave-one-out.
    """
    x = np.asarray(x, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    y = np.asarray(y, dtype=float)
    if x.shape[0] != y.shape[0]:
        raise CalibrationError(f"{x.shape[0]} sample rows of counts but {y.shape[0]} labels")
    need = {"linear": 1, "linear2": 2}.get(model)
    if model not in MODELS:
        raise CalibrationError(f"unknown model {model!r} (known: {', '.join(MODELS)})")
    if need is not None and x.shape[1] != need:
        raise CalibrationError(f"model {model!r} takes {need} sensor(s), got {x.shape[1]}")
    if need is not None and w is None:
        keep = np.isfinite(y)
        if model == "linear":
            alpha, beta = fit_linear_paper(x[keep, 0], y[keep])
            return alpha, np.array([beta])
        alpha, beta, gamma = fit_linear2_paper(x[keep, 0], x[keep, 1], y[keep])
        return alpha, np.array([beta, gamma])
    if model == "coupled":
        model = "ridge"  # the same fit; the caller chose the neighbourhood's sensors
    features = "quadratic" if model == "poly" else "linear"
    intercept, coef, _ = fit_features(feature_map(x, features), y, w, ridge=need is None)
    return intercept, coef


# --- the whole profile ---------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class _Spec:
    """One candidate model for one joint."""

    model: str
    sensors: tuple[str, ...]
    features: str
    ridge: bool
    note: str = ""
    #: the joint whose population map (× ``proxy_factor``) is the prior mean (a faulty-sensor
    #: fallback), else ""
    proxy: str = ""
    proxy_factor: float = 1.0


def _fold_ids(n: int, seed: int, groups: np.ndarray | None = None) -> np.ndarray:
    """Rank of each capture in one seeded permutation (of its group, when ``groups`` are
    given: a group's captures share a rank); a joint's folds follow this order."""
    if groups is None:
        rank = np.empty(n, dtype=np.int64)
        rank[np.random.default_rng(seed).permutation(n)] = np.arange(n)
        return rank
    ids, member = np.unique(np.asarray(groups), return_inverse=True)
    order = np.empty(len(ids), dtype=np.int64)
    order[np.random.default_rng(seed).permutation(len(ids))] = np.arange(len(ids))
    return order[member]


def _folds(ranks: np.ndarray, folds: int) -> np.ndarray:
    """The fold of each of a joint's captures from their ranks: rank by rank in turn, so a
    group (one rank) stays in one fold."""
    ids, member = np.unique(ranks, return_inverse=True)
    return member % max(min(folds, len(ids)), 1)


def _specs(
    joint: str, data: FitData, live: set[str], models: Sequence[str],
    dip_ratio: dict[str, float],
) -> list[_Spec]:  # fmt: skip
    """The candidate models for ``joint`` on this glove with these live sensors."""
    paper = paper_sensors_of(joint, data)
    if not paper:
        return []  # an 18-sensor DIP joint: the ratio model, fitted separately
    all_live = tuple(s for s in data.sensors if s in live)
    specs: list[_Spec] = []
    alive = tuple(s for s in paper if s in live)
    if not alive:
        implied = _implied_spec(joint, data, live, paper, dip_ratio)
        return [implied] if implied is not None else []
    paper_name = "linear" if len(paper) == 1 else "linear2"
    if paper_name in models:
        if alive == paper:
            specs.append(_Spec(paper_name, paper, "linear", ridge=False))
        else:
            dead = ", ".join(s for s in paper if s not in live)
            note = f"paper sensor {dead} faulty: linear on {alive[0]}"
            specs.append(_Spec("linear", alive, "linear", False, note))
    if "ridge" in models and all_live and not any(s.model == "ridge" for s in specs):
        specs.append(_Spec("ridge", all_live, "linear", ridge=True))
    hood = tuple(s for s in POLY_SENSORS.get(joint, ()) if s in live and s in data.sensors)
    near = tuple(s for s in COUPLED_SENSORS.get(joint, ()) if s in live and s in data.sensors)
    if "coupled" in models and len(near) > len(alive) and near[: len(alive)] == alive:
        specs.append(_Spec("coupled", near, "linear", ridge=True))
    if "poly" in models and hood:
        specs.append(_Spec("poly", hood, "quadratic", ridge=True))
    return specs


#: A richer candidate's every sensor must move over the joint's labelled captures by at least
#: this share of its movement over the whole session (standard deviation of counts). A sensor
#: held still while the joint was labelled (the index MCP during the thumb's segments of a
#: video) leaves its coefficient to the prior alone, and cross-validation on those captures
#: cannot see the map swing once that sensor moves.
IDENTIFIABLE_SPREAD = 0.3


def _identifiable(spec: _Spec, x_all: np.ndarray, rows: np.ndarray, col: dict[str, int]) -> bool:
    """Whether the captures in ``rows`` move every sensor of ``spec`` (see
    :data:`IDENTIFIABLE_SPREAD`)."""
    if len(rows) < 2:
        return True
    cols = np.array([col[s] for s in spec.sensors], dtype=np.intp)
    whole = x_all[:, cols].std(axis=0)
    mine = x_all[np.ix_(rows, cols)].std(axis=0)
    return bool(np.all((whole == 0) | (mine >= IDENTIFIABLE_SPREAD * whole)))


def _implied_spec(
    joint: str, data: FitData, live: set[str], paper: tuple[str, ...],
    dip_ratio: dict[str, float],
) -> _Spec | None:  # fmt: skip
    """The map of a joint whose paper sensors are all faulty: linear over the sensors of the
    joint it follows (:data:`PROXY_JOINT`, whose population map is the prior mean) and its own
    neighbourhood (:data:`POLY_SENSORS`); ``None`` when none of them is alive."""
    proxy, factor = PROXY_JOINT.get(joint, ""), 1.0
    own_dip = joint.replace("_pip", "_dip")
    if joint.endswith("_pip") and data.measures_dip and own_dip in live:
        # the hand's own coupling: DIP = ratio × PIP, so PIP = DIP sensor's map / ratio
        proxy, factor = own_dip, 1.0 / dip_ratio[JOINT_BY_NAME[joint].finger]
    proxy_sensors = paper_sensors_of(proxy, data) if proxy else ()
    if not proxy_sensors or not all(s in live for s in proxy_sensors):
        proxy, proxy_sensors = "", ()
    # the other long fingers' same joint: they share the closure level with this one (not
    # needed when the finger's own DIP stands in)
    kind = joint.split("_", 1)[1]
    others = tuple(f"{f}_{kind}" for f in LONG_FINGERS) \
        if kind in ("mcp", "pip") and proxy != own_dip else ()  # fmt: skip
    hood = tuple(
        s for s in (*POLY_SENSORS.get(joint, ()), *others) if s in live and s in data.sensors
    )
    sensors = tuple(dict.fromkeys((*proxy_sensors, *hood)))
    if not sensors:
        return None
    dead = ", ".join(paper)
    via = f"{proxy}'s population map" + (f" / {1 / factor:.3f}" if factor != 1.0 else "")
    via = f"{via} and " if proxy else ""
    note = f"paper sensor {dead} faulty: implied by {via}{', '.join(sensors)}"
    return _Spec("implied", sensors, "linear", True, note, proxy, factor)


def _measures(sensor: str, joint: str) -> bool:
    """Whether ``sensor`` measures ``joint`` itself, so that the population's slope on it
    varies between users as a gain does: the joint is under the sensor, or it is a CMC joint
    and the sensor is the palm arch's, which moves the three CMC joints together (the arch
    synergy, :data:`~handeyed.hand.ARCH_WEIGHTS`; the paper maps all three from that sensor).
    A slope on any other sensor is a cross-coupling, known only to be small."""
    primary = SENSOR_PRIMARY[sensor]
    return joint in primary or (joint in ARCH_WEIGHTS and any(j in ARCH_WEIGHTS for j in primary))


def _documented_couplings() -> dict[str, dict[str, float]]:
    """Joint → {sensor: prior sd of the joint's slope on it} where a documented coupling is
    tighter than :data:`~handeyed.calibration.fit_prior.CROSS_SD`: a long finger's abduction
    on the MCP sensors (its spread sensors' pull by the neighbouring knuckles,
    :data:`~handeyed.calibration.fit_prior.ABDUCTION_MCP_SD`), a thumb TM map on the index and
    thumb MCP sensors (:data:`~handeyed.calibration.fit_prior.THUMB_CROSS_SD`)."""
    mcps = dict.fromkeys((f"{f}_mcp" for f in LONG_FINGERS), ABDUCTION_MCP_SD)
    table = {f"{f}_abd": mcps for f in LONG_FINGERS}
    table.update({"thumb_tm_flex": THUMB_CROSS_SD, "thumb_tm_abd": THUMB_CROSS_SD})
    return table


#: Joint → sensor → the documented coupling's prior sd (:func:`_documented_couplings`).
DOCUMENTED_CROSS_SD: dict[str, dict[str, float]] = _documented_couplings()


def _documented_cross_sd(joint: str, spec: _Spec) -> dict[str, float]:
    """Sensor → prior sd of ``joint``'s slope on it, for the sensors of ``spec`` with a
    documented coupling (:data:`DOCUMENTED_CROSS_SD`). Not for an ``implied`` map, which reads
    the joint off other joints' sensors through the hand's synergies, not through a sensor's
    cross-talk."""
    if spec.model == "implied":
        return {}
    known = DOCUMENTED_CROSS_SD.get(joint, {})
    return {s: known[s] for s in spec.sensors if s in known}


@dataclass(frozen=True)
class _PriorContext:
    """What every joint's prior is built from: the population's maps (``generic``, empty when
    this glove has none: then :data:`FLAT_PRIOR_SD_FACTOR` widens every prior until it says
    nothing), the radians per count of each sensor, the count resolution, and the session's
    mean counts (the centre of every prior, per ``data.sensors`` column)."""

    generic: dict[str, JointMap]
    scales: dict[str, float]
    bits: int
    centre: np.ndarray

    def prior(self, joint: str, spec: _Spec, col: dict[str, int]) -> Prior:
        own = self.generic.get(spec.proxy or joint)
        if own is not None and spec.proxy_factor != 1.0:
            own = dataclasses.replace(own, gain=own.gain * spec.proxy_factor)
        centre = self.centre[[col[s] for s in spec.sensors]]
        near = frozenset((*paper_sensors_of_joint(joint), *POLY_SENSORS.get(joint, ()))) | (
            frozenset(spec.sensors) if spec.model == "implied" else frozenset()
        )
        mine = frozenset(s for s in spec.sensors if _measures(s, joint))
        prior = build_prior(
            spec.sensors, spec.features, centre, own, self.scales, self.bits,
            near=near, own_sensors=mine, proxy=bool(spec.proxy),
            cross_sd=_documented_cross_sd(joint, spec),
        )  # fmt: skip
        if not self.generic:
            return dataclasses.replace(prior, sd=prior.sd * FLAT_PRIOR_SD_FACTOR)
        return prior


#: Without a population profile for this glove, priors are this many times wider: the fit is
#: then weighted least squares in all but name.
FLAT_PRIOR_SD_FACTOR = 1e4


def _population(data: FitData, population: Profile | None | str) -> dict[str, JointMap]:
    """The population's joint maps: ``"generic"`` = the shipped generic profile of this glove
    at this resolution (none for an unknown glove), or the given profile, or none."""
    if isinstance(population, str):
        try:
            population = Profile.load(shipped_generic_path(data.glove_model, data.bits))
        except (KeyError, CalibrationError):
            population = None
    if population is None:
        return {}
    return dict(population.joints)


def _weighted_stats(y: np.ndarray, err: np.ndarray, w: np.ndarray) -> tuple[float, float]:
    """``(rmse_deg, r2)`` of errors ``err`` (radians) against labels ``y``, weighted."""
    wsum = float(w.sum())
    mse = float(w @ (err * err)) / wsum
    ybar = float(w @ y) / wsum
    sst = float(w @ ((y - ybar) ** 2)) / wsum
    r2 = 1.0 - mse / sst if sst > 0 else float("nan")
    return float(np.degrees(np.sqrt(mse))), r2


def _fit_spec(
    spec: _Spec, prior: Prior, x_all: np.ndarray, rows: np.ndarray, col: dict[str, int],
    y: np.ndarray, w: np.ndarray, fold: np.ndarray, folds: int, robust: bool = True,
    robust_weights: np.ndarray | None = None, prior_scale: float | None = None,
    clusters: np.ndarray | None = None,
) -> tuple[JointFit, np.ndarray, Posterior, JointPosterior]:  # fmt: skip
    """Posterior fit plus cross-validation of one candidate on the labelled ``rows`` of one
    joint (``robust_weights`` and ``prior_scale``: the joint's robust weights and prior
    widening, else this fit finds its own); ``(fit, out-of-fold errors, posterior, the
    posterior over every capture)``. The folds reuse the full fit's noise level and robust
    weights, so cross-validation costs one small eigendecomposition per fold."""
    every = prior.design(x_all[:, [col[s] for s in spec.sensors]])  # row by row: rows' own
    design = every[rows]
    post = posterior(design, y, w, prior, robust=robust, robust_weights=robust_weights,
                     prior_scale=prior_scale, clusters=clusters)  # fmt: skip
    intercept, coef = to_raw(prior, post.theta)
    used = w * post.robust
    if len(y):
        rmse_deg, r2 = _weighted_stats(y, y - post.predict(design), np.maximum(used, 1e-12))
    else:
        rmse_deg, r2 = float("nan"), float("nan")
    oof = np.full(len(y), np.nan)
    if len(y) >= MIN_CAPTURES:
        oof = cross_validate(design, y, w, prior, post, fold, folds)
    ok = np.isfinite(oof) & (used > 0)
    cv = _weighted_stats(y[ok], oof[ok], used[ok])[0] if ok.any() else float("nan")
    sd = post.sd(every)
    sd_deg = float(np.degrees(np.sqrt(np.mean(sd * sd)))) if sd.size else 0.0
    fit = JointFit(
        spec.model, spec.sensors, spec.features, intercept, tuple(float(c) for c in coef),
        int(len(y)), rmse_deg, r2, cv, 0.0, spec.note, sd_deg,
        float(np.degrees(post.noise_rad)), int(np.sum(post.robust < 0.5)), post.log_evidence,
    )  # fmt: skip
    # a label the robust loss rejected scores as it would without it: out of the choice
    return fit, np.where(used > 0, oof, np.nan), post, JointPosterior.of(post, every, rows, w)


def _se_of_mean(x: np.ndarray, clusters: np.ndarray | None) -> float:
    """Standard error of the mean of ``x``; with ``clusters`` (an id per value), of the mean
    over clusters: values that are not independent (a video's frames, one block a second)
    count as one each, not as many."""
    if clusters is None:
        return float(np.std(x)) / np.sqrt(max(len(x) - 1, 1))
    ids, member = np.unique(clusters, return_inverse=True)
    means = np.bincount(member, weights=x) / np.bincount(member)
    return float(np.std(means)) / np.sqrt(max(len(ids) - 1, 1))


def _choose(
    cands: list[tuple[JointFit, np.ndarray]], w: np.ndarray, clusters: np.ndarray | None = None
) -> int:
    """Index of the model kept for a joint: the one-SE rule over paired out-of-fold errors,
    the SE over ``clusters`` when the captures come in dependent groups (:func:`_se_of_mean`;
    frame by frame, a richer map's luck on a few seconds of video looks significant)."""
    ok = np.all([np.isfinite(oof) for _, oof in cands], axis=0)
    if not ok.any():
        return min(range(len(cands)), key=lambda i: _SIMPLICITY[cands[i][0].model])
    sq = np.array([oof[ok] ** 2 for _, oof in cands])
    ww = w[ok]
    mse = sq @ ww / ww.sum()
    best = int(np.argmin(mse))
    keep = best
    for i in sorted(range(len(cands)), key=lambda i: _SIMPLICITY[cands[i][0].model]):
        if _SIMPLICITY[cands[i][0].model] >= _SIMPLICITY[cands[best][0].model]:
            break
        se = _se_of_mean(sq[i] - sq[best], None if clusters is None else clusters[ok])
        if mse[i] - mse[best] <= se + CHOICE_TIE_FRACTION * mse[best]:
            keep = i
            break
    return keep


def _exclude_gross(
    data: FitData, labels: np.ndarray, w: np.ndarray, live: set[str]
) -> tuple[list[tuple[int, str]], list[tuple[int, str]]]:
    """Flag gross labels (set to NaN in ``labels``); ``(per-capture reasons, (capture, joint))``."""
    col = {s: i for i, s in enumerate(data.sensors)}
    all_live = np.array([col[s] for s in data.sensors if s in live], dtype=np.intp)
    hits: dict[int, list[str]] = {}
    cells: list[tuple[int, str]] = []
    for j, joint in enumerate(JOINT_NAMES):
        rows = np.flatnonzero(np.isfinite(labels[:, j]))
        if len(rows) == 0:
            continue
        hood = np.array(
            [col[s] for s in POLY_SENSORS.get(joint, ()) if s in live and s in col], dtype=np.intp
        )
        if not hood.size and not all_live.size:
            continue
        # the flexible judge: the poly neighbourhood (it knows the curvature), else all sensors
        phi = feature_map(data.counts[np.ix_(rows, hood)], "quadratic") if hood.size else \
            data.counts[np.ix_(rows, all_live)]  # fmt: skip
        flagged, resid = gross_labels(Standardiser.of(phi).apply(phi), labels[rows, j], w[rows, j])
        for r, e in zip(rows[flagged], resid[flagged], strict=True):
            hits.setdefault(int(r), []).append(f"{joint} {np.degrees(e):+.1f}°")
            cells.append((int(r), joint))
        labels[rows[flagged], j] = np.nan
    excluded: list[tuple[int, str]] = []
    labelled = np.isfinite(labels).sum(axis=1)
    for r in sorted(hits):
        bad = len(hits[r])
        total = bad + int(labelled[r])
        if bad >= 3 and bad >= WHOLE_CAPTURE_FRACTION * total:
            cells.extend((r, JOINT_NAMES[j]) for j in np.flatnonzero(np.isfinite(labels[r])))
            labels[r, :] = np.nan
            why = f"whole capture: {bad} of {total} labels gross ({', '.join(hits[r])})"
            excluded.append((r, why))
        else:
            excluded.append((r, "gross label residual: " + ", ".join(hits[r])))
    return excluded, sorted(cells)


def _fit_ratio(
    finger: str, labels: np.ndarray, w: np.ndarray, fold_rank: np.ndarray, folds: int
) -> tuple[float, JointFit | None, str]:
    """DIP/PIP ratio of one finger by weighted least squares through the origin.

    Returns ``(ratio, fit or None, note)``; with too few pairs or no PIP motion the default
    2/3 is kept and the note says why.
    """
    dip_j = JOINT_NAMES.index(f"{finger}_dip")
    pip_j = JOINT_NAMES.index(DIP_OF_PIP[f"{finger}_dip"])
    rows = np.flatnonzero(np.isfinite(labels[:, dip_j]) & np.isfinite(labels[:, pip_j]))
    d, p = labels[rows, dip_j], labels[rows, pip_j]
    ww = np.minimum(w[rows, dip_j], w[rows, pip_j])
    if len(rows) < MIN_CAPTURES or float(np.ptp(p)) < np.radians(10.0):
        return DEFAULT_DIP_RATIO, None, f"{finger}: too few DIP/PIP labels, default ratio 2/3"

    def ratio(sel: np.ndarray) -> float:
        # Shrunk towards 2/3 by RATIO_PRIOR_RAD2: a few labels at small PIP angles say little
        # about the ratio (label noise over a short lever), many labels over a wide range win.
        den = float((ww[sel] * p[sel]) @ p[sel]) + RATIO_PRIOR_RAD2
        num = float((ww[sel] * d[sel]) @ p[sel]) + RATIO_PRIOR_RAD2 * DEFAULT_DIP_RATIO
        return num / den

    everything = np.ones(len(rows), dtype=bool)
    r = ratio(everything)
    fold = _folds(fold_rank[rows], min(folds, len(rows)))
    oof = np.full(len(rows), np.nan)
    for f in range(int(fold.max()) + 1):
        test = fold == f
        if test.any() and (~test).sum() >= 1:
            oof[test] = d[test] - ratio(~test) * p[test]
    rmse_deg, r2 = _weighted_stats(d, d - r * p, ww)
    ok = np.isfinite(oof)
    cv = _weighted_stats(d[ok], oof[ok], ww[ok])[0] if ok.any() else float("nan")
    note = f"DIP = {r:.3f} × PIP, fitted on {len(rows)} captures"
    fit = JointFit("ratio", (), "linear", 0.0, (), len(rows), rmse_deg, r2, cv, 0.0, note)
    return r, fit, note


def _profile_dict(
    data: FitData,
    joints: dict[str, JointFit],
    dip_ratio: dict[str, float],
    ident: str,
    faulty: list[tuple[str, str]],
) -> dict[str, Any]:
    created = datetime.now(UTC).isoformat(timespec="seconds").replace("+00:00", "Z")
    entries = {name: joints[name].entry() for name in JOINT_NAMES if name in joints}
    return {
        "format": "handeyed.calibration",
        "version": 1,
        "id": ident,
        "created": created,
        "subject": data.subject,
        "glove": {
            "model": data.glove_model,
            "sensors": list(data.sensors),
            "hand": data.hand,
            "bits": data.bits,
        },
        "joints": entries,
        "dip_ratio": {f: float(dip_ratio[f]) for f in LONG_FINGERS},
        **({"faulty_sensors": dict(faulty)} if faulty else {}),
    }


def _ident(data: FitData, models: Sequence[str], seed: int, folds: int) -> str:
    digest = hashlib.sha256()
    for arr in (data.counts, data.angles, data.weights):
        if arr is not None:
            digest.update(np.ascontiguousarray(arr, dtype=float).tobytes())
    digest.update(repr((data.sensors, tuple(models), seed, folds)).encode())
    return f"{data.subject or 'user'}-{digest.hexdigest()[:12]}"


def fit_profile(
    data: FitData,
    *,
    models: Sequence[str] = MODELS,
    choose: str = "cv",
    folds: int = 5,
    seed: int = 0,
    progress: Progress | None = None,
    population: Profile | None | str = "generic",
    robust: bool = True,
) -> FitResult:
    """Fit every joint of ``data`` with every model in ``models`` and build a profile.

    Every model is the posterior mean under the population prior (:mod:`fit_prior`):
    ``population`` is the profile whose maps are the prior mean (``"generic"``: the shipped
    generic profile of this glove; ``None``: no prior, weighted least squares in all but
    name); ``robust`` reweights mislabelled frames by Tukey's biweight (``False``: plain
    Gaussian likelihood). A joint with fewer than :data:`CHOICE_MIN_LABELS` labels keeps the
    posterior of its paper map (the population's map when it has none).

    ``choose``: ``"cv"`` keeps per joint the model with the lowest ``folds``-fold CV RMSE (with
    the one-SE preference for simpler models); ``"paper"`` keeps the paper's map; any model name
    keeps that model wherever it could be fitted (the paper's map elsewhere). Folds are
    deterministic from ``seed``. ``progress(done, total, joint)`` is called after each joint.
    Raises :class:`CalibrationError` when no joint could be fitted.
    """
    unknown = [m for m in models if m not in MODELS]
    if unknown:
        raise CalibrationError(f"unknown model(s) {unknown} (known: {', '.join(MODELS)})")
    if choose not in ("cv", "paper", *MODELS):
        raise CalibrationError(f"unknown choice rule {choose!r} (cv, paper or a model name)")
    if folds < 2:
        raise CalibrationError(f"need two or more cross-validation folds, got {folds}")

    x_all = np.asarray(data.counts, dtype=float)
    labels = np.array(data.angles, dtype=float)
    w_all = np.ones_like(labels) if data.weights is None else np.array(data.weights, dtype=float)
    labels[~(w_all > 0) | ~np.isfinite(w_all)] = np.nan  # confidence 0 = not measured
    w_all = np.where(np.isfinite(labels), w_all, 0.0)
    if not np.isfinite(labels).any():
        raise CalibrationError(
            "no joint could be fitted: the captures carry no label (every angle NaN or weight 0)"
        )
    dead = find_sensor_faults(x_all, labels, data.sensors, data.max_count)
    live = set(data.sensors) - {name for name, _ in dead}
    excluded, excluded_labels = _exclude_gross(data, labels, w_all, live)
    fold_rank = _fold_ids(data.n, seed, data.groups)
    col = {s: i for i, s in enumerate(data.sensors)}
    generic = _population(data, population)
    context = _PriorContext(
        generic, sensor_scales(generic), data.bits,
        x_all.mean(axis=0) if data.n else np.zeros(len(data.sensors)),
    )  # fmt: skip

    per_model: dict[str, dict[str, JointFit]] = {}
    chosen: dict[str, str] = {}
    paper: dict[str, str] = {}
    unfitted: list[tuple[str, str]] = []
    notes: dict[str, str] = {}
    dip_ratio: dict[str, float] = {}
    posteriors: dict[str, JointPosterior] = {}
    for finger in LONG_FINGERS:
        r, rfit, note = _fit_ratio(finger, labels, w_all, fold_rank, folds)
        dip_ratio[finger] = r
        joint = f"{finger}_dip"
        if data.measures_dip and joint in live:
            continue
        if data.measures_dip:
            # the DIP sensor is faulty: DIP follows PIP by the fitted ratio, as on an
            # 18-sensor glove, never a fit on a constant
            note = f"sensor {joint} faulty: {note}"
        if rfit is not None:
            rfit = JointFit(**{**rfit.__dict__, "note": note})
            per_model.setdefault("ratio", {})[joint] = rfit
        else:
            # no labels to fit from: the paper's 2/3, and say so
            per_model.setdefault("ratio", {})[joint] = JointFit(
                "ratio", (), "linear", 0.0, (), 0, 0.0, 0.0, 0.0, 0.0, note
            )
        chosen[joint] = paper[joint] = "ratio"
        notes[joint] = note

    targets = [j for j in JOINT_NAMES if j not in chosen]
    for done, joint in enumerate(targets, start=1):
        j = JOINT_NAMES.index(joint)
        rows = np.flatnonzero(np.isfinite(labels[:, j]))
        specs = _specs(joint, data, live, models, dip_ratio)
        # the paper's map (first) always competes; a richer one only if its data can set it
        specs = specs[:1] + [sp for sp in specs[1:] if _identifiable(sp, x_all, rows, col)]
        if not specs:
            faulty = [s for s in paper_sensors_of(joint, data) if s not in live]
            why = f"sensor {', '.join(faulty)} faulty and nothing else on the hand implies it" \
                if faulty else "no live sensor for any requested model"  # fmt: skip
            unfitted.append((joint, why))
        else:
            y, w = labels[rows, j], w_all[rows, j]
            fold = _folds(fold_rank[rows], min(folds, len(rows)))
            # The robust loss and the prior's widening are found once per joint, on its most
            # flexible candidate (the last: poly where there is one), and every candidate
            # uses them: the models are compared on the same labels, at the same cost as one.
            priors = [context.prior(joint, sp, col) for sp in specs]
            # a video's labels come in 1 s blocks whose errors repeat (fit_prior, "Dependent
            # labels"): each candidate's posterior weighs them by the blocks' design effect
            clusters = fold_rank[rows] if data.groups is not None else None
            judge = _fit_spec(specs[-1], priors[-1], x_all, rows, col, y, w, fold, folds, robust,
                              clusters=clusters)  # fmt: skip
            rw = judge[2].robust if robust and len(rows) else np.ones(len(rows))
            fitted = [
                _fit_spec(sp, pr, x_all, rows, col, y, w, fold, folds, robust, rw,
                          judge[2].prior_scale, clusters)
                for sp, pr in zip(specs[:-1], priors[:-1], strict=True)
            ] + [judge]  # fmt: skip
            cands = [f[:2] for f in fitted]
            for (fit, _), spec in zip(cands, specs, strict=True):
                # a fallback that shares a model name with a requested model stays separate
                per_model.setdefault(fit.model, {}).setdefault(joint, fit)
                if spec.note:
                    notes[joint] = spec.note
            paper_fit = cands[0][0] if specs[0].model in ("linear", "linear2") or specs[0].note \
                else None  # fmt: skip
            if paper_fit is not None:
                paper[joint] = paper_fit.model
            if choose == "cv":
                # The prior keeps a rich model from swinging on few labels, so every candidate
                # competes; the one-SE rule still prefers the paper's map when it is as good.
                # too few labels to compare models: the paper's posterior; and a richer model
                # competes only with ROWS_PER_COEF labels per coefficient
                eligible = [
                    c for k, c in enumerate(cands)
                    if k == 0 or len(rows) >= ROWS_PER_COEF * (len(c[0].coef) + 1)
                ]  # fmt: skip
                few = len(rows) < CHOICE_MIN_LABELS
                pick = cands[0][0] if few else eligible[_choose(eligible, w, clusters)][0]
            elif choose == "paper":
                pick = paper_fit or cands[0][0]
            else:
                pick = next((c for c, _ in cands if c.model == choose), paper_fit or cands[0][0])
            chosen[joint] = pick.model
            per_model[pick.model][joint] = pick
            posteriors[joint] = next(f[3] for f in fitted if f[0] is pick)
        if progress is not None:
            progress(done, len(targets), joint)

    if not any(j in chosen for j in targets):
        raise CalibrationError(
            "no joint could be fitted: "
            + "; ".join(f"{j}: {why}" for j, why in unfitted[:4])
            + (" …" if len(unfitted) > 4 else "")
        )
    joints = {name: per_model[model][name] for name, model in chosen.items()}
    profile = _profile_dict(data, joints, dip_ratio, _ident(data, models, seed, folds), dead)
    return FitResult(
        profile, per_model, chosen, paper, excluded, dead, dip_ratio, unfitted, notes,
        excluded_labels, data.n, folds, posteriors,
    )  # fmt: skip


def paper_sensors_of_joint(joint: str) -> tuple[str, ...]:
    """The sensors under ``joint`` on a 22-sensor glove (its Table 2 sensors; a DIP's own)."""
    return paper_sensors_of(joint, None)


def paper_sensors_of(joint: str, data: FitData | None) -> tuple[str, ...]:
    """The paper's (Table 2) sensors of ``joint`` on this glove (none for an 18-sensor DIP)."""
    j = JOINT_BY_NAME[joint]
    if j.group is JointGroup.DIP:
        return (joint,) if data is None or data.measures_dip else ()
    return j.paper_sensors


def profile_for_model(result: FitResult, model: str) -> Profile:
    """A validated profile that uses ONE model for every joint (for evaluation).

    ``model`` is ``"paper"`` (the paper's ``linear``/``linear2`` per Table 2), ``"ridge"``,
    ``"poly"``, ``"linear"`` or ``"linear2"``; a joint that model could not be fitted to keeps
    its paper map, and an 18-sensor DIP joint stays ``ratio``.
    """
    if model not in ("paper", *MODELS):
        raise CalibrationError(f"unknown model {model!r} (paper, {', '.join(MODELS)})")
    out = dict(result.profile)
    joints: dict[str, Any] = {}
    for name in result.profile["joints"]:
        fit: JointFit | None = None
        if model != "paper":
            fit = result.per_model.get(model, {}).get(name)
        if fit is None and name in result.paper:
            fit = result.per_model[result.paper[name]][name]
        if fit is None:
            fit = result.per_model[result.chosen[name]][name]
        joints[name] = fit.entry()
    out["joints"] = joints
    out["glove"] = dict(result.profile["glove"])
    out["dip_ratio"] = dict(result.profile["dip_ratio"])
    out["id"] = f"{result.profile['id']}-{model}"
    return Profile.from_dict(out, source=f"{model} model of {result.profile['id']}")
