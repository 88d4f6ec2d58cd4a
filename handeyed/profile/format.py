"""Calibration profiles: the per-user map from raw sensor counts to joint angles (DESIGN §4.4).

A profile is a JSON file (``docs/calibration-file.md`` is the user-facing reference). Each joint
it maps has a model, the sensors it reads and coefficients::

    angle (radians) = gain × (intercept + coef · φ(sensors))

where the sensors are raw counts exactly as the glove record delivers them (8-bit 1..255, or
12-bit when ``glove.bits`` is 12) and φ is one of the :data:`FEATURES` maps. DIP joints may
instead follow their PIP joint (``model: "ratio"``): ``angle = gain × dip_ratio[finger] × PIP``.
A ``piecewise`` joint reads one sensor through a table of breakpoints (count → radians),
interpolated linearly between them and extrapolated along the first and last segments:
``angle = gain × (intercept + f(x))`` (:func:`piecewise_angle`).

:meth:`Profile.from_dict` validates everything once; an invalid file raises
:class:`~handeyed.errors.CalibrationError` whose message names the file and the dotted key, so a
bad file is refused with a reason and whoever loaded it can keep the old one.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from handeyed.errors import CalibrationError
from handeyed.files import write_atomic
from handeyed.hand import (
    DEFAULT_DIP_RATIO,
    DIP_OF_PIP,
    JOINT_BY_NAME,
    JOINT_NAMES,
    LONG_FINGERS,
    SENSORS_22,
    JointGroup,
)

FORMAT = "handeyed.calibration"
VERSION = 1

#: Feature map name → how many features it makes from ``n`` sensors.
FEATURES: Mapping[str, str] = MappingProxyType(
    {
        "linear": "x_s for each listed sensor",
        "quadratic": "x_s for each listed sensor, then x_a*x_b for every pair a <= b (row-major)",
    }
)

#: Model name → (feature map it requires, allowed sensor counts as (min, max); max None = any).
MODELS: Mapping[str, tuple[str, tuple[int, int | None]]] = MappingProxyType(
    {
        "linear": ("linear", (1, 1)),  # paper eq 6-8: one sensor
        "linear2": ("linear", (2, 2)),  # paper eq 12-15: two sensors
        "ridge": ("linear", (1, None)),  # many-to-many, linear features
        "poly": ("quadratic", (1, None)),  # second-order terms
        "ratio": ("linear", (0, 0)),  # DIP = dip_ratio × PIP; no sensors, no coefficients
        "piecewise": ("linear", (1, 1)),  # breakpoints count → radians, one sensor, no coef
    }
)

#: Keys of the optional ``fit`` object and the types their values must have.
FIT_KEYS: Mapping[str, type | tuple[type, ...]] = MappingProxyType(
    {
        "n": int, "rmse_deg": float, "r2": float, "cv_rmse_deg": float,
        # the fitter's posterior sd of the mapped angle and the label noise sd, degrees
        "sd_deg": float, "noise_deg": float,
    }
)  # fmt: skip

_TOP_KEYS = (
    "format", "version", "id", "created", "subject", "glove", "joints", "dip_ratio",
    "faulty_sensors",
)  # fmt: skip
_TOP_REQUIRED = ("format", "version", "id", "created", "glove", "joints")
_GLOVE_KEYS = ("model", "sensors", "hand", "bits")
_JOINT_KEYS = ("model", "sensors", "features", "intercept", "coef", "points", "gain", "fit")
_JOINT_REQUIRED = ("model", "sensors")
_HANDS = ("right", "left")
_BITS = (8, 12)
#: Largest plausible DIP/PIP ratio; anatomically it is 0.5..0.9, but trims may push it.
_MAX_DIP_RATIO = 2.0


def feature_count(features: str, n_sensors: int) -> int:
    """Number of features the map ``features`` makes from ``n_sensors`` sensors."""
    if features == "linear":
        return n_sensors
    if features == "quadratic":
        return n_sensors + n_sensors * (n_sensors + 1) // 2
    raise ValueError(f"unknown feature map {features!r} (known: {', '.join(FEATURES)})")


def quadratic_pairs(n_sensors: int) -> list[tuple[int, int]]:
    """The ``(a, b)`` index pairs, ``a <= b``, of the quadratic terms, in row-major order."""
    return [(a, b) for a in range(n_sensors) for b in range(a, n_sensors)]


def expand_features(features: str, x: np.ndarray) -> np.ndarray:
    """φ(x): the feature vector(s) of counts ``x`` of shape ``(..., n)`` → ``(..., F)``.

    This is the reference definition of the feature maps (the fitter builds its design matrix
    with it; the :class:`~handeyed.profile.mapper.Mapper` computes the same numbers
    vectorised over all joints at once).
    """
    x = np.asarray(x, dtype=float)
    if features == "linear":
        return x.copy()
    if features == "quadratic":
        pairs = quadratic_pairs(x.shape[-1])
        if not pairs:
            return x.copy()
        a = np.array([p[0] for p in pairs])
        b = np.array([p[1] for p in pairs])
        return np.concatenate([x, x[..., a] * x[..., b]], axis=-1)
    raise ValueError(f"unknown feature map {features!r} (known: {', '.join(FEATURES)})")


def piecewise_angle(points: Sequence[tuple[float, float]], x: np.ndarray | float) -> np.ndarray:
    """The piecewise-linear map of ``points`` at counts ``x``, radians (the reference definition).

    ``points`` are ``(count, radians)`` breakpoints with strictly increasing counts (at least
    two). Between breakpoints the angle is interpolated linearly; below the first and above the
    last it follows the first and the last segment (extrapolated, not clamped: what Shadow's
    ``JointCalibration::compute`` does with its calibration tables).
    """
    xs = np.array([p[0] for p in points], dtype=float)
    ys = np.array([p[1] for p in points], dtype=float)
    x = np.asarray(x, dtype=float)
    inside = np.interp(x, xs, ys)
    below = ys[0] + (x - xs[0]) * (ys[1] - ys[0]) / (xs[1] - xs[0])
    above = ys[-1] + (x - xs[-1]) * (ys[-1] - ys[-2]) / (xs[-1] - xs[-2])
    return np.where(x < xs[0], below, np.where(x > xs[-1], above, inside))


def hinge_form(
    points: Sequence[tuple[float, float]],
) -> tuple[float, float, tuple[float, ...], tuple[float, ...]]:
    """``points`` as ``(c, s, knots, steps)`` with
    ``f(x) = c + s·x + Σ steps_k · max(x − knots_k, 0)`` (radians; ``s`` and the steps in
    radians per count), equal to :func:`piecewise_angle` everywhere. The knots are the interior
    breakpoints, where the slope changes by ``steps_k``: the form the vectorised mapper computes.
    """
    xs = [float(p[0]) for p in points]
    ys = [float(p[1]) for p in points]
    slopes = [(ys[i + 1] - ys[i]) / (xs[i + 1] - xs[i]) for i in range(len(xs) - 1)]
    c = ys[0] - slopes[0] * xs[0]
    steps = tuple(slopes[i] - slopes[i - 1] for i in range(1, len(slopes)))
    return c, slopes[0], tuple(xs[1:-1]), steps


@dataclass(frozen=True)
class JointMap:
    """How one joint's angle is computed: ``gain × (intercept + coef · φ(sensors))`` radians.

    ``sensors`` are names from the profile's glove; ``coef`` has :func:`feature_count` values,
    in radians per count (linear terms) and radians per count² (quadratic terms); ``intercept``
    is radians; ``gain`` is the dimensionless trim of paper §8. For ``model == "ratio"`` (DIP
    joints only) ``sensors`` and ``coef`` are empty, ``intercept`` is 0 and the angle is
    ``gain × dip_ratio[finger] × PIP angle``. For ``model == "piecewise"`` ``coef`` is empty and
    ``points`` holds the ``(count, radians)`` breakpoints of its one sensor (strictly increasing
    counts): ``gain × (intercept + piecewise_angle(points, x))``. ``fit`` is the fitter's (or
    importer's) metadata, or ``None``.
    """

    model: str
    sensors: tuple[str, ...]
    features: str
    intercept: float
    coef: tuple[float, ...]
    gain: float = 1.0
    fit: Mapping[str, Any] | None = None
    points: tuple[tuple[float, float], ...] = ()

    def angle(self, x: np.ndarray) -> np.ndarray:
        """The angle before the gain, radians, of counts ``x`` (shape ``(..., len(sensors))``,
        this joint's sensors in its order); not for ``ratio`` joints."""
        x = np.asarray(x, dtype=float)
        if self.model == "piecewise":
            return self.intercept + piecewise_angle(self.points, x[..., 0])
        return self.intercept + expand_features(self.features, x) @ np.asarray(self.coef, float)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "model": self.model,
            "sensors": list(self.sensors),
            "features": self.features,
            "intercept": self.intercept,
        }
        if self.model == "piecewise":
            out["points"] = [list(p) for p in self.points]
        else:
            out["coef"] = list(self.coef)
        out["gain"] = self.gain
        if self.fit is not None:
            out["fit"] = dict(self.fit)
        return out


