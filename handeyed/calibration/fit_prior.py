"""The population prior of a joint map, and its posterior (Bayesian linear regression).

A user's sensor → angle map differs from the population's (the generic profile) by a spread
that real calibrations show (docs/subject.md, "Random subjects: the spreads and where they come
from"). So each joint model is fitted as the posterior mean under a Gaussian prior whose mean is
the generic profile's map and whose covariance is that between-user spread: with many labels the
posterior is weighted least squares, with none it is the generic map, and with a few it moves
from the generic map only as far as the labels can carry it. That replaces the old rules
"richer models only with three captures per coefficient" and "unlabelled joints keep the generic
map", and it gives every joint a posterior uncertainty.

Coordinates. A candidate model maps counts ``c`` of its sensors as
``angle = a + β · φ(c - c̄)``, with ``c̄`` the session's mean counts (the *centre*), so ``a`` is the
angle at the centre and the linear ``β`` the local slopes there; quadratic terms are products of
centred counts. The prior is independent per coefficient in these coordinates (:class:`Prior`).
:func:`to_raw` folds a solution back into the profile's raw-count layout exactly.

Solving. The design is whitened by the prior standard deviations (``z = d · sd``), so the
prior is the identity and the problem is ridge regression with penalty ``σ²`` (the label noise
variance): one eigendecomposition of ``zᵀWz`` gives the posterior, the exact leave-one-out
errors and the marginal likelihood (evidence) at every ``σ²`` at once; ``σ²`` is the
evidence maximum on :data:`NOISE_GRID_RAD`. Mislabelled frames are handled by iteratively
reweighted least squares with Tukey's biweight (:data:`TUKEY_C`, scale from the MAD), which
gives a gross label weight 0: it does not move the fit at all.

Per-row weights (vision confidence) multiply the precision of each label: a label of weight
``w`` has noise variance ``σ² / w``.

Dependent labels. A video's frames are not independent labels: neighbouring frames show the
same pose through the same partly hidden markers, so their errors repeat. Counted as
independent, hundreds of frames outweigh the prior far more than their information warrants
(a label bias over one stretch of motion looks like a confident slope). When the labels come
in ``clusters`` (a video's 1 s blocks), the noise variance is multiplied by the clusters'
*design effect* ``1 + (m − 1)·ρ`` (:func:`design_effect`: ``m`` the mean cluster size, ``ρ``
the residuals' intraclass correlation) once the noise is chosen: the posterior then weighs
the labels as the independent information they hold, and the noise and widening are chosen
again from the evidence of the likelihood tempered by ``1/deff`` (a constant factor on every
label's precision alone would only be absorbed by the noise level; the tempered likelihood's
normalisation counts ``n/deff`` labels). The factor is one for all the labels of a fit: a fit
mixing independent captures with a video's blocks discounts them all alike.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from handeyed.profile.format import JointMap, expand_features, quadratic_pairs

#: Between-user spread of a sensor's offset (counts at 0 rad), as a standard deviation in 8-bit
#: counts: offsets are drawn ±20 counts uniform around the nominal (docs/subject.md,
#: ``OFFSET_USER_SPREAD``; read off ltaquet-cg3, where the two users' offsets differ by 0–18
#: counts, median 13), so the sd is 20/√3. ×16 on 12-bit gloves.
OFFSET_SD_COUNTS_8BIT = 20.0 / np.sqrt(3.0)
#: Between-user spread of a sensor's gain, as the sd of its logarithm: gains are the nominal
#: × log-uniform(1/√1.8 .. √1.8) (docs/subject.md, ``GAIN_USER_FACTOR``; ltaquet-cg3: the same
#: sensor differs between two users by up to ×1.83), so sd(ln g) = ln 1.8 / √12. A map's slope
#: is 1/gain, so its relative sd is the same.
GAIN_SD_LOG = float(np.log(1.8) / np.sqrt(12.0))
#: Prior sd of a coefficient on any sensor that is not the joint's own, in radians of the joint
#: per radian of what that sensor measures. The documented cross-couplings (docs/subject.md,
#: counts/rad of coupling over counts/rad of the sensor's gain): abduction ← neighbouring MCPs
#: 4..20 / 215..300 ≤ 0.09; sensor overlap 0..6 / ~65 ≤ 0.09; thumb-index abd ← TM flexion
#: 10..40 / 140 ≤ 0.29; palm arch ← ring CMC 15..45 / 118 ≤ 0.38; thumb rotation ← TM
#: abduction 8..25 / 52 ≤ 0.48. 0.25 holds the typical ones well inside one sd and the largest
#: within two. It applies to the sensors of the joint's known coupling neighbourhood
#: (``near``); every other sensor gets :data:`FAR_SD`.
CROSS_SD = 0.25
#: Prior sd of a long finger's abduction on a flexion (MCP) sensor, same units, instead of
#: :data:`CROSS_SD`: the one coupling there is the spread sensors' pull by the neighbouring
#: MCPs, 4..20 counts/rad over the gap sensors' gains of 215..300 counts/rad (docs/subject.md),
#: i.e. 0.013..0.093 rad/rad, whose RMS is 0.058 (as :data:`CURVATURE_SD` is its spread's RMS).
#: With 0.25 — three times the largest such coupling — a ``coupled`` abduction map took the
#: MCP's correlation with the spread in the guided motion (spread narrows as the fingers flex,
#: and vision's spread labels may err with the flexion) for a coupling, and extrapolated it.
ABDUCTION_MCP_SD = 0.058
#: Prior sd of a thumb TM map's (flexion's or abduction's) slope on the flexion sensors whose
#: documented cross-talk reaches the thumb's two TM sensors, same units, instead of
#: :data:`CROSS_SD` (docs/subject.md): the thumb-index web sensor feels index MCP flexion
#: by −8..8 counts/rad against its gain of 140 counts/rad (RMS 0.033), the rotation sensor
#: thumb MCP flexion by 0..8 counts/rad against its 52 (RMS 0.089). With 0.25 a thumb map took
#: the index knuckle's correlation with the thumb in the back view's spreads for a coupling
#: and swung once the index finger curled (subject 21: TM abduction 6.9° held-out, its paper
#: map 1.9°).
THUMB_CROSS_SD = {"index_mcp": 0.033, "thumb_mcp": 0.089}
#: Prior sd of a coefficient on a sensor outside the joint's coupling neighbourhood, same
#: units: no documented coupling reaches that far (docs/subject.md), so it is near zero; not
#: zero, so a glove's unknown cross-talk can still be learnt from many labels.
FAR_SD = 0.02
#: Prior sd of a quadratic coefficient, in radians per (radian of the two sensors' primaries)²:
#: bend sensors saturate, curvature = gain × uniform(−0.12 .. 0.03) per rad (docs/subject.md,
#: ``CURVATURE_FRACTION``), whose RMS is 0.063; 0.08 allows for the inverse map's own bow.
CURVATURE_SD = 0.08
#: Prior sd, in radians, of a joint's angle at the centre when its own sensors are faulty and
#: the map is implied by other joints' sensors (a proxy): the long fingers share one closure
#: level within about ±0.08 and 6 % of postures have one finger on its own (docs/subject.md,
#: "Postures are built from synergies"), so the proxy may be off by tens of degrees.
PROXY_ANGLE_SD_RAD = 0.5
#: Prior sd of the coefficients taken from a proxy joint's map, relative to them: a finger
#: follows its neighbour within the synergy's spread, not exactly.
PROXY_RELATIVE_SD = 0.3

#: Candidate label-noise standard deviations (radians) for the evidence maximum: 0.1° (the
#: true angles of a synthetic session, quantisation only) to 30° (nothing but noise).
NOISE_GRID_RAD = np.radians(np.logspace(np.log10(0.1), np.log10(30.0), 28))
#: A weak scaled-inverse-χ² prior on the label noise variance, so that three labels cannot claim
#: a noise of 0.1° (and with it the certainty to override the population): ``NOISE_PRIOR_DOF``
#: pseudo-label at ``NOISE_PRIOR_RAD``, the vision label error of a still capture
#: (``handeyed evaluate``'s ``vision.label_rmse_deg``: 1–3° by group). One, not three: the DIP
#: labels (0.9° error, 4–7 a joint) were held too close to the population with three (saved
#: sessions: DIP 0.1–0.4° better on four of six with one).
NOISE_PRIOR_RAD = float(np.radians(2.0))
NOISE_PRIOR_DOF = 1.0
#: Factors the prior's sds may be widened by, chosen with the noise by the evidence: the
#: between-user spread is read off few real users (two in ltaquet-cg3), so a user outside it
#: must be able to show so with enough labels, instead of being pulled to the population.
#: Each doubling costs ``PRIOR_SCALE_PENALTY`` nats of log prior, so with a handful of labels
#: the population's spread stands.
PRIOR_SCALE_GRID = np.array([1.0, 2.0, 4.0, 8.0, 16.0, 32.0])
PRIOR_SCALE_PENALTY = 2.0
#: Tukey's biweight constant (95 % efficiency under Gaussian noise) and the rounds of IRLS.
TUKEY_C = 4.685
#: The Tukey cutoff is never below this: a label within 15° of the fit is at worst a hard one
#: for the model (a curled finger where the map bows), not a mislabel, and dropping those
#: costs accuracy at the ends of the range (seen on saved sessions, true angles: pinky
#: abduction 1.9° → 3.3° held-out with a 4.685·MAD cutoff alone). Mislabelled frames — a
#: marker taken for its neighbour, the wrong pose — are off by 20° and more.
TUKEY_MIN_CUTOFF_RAD = float(np.radians(15.0))
IRLS_ROUNDS = 6
#: Fewer labels than this and a robust scale (MAD) is too unsteady: no reweighting.
ROBUST_MIN_N = 12
#: Floor of the robust scale, radians: near-perfect labels (MAD ≈ 0) must not make
#: quantisation noise look gross.
ROBUST_SCALE_FLOOR_RAD = float(np.radians(1.0))
MAD_TO_SIGMA = 1.4826


@dataclass(frozen=True)
class Prior:
    """Gaussian prior of one joint model in centred coordinates.

    ``mean`` and ``sd`` are ``(1 + p,)``: the angle at ``centre`` (radians) first, then one per
    feature of ``features`` over the centred counts (radians per count, per count² for the
    quadratic terms). ``centre`` ``(k,)`` counts of the model's sensors. ``widens`` marks the
    coefficients whose spread the evidence may widen (:data:`PRIOR_SCALE_GRID`): the angle at
    the centre and the joint's own slopes, whose spread was read off few users; the
    cross-coupling and curvature terms keep theirs. ``None``: all of them.
    """

    mean: np.ndarray
    sd: np.ndarray
    centre: np.ndarray
    features: str
    widens: np.ndarray | None = None

    def design(self, counts: np.ndarray) -> np.ndarray:
        """``(n, 1 + p)`` design rows for counts ``(n, k)`` of the model's sensors."""
        phi = expand_features(self.features, np.asarray(counts, dtype=float) - self.centre)
        return np.column_stack([np.ones(len(phi)), phi])


