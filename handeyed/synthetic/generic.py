"""The generic profile: plausible angles before anyone has calibrated.

It is the paper's map (Table 2 sensors; ``linear`` one-to-one, eq 6–8, and ``linear2``
one-to-two, eq 12–15) fitted by least squares to the *average* synthetic subject
(:meth:`handeyed.emulator.subject.Subject.default`) over random plausible postures
(:func:`handeyed.emulator.motion.random_poses`), on noise-free sensor responses. DIP joints on
18-sensor gloves follow their PIP joint with the paper's ratio 2/3.

The shipped files live in ``handeyed/data/profiles/`` (``generic.json`` for the cg2-22,
``generic-cg2-18.json``, ``generic-cg3.json``); regenerate them with
``python -m handeyed.synthetic.generic``. Loading them
(:func:`handeyed.profile.store.load_generic_profile`) does not import the emulator.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from types import MappingProxyType

import numpy as np

from handeyed.gloves import GLOVE_MODELS, glove_model
from handeyed.hand import DEFAULT_DIP_RATIO, JOINT_INDEX, JOINT_NAMES, LONG_FINGERS, paper_sensors
from handeyed.profile.format import JointMap, Profile, ratio_joint, save_profile
from handeyed.profile.store import shipped_generic_path

#: Fixed so that the generated files are reproducible byte for byte on one machine.
SEED = 20240501
N_POSES = 4000
N_HELD_OUT = 1000
CREATED = "2024-05-01T00:00:00+00:00"


def _fit_least_squares(x: np.ndarray, y: np.ndarray) -> tuple[float, np.ndarray]:
    """``(intercept, coef)`` minimising ``|y - intercept - x @ coef|²``; x (n, k) counts."""
    design = np.column_stack([np.ones(len(x)), x])
    solution, *_ = np.linalg.lstsq(design, y, rcond=None)
    return float(solution[0]), solution[1:]


def _rmse_deg(residual: np.ndarray) -> float:
    return float(np.degrees(np.sqrt(np.mean(residual**2))))


def build_generic_profile(model_name: str = "cg2-22") -> Profile:
    """Fit the paper's maps to the average synthetic subject on glove ``model_name``.

    Every joint with Table 2 sensors on this glove gets a ``linear`` or ``linear2`` map
    (coefficients in radians per count of the glove's resolution); DIP joints without a sensor
    get ``ratio`` with ``dip_ratio`` 2/3. ``fit`` records the training RMSE and R² and the RMSE
    on held-out postures (``cv_rmse_deg``), all against the subject's true angles.
    """
    from handeyed.emulator.subject import Subject
    from handeyed.poses import random_poses

    model = glove_model(model_name)
    subject = Subject.default()
    rng = np.random.default_rng(SEED)
    train = random_poses(rng, N_POSES, subject=subject)
    test = random_poses(rng, N_HELD_OUT, subject=subject)
    high_res = model.bits == 12
    x_train = subject.sensor_response(train, model, high_res=high_res)
    x_test = subject.sensor_response(test, model, high_res=high_res)
    column = {s: i for i, s in enumerate(model.sensors)}

    joints: dict[str, JointMap] = {}
    for name in JOINT_NAMES:
        sensors = paper_sensors(name, model)
        if not sensors:
            joints[name] = ratio_joint()
            continue
        cols = [column[s] for s in sensors]
        y = train[:, JOINT_INDEX[name]]
        intercept, coef = _fit_least_squares(x_train[:, cols], y)
        residual = y - intercept - x_train[:, cols] @ coef
        held_out = test[:, JOINT_INDEX[name]] - intercept - x_test[:, cols] @ coef
        total = float(np.sum((y - y.mean()) ** 2))
        r2 = 1.0 - float(np.sum(residual**2)) / total if total > 0 else math.nan
        joints[name] = JointMap(
            model="linear" if len(sensors) == 1 else "linear2",
            sensors=sensors,
            features="linear",
            intercept=intercept,
            coef=tuple(float(c) for c in coef),
            gain=1.0,
            fit=MappingProxyType(
                {
                    "n": N_POSES,
                    "rmse_deg": _rmse_deg(residual),
                    "r2": r2,
                    "cv_rmse_deg": _rmse_deg(held_out),
                    "source": "average synthetic subject, noise-free",
                }
            ),
        )
    profile = Profile(
        id=f"generic-{model.name}",
        created=CREATED,
        subject=subject.name,
        glove_model=model.name,
        sensors=model.sensors,
        hand="right",
        bits=model.bits,
        joints=MappingProxyType(joints),
        dip_ratio=MappingProxyType(dict.fromkeys(LONG_FINGERS, DEFAULT_DIP_RATIO)),
    )
    # The same validation as a file from disk, so what is built is what will load.
    return Profile.from_dict(profile.to_dict(), f"generic profile for {model.name}")


def main(argv: Sequence[str] | None = None) -> int:
    """Regenerate the shipped generic profiles (``python -m handeyed.synthetic.generic``)."""
    parser = argparse.ArgumentParser(
        prog="python -m handeyed.synthetic.generic", description=main.__doc__
    )
    parser.add_argument(
        "-o",
        "--output",
        type=Path,
        default=None,
        help="directory to write into (default: the package's data/profiles)",
    )
    parser.add_argument("models", nargs="*", default=list(GLOVE_MODELS), help="glove models")
    args = parser.parse_args(argv)
    for name in args.models:
        profile = build_generic_profile(name)
        shipped = shipped_generic_path(name)
        directory = args.output or shipped.parent
        directory.mkdir(parents=True, exist_ok=True)
        path = directory / shipped.name
        save_profile(profile, path)
        worst = max(
            (j.fit["cv_rmse_deg"] for j in profile.joints.values() if j.fit is not None),
            default=math.nan,
        )
        sys.stdout.write(f"{path}: {len(profile.joints)} joints, worst held-out {worst:.2f} deg\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
