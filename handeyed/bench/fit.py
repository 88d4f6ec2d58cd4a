"""Bench section ``fit``: fitting every joint and model with cross-validation (DESIGN §7).

The figure is the time :func:`~handeyed.calibration.fit.fit_profile` takes on 2,000 synthetic
captures of a 22-sensor glove (curved, cross-coupled, a few gross labels) with 5-fold CV and all
the models (:data:`~handeyed.calibration.fit.MODELS`). The baseline, measured in the same run,
does the same fits the plain way: per joint, per model, per fold a ``numpy.linalg.lstsq`` solve;
the ridge penalty chosen by an inner 5-fold CV of ``lstsq`` solves over the same penalty grid
(plain ``lstsq`` offers no leave-one-out shortcut). Both see the same labels, sensors, folds and
feature standardisation.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from handeyed.bench import Figure, Report, median
from handeyed.calibration.fit import MODELS, FitData, FitResult, _fold_ids, fit_profile
from handeyed.calibration.fit_models import RIDGE_ALPHAS, Standardiser, feature_map
from handeyed.calibration.fit_synthetic import synthetic_fit_data
from handeyed.hand import JOINT_INDEX

N_CAPTURES = 2000
FOLDS = 5
REPEATS = 3


def _lstsq_fit(z: np.ndarray, y: np.ndarray, lam: float) -> np.ndarray:
    """``[b0, beta...]`` by lstsq of ``[1, z]`` augmented with ``sqrt(lam)·I`` rows."""
    design = np.column_stack([np.ones(len(y)), z])
    if lam > 0:
        pen = np.zeros((z.shape[1], z.shape[1] + 1))
        pen[:, 1:] = np.sqrt(lam) * np.eye(z.shape[1])
        design = np.vstack([design, pen])
        y = np.concatenate([y, np.zeros(z.shape[1])])
    sol, *_ = np.linalg.lstsq(design, y, rcond=None)
    return sol


def _lstsq_ridge(z: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Ridge with the penalty chosen by an inner 5-fold CV of plain lstsq solves."""
    inner = np.arange(len(y)) % FOLDS
    best, best_err = 0.0, np.inf
    for alpha in RIDGE_ALPHAS:
        lam = float(alpha) * len(y)
        err = 0.0
        for f in range(FOLDS):
            test = inner == f
            sol = _lstsq_fit(z[~test], y[~test], lam)
            err += float(np.sum((y[test] - sol[0] - z[test] @ sol[1:]) ** 2))
        if err < best_err:
            best, best_err = lam, err
    return _lstsq_fit(z, y, best)


def lstsq_baseline(data: FitData, result: FitResult, folds: int = FOLDS, seed: int = 0) -> float:
    """Redo ``result``'s fits with plain lstsq; return the RMS of the chosen models' CV RMSE
    (degrees), to show the baseline computes the same thing."""
    labels = np.array(data.angles, dtype=float)
    for capture, joint in result.excluded_labels:
        labels[capture, JOINT_INDEX[joint]] = np.nan
    rank = _fold_ids(data.n, seed)
    col = {s: i for i, s in enumerate(data.sensors)}
    chosen_cv: list[float] = []
    for model, fits in result.per_model.items():
        if model == "ratio":
            continue
        for joint, fit in fits.items():
            rows = np.flatnonzero(np.isfinite(labels[:, JOINT_INDEX[joint]]))
            y = labels[rows, JOINT_INDEX[joint]]
            cols = np.array([col[s] for s in fit.sensors], dtype=np.intp)
            phi = feature_map(data.counts[np.ix_(rows, cols)], fit.features)
            fold = np.argsort(np.argsort(rank[rows])) % folds
            ridge = model in ("ridge", "poly")
            sq = np.empty(len(y))
            for f in range(folds):
                test = fold == f
                std = Standardiser.of(phi[~test])
                z_train, z_test = std.apply(phi[~test]), std.apply(phi[test])
                sol = _lstsq_ridge(z_train, y[~test]) if ridge else _lstsq_fit(z_train, y[~test], 0)
                sq[test] = (y[test] - sol[0] - z_test @ sol[1:]) ** 2
            std = Standardiser.of(phi)
            _ = _lstsq_ridge(std.apply(phi), y) if ridge else _lstsq_fit(std.apply(phi), y, 0)
            if result.chosen.get(joint) == model:
                chosen_cv.append(float(np.degrees(np.sqrt(sq.mean()))))
    return float(np.sqrt(np.mean(np.square(chosen_cv))))


def _timed(fn: Callable[[], object]) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def run(report: Report) -> dict[str, Figure]:
    data, _ = synthetic_fit_data(N_CAPTURES, seed=1, curvature=0.3, coupling=1.0, outliers=20)
    report(f"  fit: {N_CAPTURES} captures × {len(data.sensors)} sensors, {FOLDS}-fold CV")
    result = fit_profile(data, folds=FOLDS)  # warm-up, and the fits the baseline redoes
    ours = median(_timed(lambda: fit_profile(data, folds=FOLDS)) for _ in range(REPEATS))
    report(f"  fit: all models {ours * 1e3:.0f} ms; baseline (plain lstsq) running …")
    start = time.perf_counter()
    base_cv = lstsq_baseline(data, result)
    base = time.perf_counter() - start
    chosen = [result.fit_of(j).cv_rmse_deg for j in result.chosen if result.chosen[j] != "ratio"]
    our_cv = float(np.sqrt(np.mean(np.square(chosen))))
    paper_models = ("linear", "linear2")
    paper_data = fit_profile(data, models=paper_models, folds=FOLDS)
    paper = median(
        _timed(lambda: fit_profile(data, models=paper_models, folds=FOLDS)) for _ in range(REPEATS)
    )
    start = time.perf_counter()
    lstsq_baseline(data, paper_data)
    paper_base = time.perf_counter() - start
    return {
        "fit_all_models_2000_cv5": Figure(
            ours, "s", base, target="<= 1 s",
            note=f"{len(MODELS)} models, 25 joints, {FOLDS}-fold CV, ridge penalty by exact LOO; "
            f"baseline: plain lstsq per joint per fold, penalty by inner {FOLDS}-fold CV. "
            f"RMS CV RMSE of the chosen models {our_cv:.2f}° (baseline {base_cv:.2f}°)",
        ),
        "fit_paper_models_2000_cv5": Figure(
            paper, "s", paper_base,
            note="linear/linear2 only (the paper's map), same folds; ours includes the dead-sensor "
            "and gross-label screening (a poly judge per joint), the plain-lstsq baseline does not",
        ),
        "fit_excluded_gross_labels": Figure(
            float(len(result.excluded_labels)), "labels", 20.0,
            note="gross labels found of the 20 planted (baseline = planted)",
        ),
    }  # fmt: skip