def ratio_joint(gain: float = 1.0) -> JointMap:
    """A DIP joint that follows its PIP joint: ``gain × dip_ratio × PIP``."""
    return JointMap("ratio", (), "linear", 0.0, (), gain)


@dataclass(frozen=True)
class Profile:
    """A validated calibration profile (build it with :meth:`from_dict` or :meth:`load`).

    ``sensors`` is the glove's record order when the profile was made; ``bits`` the count
    resolution the coefficients expect (8 or 12); ``joints`` the mapped joints by name;
    ``dip_ratio`` the DIP/PIP ratio per long finger. Joints absent from ``joints`` are listed in
    :attr:`missing` and published as 0.0, except DIP joints, which then follow their PIP joint
    (an implicit ``ratio`` joint with gain 1). ``faulty_sensors`` (optional in the file) the
    sensors the fit found dead or stuck, with the reason: no joint of this profile uses them.
    """

    id: str
    created: str
    subject: str
    glove_model: str
    sensors: tuple[str, ...]
    hand: str
    bits: int
    joints: Mapping[str, JointMap]
    dip_ratio: Mapping[str, float] = field(
        default_factory=lambda: MappingProxyType(dict.fromkeys(LONG_FINGERS, DEFAULT_DIP_RATIO))
    )
    faulty_sensors: Mapping[str, str] = field(default_factory=lambda: MappingProxyType({}))

    @property
    def missing(self) -> tuple[str, ...]:
        """Joints (JOINT_NAMES order) this profile does not map: they are published as 0.0."""
        return tuple(n for n in JOINT_NAMES if n not in self.joints and n not in DIP_OF_PIP)

    def joint_map(self, joint: str) -> JointMap | None:
        """The effective map of ``joint``: its entry, an implicit ratio for an absent DIP joint,
        or ``None`` for a missing joint (published as 0.0)."""
        if joint in self.joints:
            return self.joints[joint]
        if joint in DIP_OF_PIP:
            return ratio_joint()
        return None

    # --- conversion ----------------------------------------------------------------------------

    @classmethod
    def from_dict(cls, data: Any, source: str = "<dict>") -> Profile:
        """Validate ``data`` (the parsed JSON) and build the profile.

        Raises :class:`CalibrationError` ``"SOURCE: KEY: reason"`` on any problem: wrong format
        or version, unknown or missing keys, wrong types, non-finite numbers, unknown joint or
        sensor names, joint sensors not on the glove, coefficient counts not matching the
        features.
        """
        return _Validator(source).profile(data)

    @classmethod
    def from_json(cls, text: str | bytes, source: str = "<string>") -> Profile:
        """Parse and validate a profile's JSON text (bytes are UTF-8, a BOM allowed)."""
        if isinstance(text, bytes):
            try:
                text = text.decode("utf-8-sig")
            except UnicodeDecodeError as err:
                byte = f"byte {err.start} is 0x{text[err.start]:02x}"
                raise CalibrationError(
                    f"{source}: not UTF-8 text ({byte}): a profile is a JSON file"
                ) from None
        try:
            data = json.loads(text, parse_constant=_reject_constant)
        except ValueError as err:
            raise CalibrationError(f"{source}: invalid JSON: {err}") from err
        except RecursionError:  # json recurses once per nesting level
            raise CalibrationError(f"{source}: invalid JSON: nested too deeply") from None
        return cls.from_dict(data, source)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Profile:
        """Read and validate the profile file at ``path``."""
        source = os.fspath(path)
        try:
            text = Path(path).read_bytes()
        except OSError as err:
            raise CalibrationError(f"{source}: cannot read: {err.strerror or err}") from err
        return cls.from_json(text, source)

    def to_dict(self) -> dict[str, Any]:
        """The profile as JSON-ready data; :meth:`from_dict` of it gives an equal profile."""
        return {
            "format": FORMAT,
            "version": VERSION,
            "id": self.id,
            "created": self.created,
            "subject": self.subject,
            "glove": {
                "model": self.glove_model,
                "sensors": list(self.sensors),
                "hand": self.hand,
                "bits": self.bits,
            },
            "joints": {n: self.joints[n].to_dict() for n in JOINT_NAMES if n in self.joints},
            "dip_ratio": {f: self.dip_ratio[f] for f in LONG_FINGERS},
            **({"faulty_sensors": dict(self.faulty_sensors)} if self.faulty_sensors else {}),
        }

    def to_json(self) -> str:
        """Canonical JSON text (2-space indent, joints in JOINT_NAMES order, trailing newline)."""
        return json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n"

    def with_gain(self, joint: str, gain: float) -> Profile:
        """A copy with ``joint``'s gain set to ``gain`` (an absent DIP joint becomes an
        explicit ratio joint). Raises :class:`CalibrationError` for an unknown or missing joint
        or a non-finite gain."""
        if joint not in JOINT_BY_NAME:
            raise CalibrationError(f"{self.id}: gain: unknown joint {joint!r}")
        if not _is_number(gain) or not math.isfinite(gain):
            raise CalibrationError(
                f"{self.id}: gain: {joint}: expected a finite number, got {gain!r}"
            )
        current = self.joint_map(joint)
        if current is None:
            raise CalibrationError(
                f"{self.id}: gain: joint {joint!r} is not mapped by this profile"
            )
        joints = dict(self.joints)
        joints[joint] = replace(current, gain=float(gain))
        return replace(self, joints=MappingProxyType(joints))