def sensor_scales(generic: Mapping[str, JointMap]) -> dict[str, float]:
    """Radians per count of each sensor in the population: the largest |coefficient| the
    generic profile gives it (its own joint's slope, 1/gain). A sensor no map uses gets the
    median of the others."""
    out: dict[str, float] = {}
    for jm in generic.values():
        if jm.features != "linear":
            continue
        for s, c in zip(jm.sensors, jm.coef, strict=False):
            out[s] = max(out.get(s, 0.0), abs(float(c)))
    return out


def _scale_of(scales: Mapping[str, float], sensor: str, bits: int) -> float:
    if sensor in scales:
        return scales[sensor]
    if scales:
        return float(np.median(list(scales.values())))
    return (1.0 / 70.0) / (16.0 if bits == 12 else 1.0)  # a flexion sensor's 1/gain


def build_prior(
    sensors: tuple[str, ...],
    features: str,
    centre: np.ndarray,
    own: JointMap | None,
    scales: Mapping[str, float],
    bits: int,
    *,
    near: frozenset[str] | None = None,
    own_sensors: frozenset[str] = frozenset(),
    proxy: bool = False,
    cross_sd: Mapping[str, float] | None = None,
) -> Prior:
    """The prior of a model over ``sensors`` with ``features``, centred at ``centre`` counts.

    ``own`` is the population's map of the joint (the generic profile's entry; for a joint
    whose sensors are faulty, the map of a joint it follows, with ``proxy=True``), or ``None``
    for a zero-mean prior. Its coefficients are the mean on the sensors it shares with the
    model; every coefficient gets a cross-coupling sd on top of the between-user gain spread
    (:data:`CROSS_SD` for the sensors in ``near``, the joint's known coupling neighbourhood,
    default all of them, or ``cross_sd[sensor]`` where a documented coupling is tighter, e.g.
    :data:`ABDUCTION_MCP_SD`; :data:`FAR_SD` for the others; none for ``own_sensors``, the
    sensors that measure the joint itself, whose slope varies by the gain spread); the angle at the
    centre gets the offset and gain spreads of its sensors. When ``own`` uses a sensor the
    model lacks (it is faulty), or is a proxy, the angle at the centre is only loosely known
    (:data:`PROXY_ANGLE_SD_RAD`).
    """
    k = len(sensors)
    centre = np.asarray(centre, dtype=float)
    scale = np.array([_scale_of(scales, s, bits) for s in sensors])
    offset_sd = OFFSET_SD_COUNTS_8BIT * (16.0 if bits == 12 else 1.0)
    m_lin = np.zeros(k)
    a0 = 0.0
    usable = own is not None and own.model in ("linear", "linear2", "ridge") and \
        own.features == "linear"  # fmt: skip
    complete = usable and own is not None and set(own.sensors) <= set(sensors)
    if usable and own is not None:
        col = {s: i for i, s in enumerate(sensors)}
        for s, c in zip(own.sensors, own.coef, strict=True):
            if s in col:
                m_lin[col[s]] = own.gain * float(c)
        a0 = own.gain * float(own.intercept) + float(m_lin @ centre)
    rel = PROXY_RELATIVE_SD if proxy else GAIN_SD_LOG
    cross = np.array([
        0.0 if s in own_sensors and complete and not proxy
        else (cross_sd or {}).get(s, CROSS_SD) if near is None or s in near
        else FAR_SD
        for s in sensors
    ])  # fmt: skip
    sd_lin = np.sqrt((rel * m_lin) ** 2 + (cross * scale) ** 2)
    if complete and not proxy:
        sd_a = float(np.sqrt(np.sum((offset_sd * m_lin) ** 2) + (GAIN_SD_LOG * a0) ** 2))
    else:
        sd_a = PROXY_ANGLE_SD_RAD
    mean = [np.array([a0]), m_lin]
    sd = [np.array([max(sd_a, 1e-6)]), sd_lin]
    if features == "quadratic":
        pairs = quadratic_pairs(k)
        mean.append(np.zeros(len(pairs)))
        sd.append(np.array([CURVATURE_SD * scale[a] * scale[b] for a, b in pairs]))
    widens = np.zeros(len(np.concatenate(sd)), dtype=bool)
    widens[0] = True
    widens[1 : 1 + k] = [s in own_sensors for s in sensors]
    return Prior(np.concatenate(mean), np.concatenate(sd), centre, features, widens)


