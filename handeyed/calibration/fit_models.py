"""The regression engine behind the fitter: feature maps, the paper's closed forms, and a
weighted ridge solver that picks its regularisation by exact leave-one-out error.

Everything here is pure numpy on arrays: ``x`` are raw glove counts (``(n, k)``, one column per
sensor), ``y`` joint angles in radians (``(n,)``), ``w`` confidence weights (``(n,)``, > 0).
Coefficients always come back in *raw counts*, in the layout of the profile file: angle =
``intercept + coef · φ(x)`` (the profile's ``gain`` multiplies that, and is 1 after a fit).

Why standardise internally: quadratic features of 12-bit counts reach 1.6e7, and a ridge
penalty only means something when every feature has the same scale. Features are centred and
scaled before solving, and the scaling is folded back into ``intercept``/``coef`` afterwards.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handeyed.errors import CalibrationError
from handeyed.profile.format import FEATURES, expand_features

#: Feature maps named in the profile file.
FEATURE_MAPS = tuple(FEATURES)

#: Ridge penalties on the standardised features, as a fraction of the total weight (≈ n):
#: 1e-7 is ordinary least squares in all but name, 10 shrinks a weak feature to almost nothing.
RIDGE_ALPHAS = np.logspace(-7.0, 1.0, 17)

#: Relative eigenvalue below which a direction counts as absent (rank-deficient designs, e.g.
#: two sensors that moved together in every capture).
RCOND = 1e-10


def feature_map(x: np.ndarray, features: str) -> np.ndarray:
    """``φ(x)`` of the profile file for counts ``x`` (``(n, k)``, or ``(n,)`` for one sensor):
    ``(n, p)`` float. The definition is :func:`handeyed.profile.format.expand_features`;
    this only adds the fitter's input shapes and error type."""
    x = np.asarray(x, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    if features not in FEATURE_MAPS:
        raise CalibrationError(
            f"unknown feature map {features!r} (known: {', '.join(FEATURE_MAPS)})"
        )
    return expand_features(features, x)


# --- the paper's closed forms (§7, eqs 7-8 and 13-15) ------------------------------------------


def fit_linear_paper(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Eqs 7-8 exactly as written: ``(alpha, beta)`` of ``angle = alpha + beta · X``.

    ``x`` sensor counts (X), ``y`` joint angles in radians (Y), both ``(n,)``; the sums run over
    the centred deviations ``x = X - X̄``, ``y = Y - Ȳ``.
    """
    big_x = np.asarray(x, dtype=float).ravel()
    big_y = np.asarray(y, dtype=float).ravel()
    if big_x.shape != big_y.shape or big_x.size < 2:
        raise CalibrationError(f"need two or more paired samples, got {big_x.size}, {big_y.size}")
    xd = big_x - big_x.mean()
    yd = big_y - big_y.mean()
    sxx = float(np.sum(xd * xd))
    if sxx == 0.0:
        raise CalibrationError("the sensor did not vary across captures (Σx² = 0, eq 7)")
    beta = float(np.sum(xd * yd)) / sxx  # eq 7
    alpha = float(big_y.mean()) - beta * float(big_x.mean())  # eq 8
    return alpha, beta


def fit_linear2_paper(x: np.ndarray, z: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """Eqs 13-15 as written: ``(alpha, beta, gamma)`` of ``angle = alpha + beta·X + gamma·Z``.

    ``x``, ``z`` the two sensors' counts (X, Z), ``y`` the angles in radians (Y), all ``(n,)``;
    sums over centred deviations as in the paper.
    """
    big_x, big_z, big_y = (np.asarray(v, dtype=float).ravel() for v in (x, z, y))
    if not big_x.shape == big_z.shape == big_y.shape or big_x.size < 3:
        raise CalibrationError(f"need three or more paired samples, got {big_x.size}")
    xd, zd, yd = big_x - big_x.mean(), big_z - big_z.mean(), big_y - big_y.mean()
    sxx, szz, sxz = float(xd @ xd), float(zd @ zd), float(xd @ zd)
    sxy, szy = float(xd @ yd), float(zd @ yd)
    det = sxx * szz - sxz * sxz
    if det <= 1e-12 * max(sxx * szz, 1e-300):
        raise CalibrationError("the two sensors moved together in every capture (eq 13: 0 / 0)")
    beta = (szz * sxy - sxz * szy) / det  # eq 13
    gamma = (sxx * szy - sxz * sxy) / det  # eq 14
    alpha = float(big_y.mean()) - beta * float(big_x.mean()) - gamma * float(big_z.mean())  # eq 15
    return alpha, beta, gamma


# --- weighted ridge with exact leave-one-out -----------------------------------------------------


@dataclass(frozen=True, slots=True)
class Standardiser:
    """The affine map from raw features ``φ`` to standardised ``z = (φ - mean) / scale``.

    A column that did not vary has ``scale`` 0; its ``z`` is 0 and its coefficient will be 0.
    """

    mean: np.ndarray
    scale: np.ndarray

    @classmethod
    def of(cls, phi: np.ndarray) -> Standardiser:
        mean = phi.mean(axis=0)
        scale = phi.std(axis=0)
        # a spread below rounding noise of the mean is no spread
        scale = np.where(scale > 1e-9 * np.maximum(np.abs(mean), 1.0), scale, 0.0)
        return cls(mean, scale)

    def apply(self, phi: np.ndarray) -> np.ndarray:
        safe = np.where(self.scale > 0, self.scale, 1.0)
        return np.where(self.scale > 0, (phi - self.mean) / safe, 0.0)

    def to_raw(self, b0: float, beta: np.ndarray) -> tuple[float, np.ndarray]:
        """Fold ``b0 + beta · z`` back into ``intercept + coef · φ`` (raw counts)."""
        safe = np.where(self.scale > 0, self.scale, 1.0)
        coef = np.where(self.scale > 0, beta / safe, 0.0)
        return float(b0 - coef @ self.mean), coef


@dataclass(frozen=True, slots=True)
class Solution:
    """One weighted (ridge) least-squares fit in standardised coordinates.

    ``b0 + z @ beta`` predicts the angle (radians); ``lam`` is the chosen penalty (0 for plain
    least squares); ``loo`` the exact leave-one-out prediction errors of the training rows at
    that penalty (radians), which the outlier rule reuses.
    """

    b0: float
    beta: np.ndarray
    lam: float
    loo: np.ndarray

    def predict(self, z: np.ndarray) -> np.ndarray:
        return self.b0 + z @ self.beta


def solve(z: np.ndarray, y: np.ndarray, w: np.ndarray, alphas: np.ndarray | None) -> Solution:
    """Weighted least squares of ``y`` on ``z`` with an unpenalised intercept.

    ``alphas`` is ``None`` for ordinary least squares, else a grid of ridge penalties (fractions
    of the total weight); the one with the smallest weighted leave-one-out error is kept. The
    leave-one-out errors are exact (``r_i / (1 - h_ii)`` with the weighted hat matrix), so the
    penalty is chosen by cross-validation without refitting.
    """
    wsum = float(w.sum())
    mz = (w @ z) / wsum
    my = float(w @ y) / wsum
    zc = z - mz
    yc = y - my
    zw = zc * w[:, None]
    gram = zw.T @ zc
    evals, evecs = np.linalg.eigh(gram)
    evals = np.clip(evals, 0.0, None)
    top = float(evals[-1]) if evals.size else 0.0
    lams = np.zeros(1) if alphas is None else np.asarray(alphas, dtype=float) * wsum
    live = evals > RCOND * max(top, 1e-300)
    denom = evals[:, None] + lams[None, :]
    inv = np.zeros_like(denom)
    np.divide(1.0, denom, out=inv, where=live[:, None] & (denom > 0))
    proj = evecs.T @ (zw.T @ yc)  # (p,)
    betas = evecs @ (inv * proj[:, None])  # (p, L)
    resid = yc[:, None] - zc @ betas  # (n, L)
    lev = w[:, None] * ((zc @ evecs) ** 2 @ inv) + (w / wsum)[:, None]
    loo = resid / np.maximum(1.0 - lev, 1e-12)
    best = 0
    if lams.size > 1:
        score = w @ (loo * loo)
        best = int(np.argmin(score))
    beta = betas[:, best]
    return Solution(my - float(mz @ beta), beta, float(lams[best]), loo[:, best])


def fit_features(
    phi: np.ndarray, y: np.ndarray, w: np.ndarray | None = None, *, ridge: bool
) -> tuple[float, np.ndarray, float]:
    """Fit ``y ≈ intercept + coef · phi`` on raw features; ``(intercept, coef, lam)``.

    Rows whose label is NaN or whose weight is not positive are skipped. ``ridge`` selects the
    penalty by leave-one-out over :data:`RIDGE_ALPHAS`; otherwise ordinary least squares.
    """
    phi = np.asarray(phi, dtype=float)
    y = np.asarray(y, dtype=float)
    w = np.ones(len(y)) if w is None else np.asarray(w, dtype=float)
    keep = np.isfinite(y) & (w > 0) & np.all(np.isfinite(phi), axis=1)
    if keep.sum() < 2:
        raise CalibrationError(f"need two or more labelled samples, got {int(keep.sum())}")
    std = Standardiser.of(phi[keep])
    sol = solve(std.apply(phi[keep]), y[keep], w[keep], RIDGE_ALPHAS if ridge else None)
    intercept, coef = std.to_raw(sol.b0, sol.beta)
    return intercept, coef, sol.lam
