"""The ``fit`` bench section's baseline computes the same fits as the fitter (no timing here)."""

from __future__ import annotations

import numpy as np
import pytest

from handeyed.bench.fit import lstsq_baseline
from handeyed.calibration.fit import fit_profile
from handeyed.calibration.fit_synthetic import synthetic_fit_data


@pytest.mark.parametrize("models", [("linear", "linear2"), ("linear", "linear2", "ridge", "poly")])
def test_lstsq_baseline_reproduces_the_cv_errors(models):
    data, _ = synthetic_fit_data(120, seed=21, curvature=0.3, coupling=1.0, outliers=2)
    # the baseline is plain least squares: no population prior, no robust reweighting
    result = fit_profile(data, models=models, population=None, robust=False)
    ours = [result.fit_of(j).cv_rmse_deg for j in result.chosen if result.chosen[j] != "ratio"]
    our_rms = float(np.sqrt(np.mean(np.square(ours))))
    base = lstsq_baseline(data, result)
    if models == ("linear", "linear2"):
        assert base == pytest.approx(our_rms, rel=1e-6)  # a prior 1e4 × too wide: OLS
    else:
        assert base == pytest.approx(our_rms, rel=0.15)  # inner 5-fold vs exact LOO penalty