@dataclass(frozen=True)
class Posterior:
    """The posterior of one joint model given labels.

    ``theta`` ``(1 + p,)`` posterior mean in the prior's centred coordinates; ``cov``
    its covariance; ``noise_rad`` the label noise sd (radians) at unit weight, from the
    evidence maximum (the tempered evidence's for dependent labels; 0 without labels);
    ``loo`` exact leave-one-out errors of the labels (radians); ``robust`` the final Tukey
    weight of each label (1 = kept in full, 0 = gross); ``log_evidence`` the log marginal
    likelihood of the labels (tempered for dependent labels) under this model and prior (up
    to a constant shared by every model of the same labels and weights); ``prior_scale`` the
    factor the evidence widened the prior's sds by (1: the population's spread);
    ``design_effect`` the factor on the noise variance for dependent labels (1: independent).
    """

    theta: np.ndarray
    cov: np.ndarray
    noise_rad: float
    loo: np.ndarray
    robust: np.ndarray
    log_evidence: float = 0.0
    prior_scale: float = 1.0
    design_effect: float = 1.0

    def predict(self, design: np.ndarray) -> np.ndarray:
        return design @ self.theta

    def sd(self, design: np.ndarray) -> np.ndarray:
        """Posterior sd (radians) of the mapped angle at each design row (the map's own
        uncertainty, not the label noise)."""
        return np.sqrt(mapped_var(design, self.cov))