def _reject_constant(name: str) -> float:
    raise ValueError(f"non-finite number {name} is not allowed")


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


class _Validator:
    """Turns parsed JSON into a :class:`Profile`, naming ``source`` and the key on any error."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, reason: str) -> CalibrationError:
        where = f"{self.source}: {key}" if key else self.source
        return CalibrationError(f"{where}: {reason}")

    def obj(self, value: Any, key: str, allowed: Sequence[str], required: Sequence[str]) -> dict:
        if not isinstance(value, dict):
            raise self.fail(key, f"expected an object, got {type(value).__name__}")
        unknown = [k for k in value if k not in allowed]
        if unknown:
            raise self.fail(
                f"{key}.{unknown[0]}" if key else unknown[0],
                f"unknown key (allowed: {', '.join(allowed)})",
            )
        for k in required:
            if k not in value:
                raise self.fail(f"{key}.{k}" if key else k, "missing required key")
        return value

    def string(self, value: Any, key: str, *, empty: bool = False) -> str:
        if not isinstance(value, str):
            raise self.fail(key, f"expected a string, got {type(value).__name__}")
        if not empty and not value.strip():
            raise self.fail(key, "must not be empty")
        return value

    def number(self, value: Any, key: str) -> float:
        if not _is_number(value):
            raise self.fail(key, f"expected a number, got {type(value).__name__}")
        if not math.isfinite(value):
            raise self.fail(key, f"expected a finite number, got {value!r}")
        return float(value)

    def names(self, value: Any, key: str, known: Sequence[str]) -> tuple[str, ...]:
        if not isinstance(value, list):
            raise self.fail(key, f"expected a list of sensor names, got {type(value).__name__}")
        out: list[str] = []
        for i, name in enumerate(value):
            name = self.string(name, f"{key}[{i}]")
            if name not in known:
                raise self.fail(f"{key}[{i}]", f"unknown sensor {name!r}")
            if name in out:
                raise self.fail(f"{key}[{i}]", f"sensor {name!r} listed twice")
            out.append(name)
        return tuple(out)

    def profile(self, data: Any) -> Profile:
        data = self.obj(data, "", _TOP_KEYS, _TOP_REQUIRED)
        if data["format"] != FORMAT:
            raise self.fail("format", f"expected {FORMAT!r}, got {data['format']!r}")
        version = data["version"]
        if not isinstance(version, int) or isinstance(version, bool) or version != VERSION:
            raise self.fail("version", f"unsupported version {version!r} (supported: {VERSION})")
        pid = self.string(data["id"], "id")
        created = self.string(data["created"], "created")
        try:
            _dt.datetime.fromisoformat(created)
        except ValueError:
            raise self.fail("created", f"not an ISO-8601 time: {created!r}") from None
        subject = self.string(data.get("subject", ""), "subject", empty=True)

        glove = self.obj(data["glove"], "glove", _GLOVE_KEYS, ("model", "sensors"))
        glove_model = self.string(glove["model"], "glove.model")
        sensors = self.names(glove["sensors"], "glove.sensors", SENSORS_22)
        if not sensors:
            raise self.fail("glove.sensors", "must list at least one sensor")
        hand = glove.get("hand", "right")
        if hand not in _HANDS:
            raise self.fail("glove.hand", f"expected one of {', '.join(_HANDS)}, got {hand!r}")
        bits = glove.get("bits", 8)
        if not _is_number(bits) or bits not in _BITS:
            raise self.fail("glove.bits", f"expected one of 8, 12, got {bits!r}")

        raw_joints = data["joints"]
        if not isinstance(raw_joints, dict):
            raise self.fail("joints", f"expected an object, got {type(raw_joints).__name__}")
        joints: dict[str, JointMap] = {}
        for name in raw_joints:
            if name not in JOINT_BY_NAME:
                raise self.fail(f"joints.{name}", "unknown joint")
        for name in JOINT_NAMES:  # canonical order, whatever the file's order
            if name in raw_joints:
                joints[name] = self.joint(raw_joints[name], f"joints.{name}", name, sensors)

        dip_ratio = dict.fromkeys(LONG_FINGERS, DEFAULT_DIP_RATIO)
        if "dip_ratio" in data:
            raw_ratio = self.obj(data["dip_ratio"], "dip_ratio", LONG_FINGERS, ())
            for finger, value in raw_ratio.items():
                ratio = self.number(value, f"dip_ratio.{finger}")
                if not 0.0 <= ratio <= _MAX_DIP_RATIO:
                    raise self.fail(
                        f"dip_ratio.{finger}", f"expected 0..{_MAX_DIP_RATIO}, got {ratio}"
                    )
                dip_ratio[finger] = ratio

        faulty: dict[str, str] = {}
        if "faulty_sensors" in data:
            raw_faulty = self.obj(data["faulty_sensors"], "faulty_sensors", sensors, ())
            for sensor, reason in raw_faulty.items():
                faulty[sensor] = self.string(reason, f"faulty_sensors.{sensor}", empty=True)

        return Profile(
            id=pid,
            created=created,
            subject=subject,
            glove_model=glove_model,
            sensors=sensors,
            hand=hand,
            bits=int(bits),
            joints=MappingProxyType(joints),
            dip_ratio=MappingProxyType(dip_ratio),
            faulty_sensors=MappingProxyType(faulty),
        )

    def joint(self, value: Any, key: str, joint: str, glove_sensors: tuple[str, ...]) -> JointMap:
        value = self.obj(value, key, _JOINT_KEYS, _JOINT_REQUIRED)
        model = value["model"]
        if not isinstance(model, str) or model not in MODELS:
            raise self.fail(f"{key}.model", f"unknown model {model!r} (known: {', '.join(MODELS)})")
        if model == "ratio" and JOINT_BY_NAME[joint].group is not JointGroup.DIP:
            raise self.fail(f"{key}.model", "model 'ratio' is only for DIP joints")
        want_features, (lo, hi) = MODELS[model]
        features = value.get("features", want_features)
        if not isinstance(features, str) or features not in FEATURES:
            raise self.fail(
                f"{key}.features",
                f"unknown feature map {features!r} (known: {', '.join(FEATURES)})",
            )
        if features != want_features:
            raise self.fail(
                f"{key}.features",
                f"model {model!r} uses {want_features!r} features, got {features!r}",
            )
        sensors = self.names(value["sensors"], f"{key}.sensors", SENSORS_22)
        for i, s in enumerate(sensors):
            if s not in glove_sensors:
                raise self.fail(f"{key}.sensors[{i}]", f"sensor {s!r} is not in glove.sensors")
        if len(sensors) < lo or (hi is not None and len(sensors) > hi):
            want = f"{lo}" if lo == hi else f"at least {lo}"
            raise self.fail(
                f"{key}.sensors", f"model {model!r} takes {want} sensor(s), got {len(sensors)}"
            )
        if model == "piecewise":
            return self.piecewise(value, key, sensors, features)
        for k in ("intercept", "coef"):
            if k not in value:
                raise self.fail(f"{key}.{k}", "missing required key")
        if "points" in value:
            raise self.fail(f"{key}.points", "only model 'piecewise' has points")
        intercept = self.number(value["intercept"], f"{key}.intercept")
        raw_coef = value["coef"]
        if not isinstance(raw_coef, list):
            raise self.fail(
                f"{key}.coef", f"expected a list of numbers, got {type(raw_coef).__name__}"
            )
        coef = tuple(self.number(c, f"{key}.coef[{i}]") for i, c in enumerate(raw_coef))
        n_features = feature_count(features, len(sensors))
        if len(coef) != n_features:
            plural = "value" if n_features == 1 else "values"
            raise self.fail(
                f"{key}.coef",
                f"expected {n_features} {plural} for model {model!r} with {len(sensors)} "
                f"sensor(s), got {len(coef)}",
            )
        gain = self.number(value.get("gain", 1.0), f"{key}.gain")
        if model == "ratio" and intercept != 0.0:
            raise self.fail(f"{key}.intercept", "must be 0 for model 'ratio'")
        fit = self.fit(value["fit"], f"{key}.fit") if "fit" in value else None
        return JointMap(model, sensors, features, intercept, coef, gain, fit)

    def piecewise(self, value: dict, key: str, sensors: tuple[str, ...], features: str) -> JointMap:
        if "points" not in value:
            raise self.fail(f"{key}.points", "missing required key")
        if value.get("coef", []) != []:
            raise self.fail(f"{key}.coef", "model 'piecewise' has points, not coefficients")
        raw = value["points"]
        if not isinstance(raw, list) or len(raw) < 2:
            got = f"{len(raw)}" if isinstance(raw, list) else type(raw).__name__
            raise self.fail(
                f"{key}.points", f"expected a list of at least 2 [count, radians] pairs, got {got}"
            )
        points: list[tuple[float, float]] = []
        for i, pair in enumerate(raw):
            if not isinstance(pair, list) or len(pair) != 2:
                raise self.fail(f"{key}.points[{i}]", "expected a [count, radians] pair")
            count = self.number(pair[0], f"{key}.points[{i}][0]")
            radians = self.number(pair[1], f"{key}.points[{i}][1]")
            if points and count <= points[-1][0]:
                raise self.fail(
                    f"{key}.points[{i}]",
                    f"counts must increase strictly, got {count} after {points[-1][0]}",
                )
            points.append((count, radians))
        intercept = self.number(value.get("intercept", 0.0), f"{key}.intercept")
        gain = self.number(value.get("gain", 1.0), f"{key}.gain")
        fit = self.fit(value["fit"], f"{key}.fit") if "fit" in value else None
        return JointMap("piecewise", sensors, features, intercept, (), gain, fit, tuple(points))

    def fit(self, value: Any, key: str) -> Mapping[str, Any] | None:
        if value is None:
            return None
        if not isinstance(value, dict):
            raise self.fail(key, f"expected an object, got {type(value).__name__}")
        out: dict[str, Any] = {}
        for k, v in value.items():
            if k == "n":
                if not isinstance(v, int) or isinstance(v, bool) or v < 0:
                    raise self.fail(f"{key}.n", f"expected a count >= 0, got {v!r}")
                out[k] = v
            elif k in FIT_KEYS:
                out[k] = None if v is None else self.number(v, f"{key}.{k}")
            elif v is None or isinstance(v, str | bool) or _is_number(v):
                # Free metadata (e.g. a ridge penalty): scalars only, so it stays printable.
                if _is_number(v) and not math.isfinite(v):
                    raise self.fail(f"{key}.{k}", f"expected a finite number, got {v!r}")
                out[k] = v
            else:
                raise self.fail(f"{key}.{k}", f"expected a scalar, got {type(v).__name__}")
        return MappingProxyType(out)


def save_profile(profile: Profile, path: str | os.PathLike[str]) -> None:
    """Write ``profile`` to ``path`` atomically.

    The text goes to a temporary file in the same directory, is fsynced, renamed over ``path``
    with ``os.replace``, then the directory is fsynced: a reader (the daemon's hot reload) sees
    either the old file or the new one, never a torn write, and a failed write leaves the old
    file intact and no temporary file behind. The profile is re-validated first, so a profile
    built by hand that would not load is refused. Raises :class:`CalibrationError`.
    """
    target = Path(path)
    text = profile.to_json()
    Profile.from_json(text, os.fspath(target))  # refuse what could not be loaded back
    try:
        write_atomic(target, text.encode("utf-8"))
    except OSError as err:
        raise CalibrationError(f"{target}: cannot write profile: {err.strerror or err}") from err