def mapped_var(design: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """The variance (radians²) of a linear map's angle at each design row, its coefficients'
    covariance ``cov``: ``dᵀ·cov·d`` row by row, at least 0."""
    return np.maximum(np.sum((design @ cov) * design, axis=1), 0.0)


@dataclass(frozen=True)
class _Eig:
    evals: np.ndarray
    evecs: np.ndarray
    proj: np.ndarray  # evecsᵀ zᵀ W r
    rwr: float
    n: int
    log_w: float


def _log_evidence(e: _Eig, s2: np.ndarray) -> np.ndarray:
    """Log marginal likelihood of the labels at each noise variance ``s2`` (up to a constant)."""
    lam = e.evals[:, None]
    quad = (e.rwr - np.sum(e.proj[:, None] ** 2 / (lam + s2[None, :]), axis=0)) / s2
    logdet = e.n * np.log(s2) - e.log_w + np.sum(np.log1p(lam / s2[None, :]), axis=0)
    return -0.5 * (quad + logdet)


@dataclass(frozen=True)
class _Gram:
    """``zᵀWz``, ``zᵀWr`` and what the evidence needs, at the prior's own sds."""

    gram: np.ndarray
    zwr: np.ndarray
    rwr: float
    n: int
    log_w: float


def _gram(z: np.ndarray, r: np.ndarray, w: np.ndarray) -> _Gram:
    zw = z * w[:, None]
    keep = w > 0
    return _Gram(zw.T @ z, zw.T @ r, float(w @ (r * r)), int(keep.sum()),
                 float(np.sum(np.log(w[keep]))))  # fmt: skip


def _eig_scaled(g: _Gram, scale: np.ndarray) -> _Eig:
    """The eigensystem of the whitened problem with the prior's sds × ``scale`` (per coef)."""
    evals, evecs = np.linalg.eigh(g.gram * np.outer(scale, scale))
    evals = np.clip(evals, 0.0, None)
    return _Eig(evals, evecs, evecs.T @ (g.zwr * scale), g.rwr, g.n, g.log_w)


def _solve_u(e: _Eig, s2: float) -> tuple[np.ndarray, np.ndarray]:
    """Posterior mean and covariance of the whitened coefficients at noise variance ``s2``."""
    inv = 1.0 / (e.evals + s2)
    u = e.evecs @ (inv * e.proj)
    cov = (e.evecs * (s2 * inv)) @ e.evecs.T
    return u, cov


def _weighted_mad(res: np.ndarray, w: np.ndarray) -> float:
    keep = w > 0
    if not keep.any():
        return ROBUST_SCALE_FLOOR_RAD
    r = res[keep]
    centre = float(np.median(r))
    return max(MAD_TO_SIGMA * float(np.median(np.abs(r - centre))), ROBUST_SCALE_FLOOR_RAD)


def design_effect(residuals: np.ndarray, clusters: np.ndarray) -> float:
    """``1 + (m − 1)·ρ`` of ``residuals`` grouped by ``clusters`` (same length): ``m`` the
    clusters' mean size as a label sees it (Σ mᵢ² / n) and ``ρ`` the intraclass correlation
    (one-way ANOVA estimate, clipped to 0..1). The residuals are standardised (each × √its
    weight: a low-confidence label's larger error is not a shared one). 1 with fewer than two
    clusters, one label each, or residuals that are not all finite."""
    res = np.asarray(residuals, dtype=float)
    n = len(res)
    ids, member, sizes = np.unique(np.asarray(clusters), return_inverse=True, return_counts=True)
    k = len(ids)
    if k < 2 or n <= k or not np.isfinite(res).all():
        return 1.0
    means = np.bincount(member, weights=res, minlength=k) / sizes
    between = float(np.sum(sizes * (means - res.mean()) ** 2)) / (k - 1)
    within = float(np.sum((res - means[member]) ** 2)) / (n - k)
    m0 = (n - float(np.sum(sizes**2)) / n) / (k - 1)
    denom = between + (m0 - 1.0) * within
    rho = float(np.clip((between - within) / denom, 0.0, 1.0)) if denom > 0 else 0.0
    m_seen = float(np.sum(sizes**2)) / n
    return 1.0 + (m_seen - 1.0) * rho


def posterior(
    design: np.ndarray,
    y: np.ndarray,
    w: np.ndarray,
    prior: Prior,
    *,
    robust: bool = True,
    robust_weights: np.ndarray | None = None,
    prior_scale: float | None = None,
    clusters: np.ndarray | None = None,
) -> Posterior:
    """The posterior of ``prior`` given labels ``y`` (radians) at ``design`` rows, weights ``w``.

    The noise sd and the prior's widening are the evidence maximum; with ``robust`` (and
    :data:`ROBUST_MIN_N` labels or more) the labels are reweighted by Huber, then Tukey, with
    the noise and widening held during the reweighting and chosen again for the final weights.
    ``robust_weights`` gives those weights instead (another model's, so that every candidate
    of a joint sees the same labels), ``prior_scale`` the widening. ``clusters`` (one id per
    label) marks labels whose errors may repeat within a cluster: the noise variance then
    takes their :func:`design_effect`, and the noise (and the widening, unless given) are
    chosen again from the tempered evidence (see the module docstring). With no labels the
    result is the prior.
    """
    n = len(y)
    sd = prior.sd
    if n == 0:
        return Posterior(prior.mean.copy(), np.diag(sd**2), 0.0, np.zeros(0), np.zeros(0))
    z = design * sd[None, :]
    r = y - design @ prior.mean
    widens = np.ones(len(sd), dtype=bool) if prior.widens is None else prior.widens
    rw = np.ones(n) if robust_weights is None else np.asarray(robust_weights, dtype=float)
    g = _gram(z, r, w * rw)
    taus = PRIOR_SCALE_GRID if prior_scale is None else np.array([prior_scale])
    tau, s2, e = _choose_noise_and_widening(g, widens, taus)
    u, cov_u = _solve_u(e, s2)
    if robust and robust_weights is None and n >= ROBUST_MIN_N:
        for rnd in range(IRLS_ROUNDS):
            res = r - (z * np.where(widens, tau, 1.0)) @ u
            mad = _weighted_mad(res, w * (rw > 0))
            if rnd < 2:  # Huber first: a convex start, so Tukey cannot lock onto a bad fit
                t = np.abs(res) / (1.345 * mad)
                new = np.where(t <= 1.0, 1.0, 1.0 / np.maximum(t, 1e-12))
            else:
                t = res / max(TUKEY_C * mad, TUKEY_MIN_CUTOFF_RAD)
                new = np.where(np.abs(t) < 1.0, (1.0 - t * t) ** 2, 0.0)
            done = rnd >= 2 and np.allclose(new, rw, atol=1e-3)
            rw = new
            g = _gram(z, r, w * rw)
            e, u, cov_u = _solve_at(g, widens, tau, s2)
            if done:
                break
        tau, s2, e = _choose_noise_and_widening(g, widens, taus)
        u, cov_u = _solve_u(e, s2)
    scale = np.where(widens, tau, 1.0)
    zs = z * scale
    weights = w * rw
    deff = 1.0
    if clusters is not None:
        kept = weights > 0
        deff = design_effect(((r - zs @ u) * np.sqrt(weights))[kept], np.asarray(clusters)[kept])
        if deff > 1.0:
            # the noise and the widening again, from the evidence of as many independent
            # labels as the clusters hold
            # (``g`` is the Gram matrix at these final weights)
            tau, s2, e = _choose_noise_and_widening(g, widens, taus, deff)
            scale = np.where(widens, tau, 1.0)
            zs = z * scale
            u, cov_u = _solve_u(e, s2 * deff)
    res = r - zs @ u
    inv = 1.0 / (e.evals + s2 * deff)
    lev = weights * (((zs @ e.evecs) ** 2) @ inv)
    loo = res / np.maximum(1.0 - lev, 1e-12)
    sd_used = sd * scale
    theta = prior.mean + sd_used * u
    cov = cov_u * np.outer(sd_used, sd_used)
    evidence = float(_tempered_log_evidence(e, np.array([s2]), deff)[0])
    return Posterior(theta, cov, float(np.sqrt(s2)), loo, rw, evidence, tau, deff)


def cross_validate(
    design: np.ndarray, y: np.ndarray, w: np.ndarray, prior: Prior, post: Posterior,
    fold: np.ndarray, folds: int,
) -> np.ndarray:  # fmt: skip
    """Out-of-fold errors (radians) of every label; NaN where a fold left too little to train.

    Each fold's training fit uses the full fit's robust weights, noise (with its design
    effect) and widening; its Gram
    matrix is the full one minus the held-out rows', so the folds cost one small
    eigendecomposition each instead of a pass over the data.
    """
    oof = np.full(len(y), np.nan)
    if len(y) == 0:
        return oof
    sd = prior.sd
    z = design * sd[None, :]
    r = y - design @ prior.mean
    widens = np.ones(len(sd), dtype=bool) if prior.widens is None else prior.widens
    weights = w * post.robust
    full = _gram(z, r, weights)
    s2 = post.noise_rad**2 * post.design_effect
    scale = np.where(widens, post.prior_scale, 1.0)
    for f in range(folds):
        test = fold == f
        if not test.any() or (~test).sum() < 2:
            continue
        part = _gram(z[test], r[test], weights[test])
        train = _Gram(full.gram - part.gram, full.zwr - part.zwr, full.rwr - part.rwr,
                      full.n - part.n, full.log_w - part.log_w)  # fmt: skip
        e = _eig_scaled(train, scale)
        u, _ = _solve_u(e, s2)
        oof[test] = r[test] - (z[test] * scale) @ u
    return oof


_NOISE_GRID_VAR = NOISE_GRID_RAD**2
_LOG_PRIOR_NOISE = -(NOISE_PRIOR_DOF / 2 + 1) * np.log(_NOISE_GRID_VAR) \
    - NOISE_PRIOR_DOF * NOISE_PRIOR_RAD**2 / (2 * _NOISE_GRID_VAR)  # fmt: skip


def _choose_noise_and_widening(
    g: _Gram, widens: np.ndarray, taus: np.ndarray, deff: float = 1.0
) -> tuple[float, float, _Eig]:
    """``(widening among taus, noise variance, eigensystem at that widening)`` maximising the
    evidence plus their weak priors. With a design effect ``deff`` > 1 the evidence is that of
    the likelihood tempered by ``1/deff`` (as many independent labels as the clusters hold): a
    Gaussian of variance ``σ²·deff`` whose normalisation counts ``n/deff`` labels."""
    grid = _NOISE_GRID_VAR
    best: tuple[float, float, float, _Eig] | None = None
    for tau in taus:
        e = _eig_scaled(g, np.where(widens, tau, 1.0))
        if g.n == 0:
            return float(tau), float(grid[-1]), e
        score = _tempered_log_evidence(e, grid, deff) + _LOG_PRIOR_NOISE \
            - PRIOR_SCALE_PENALTY * np.log2(tau) ** 2  # fmt: skip
        k = int(np.argmax(score))
        if best is None or score[k] > best[0]:
            best = (float(score[k]), float(tau), float(grid[k]), e)
    assert best is not None
    return best[1], best[2], best[3]


def _tempered_log_evidence(e: _Eig, s2: np.ndarray, deff: float) -> np.ndarray:
    """Log marginal likelihood at noise variances ``s2`` of the labels' likelihood tempered by
    ``1/deff``: a Gaussian of variance ``s2·deff`` whose normalisation counts ``n/deff``
    labels (``deff`` = 1: the plain evidence)."""
    if deff == 1.0:
        return _log_evidence(e, s2)
    return _log_evidence(e, s2 * deff) + 0.5 * e.n * (np.log(s2 * deff) - np.log(s2) / deff)


def _solve_at(
    g: _Gram, widens: np.ndarray, tau: float, s2: float
) -> tuple[_Eig, np.ndarray, np.ndarray]:
    e = _eig_scaled(g, np.where(widens, tau, 1.0))
    u, cov_u = _solve_u(e, s2)
    return e, u, cov_u


def to_raw(prior: Prior, theta: np.ndarray) -> tuple[float, np.ndarray]:
    """Fold centred coefficients ``theta`` into the profile's ``(intercept, coef)`` over
    ``φ(c)`` of raw counts: the same angle for every ``c``, exactly."""
    c = prior.centre
    k = len(c)
    a = float(theta[0])
    lin = np.array(theta[1 : 1 + k], dtype=float)
    intercept = a - float(lin @ c)
    if prior.features != "quadratic":
        return intercept, lin
    quad = np.array(theta[1 + k :], dtype=float)
    raw_lin = lin.copy()
    for q, (i, j) in zip(quad, quadratic_pairs(k), strict=True):
        # q (c_i - c̄_i)(c_j - c̄_j) = q c_i c_j - q c̄_j c_i - q c̄_i c_j + q c̄_i c̄_j
        raw_lin[i] -= q * c[j]
        raw_lin[j] -= q * c[i]
        intercept += q * c[i] * c[j]
    return intercept, np.concatenate([raw_lin, quad])
