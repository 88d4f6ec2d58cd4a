"""Labels that lean on an angle their view does not see, inverted again at a better estimate of
that angle: the prompt's and the glove's, each weighed by how far it can be off.

The vision inverts each of the thumb's TM angles through the hand model at the other one: the
back view's angle between the thumb and index metacarpals gives the abduction at some flexion,
the thumb view's turn of the metacarpal gives the flexion about an axis set by the abduction
(:mod:`handeyed.vision.thumb_tm`). A still capture has both views of one pose and solves the
two together. A video frame has one view, so the vision takes the other angle from the prompt,
and a user whose thumb is off the animation in one angle carries that error into the other,
about degree for degree.

The glove senses both angles in every frame. So once a video session is fitted, each such label
is inverted again from its stored observation at the two estimates of the other angle combined
by inverse variance (:func:`leaned_on`):

* the fitted map's reading of the counts paired with the frame, off by how far the map carries
  from the motions that labelled the angle to another motion (:func:`transfer_var`: each motion
  held out in turn; a map learned from one motion alone is not trusted, since nothing tells
  how it carries), plus its posterior variance at those counts;
* the prompt's, off by the user's wander in this motion: where the two estimates have
  independent errors, their mean squared disagreement over the motion's frames is the sum of
  the two variances, so the wander's is that less the reading's (:func:`prompt_var`).

They are weighed by what a fit would learn from each error, not by the error's size: a map
learns the part of its labels' error its sensors can predict, and leaves the rest to average
out. The reading's error is a function of the counts: all of it is learned. The wander is the
user's angle off the prompt, which the sensors see only as the angle itself: over a motion
whose prompt sweeps the angle widely, little of the wander is told apart from the sweep
(:func:`learned_var`: its share is wander² / (wander² + the prompt's own variance)), over a
motion that holds the angle still, all of it. So a label is moved toward the glove's reading
where the prompt holds the angle it leans on, and stays near the vision's where the prompt
sweeps it. (Weighed by the errors' sizes alone, one subject's TM abduction map learned the
flexion map's error and was worse held out, though its labels had come closer to the truth:
docs/vision.md.)

Then the session is fitted again, once. Not to a fixed point: the first fit's maps learned from
labels whose errors are the user's wander, which varies from frame to frame and averages out.
After one relabelling each map's labels carry the *other* map's error instead, a systematic one,
and the two feed each other with a gain near 1 (a degree of one TM angle moves the other's
label by about a degree), so further passes swing instead of settling.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

import numpy as np

from handeyed.calibration.fit import JointPosterior
from handeyed.hand import JOINT_BY_NAME, JOINT_INDEX

#: Joint → the angle its view's inversion leans on.
LEANS_ON = {"thumb_tm_abd": "thumb_tm_flex", "thumb_tm_flex": "thumb_tm_abd"}
R = TypeVar("R")


@dataclass(frozen=True)
class Leaning:
    """What a session's labels were inverted from, row by row: ``observations`` (n,), each a
    dict joint → the view's raw measurement
    (:attr:`handeyed.calibration.video.FrameLabel.observations`), ``prompts`` (n, 25) the
    pose the vision measured the frame against, radians (NaN: not stored), and ``motion`` (n,)
    the script's motion the frame was filmed in (-1: none, a still capture)."""

    observations: np.ndarray
    prompts: np.ndarray
    motion: np.ndarray

    def any(self) -> bool:
        """Whether a row has an observation :func:`relabel` could invert again."""
        return any(usable(j, v) for seen in self.observations
                   for j, v in (seen or {}).items() if j in LEANS_ON)  # fmt: skip


@dataclass(frozen=True)
class GloveReading:
    """A fitted map's angles of each row's counts (``angles_rad``, n × 25; NaN where it gives
    none) and their variance (``var_rad2``, n × 25, rad²; inf where nothing tells it)."""

    angles_rad: np.ndarray
    var_rad2: np.ndarray


@dataclass(frozen=True)
class Relabelled:
    """Labels after the relabelling: ``angles`` and ``confidence`` (n, 25), radians and 0..1;
    how many labels it inverted again (``count``) and moved by how much (``moved_rad``, RMS);
    and how far the prompt was found off, by angle leaned on and motion (``"angle@motion"`` →
    radians, ``prompt_off_rad``)."""

    angles: np.ndarray
    confidence: np.ndarray
    count: int
    moved_rad: float
    prompt_off_rad: dict[str, float]


def transfer_var(post: JointPosterior, labels_rad: np.ndarray, motion: np.ndarray) -> float:
    """How far (rad², beyond the labels' own noise) a joint's map carries to a motion it did not
    learn from: the map refitted without each motion that labelled it in turn (its Gaussian
    posterior updated exactly, the noise, prior widening, robust weights and design effect
    held at the full fit's, as its cross-validation holds them), its weighted mean squared error
    on that motion's labels, less the labels' noise (σ²/w for a label of weight w). It keeps the
    held-out map's own posterior variance, so it errs toward the prompt. inf with fewer than
    two motions (nothing to tell it by), without the posterior's mean and noise, or where the
    update is singular.

    ``labels_rad`` (n,): the joint's labels at every row of the fit; ``motion`` (n,) each row's.
    """
    if post.theta is None or post.noise_rad is None or post.precision <= 0:
        return float("inf")
    rows, w = post.rows, post.weights
    x, y, m = post.design[rows], labels_rad[rows], motion[rows]
    ok = np.isfinite(y) & (w > 0) & (m >= 0)
    motions = np.unique(m[ok])
    if len(motions) < 2:
        return float("inf")
    eye = np.eye(len(post.theta))
    sq, weight, count = 0.0, 0.0, 0
    for k in motions:
        held = ok & (m == k)
        xk, yk, wk = x[held], y[held], w[held] * post.precision
        # without the motion: precision A − Aₖ, its information b − bₖ; solved as
        # (I − C·Aₖ)·θₖ = θ − C·bₖ (C the posterior covariance), with no inverse of C
        a_k, b_k = (xk * wk[:, None]).T @ xk, xk.T @ (wk * yk)
        try:
            theta = np.linalg.solve(eye - post.cov @ a_k, post.theta - post.cov @ b_k)
        except np.linalg.LinAlgError:
            return float("inf")
        sq += float(w[held] @ np.square(yk - xk @ theta))
        weight += float(w[held].sum())
        count += int(held.sum())
    return max((sq - post.noise_rad**2 * count) / weight, 0.0)


def reading_var(post: JointPosterior, labels_rad: np.ndarray, motion: np.ndarray) -> np.ndarray:
    """The variance (rad², per row) of a fitted map's reading of its joint at each row of the
    fit: :func:`transfer_var` plus the map's posterior variance at the row's counts (which the
    transfer already holds in part: again toward the prompt)."""
    return post.variance_rad2() + transfer_var(post, labels_rad, motion)


def usable(joint: str, observation: object) -> bool:
    """Whether ``observation`` is one :func:`invert` can use for ``joint``: finite numbers, one
    for the back view's abduction, 3 or 9 for the thumb view's flexion (its metacarpal's
    direction, then the index metacarpal's measured and predicted ones)."""
    if not isinstance(observation, list | tuple):
        return False
    sizes = (1,) if joint == "thumb_tm_abd" else (3, 9)
    try:
        values = np.asarray(observation, dtype=float)
    except (TypeError, ValueError):
        return False
    return values.ndim == 1 and len(values) in sizes and bool(np.isfinite(values).all())


def invert(joint: str, observation: list[float], other_rad: float) -> tuple[float, bool]:
    """``joint``'s angle (radians) from its view's ``observation`` at ``other_rad``, the angle
    it leans on (:data:`LEANS_ON`); and whether the observation lies inside what the hand model
    can show there."""
    from handeyed.vision.features import tm_abd_from_observation, tm_flex_from_observation

    other = JOINT_BY_NAME[LEANS_ON[joint]]
    # kept in the joint's range, and on a 0.001-rad grid so the abduction's table is shared
    at = round(float(np.clip(other_rad, other.lower, other.upper)), 3)
    if joint == "thumb_tm_abd":
        return tm_abd_from_observation(float(observation[0]), at)
    return tm_flex_from_observation(observation, at), True


def prompt_var(prompt_rad: np.ndarray, glove_rad: np.ndarray, glove_var_rad2: np.ndarray,
               ) -> float:  # fmt: skip
    """How far (rad²) the prompt is off the user's angle over one motion's frames: the mean
    squared disagreement of the prompt and the glove's reading less the reading's mean
    variance (independent errors add); at least 0."""
    gap = float(np.mean(np.square(glove_rad - prompt_rad)))
    return max(gap - float(np.mean(glove_var_rad2)), 0.0)


def learned_var(wander_var_rad2: float, prompt_spread_rad2: float) -> float:
    """Of the user's wander off the prompt (variance ``wander_var_rad2``), the part a map's
    sensors can tell apart over a motion whose prompt varies by ``prompt_spread_rad2``: the
    sensors see the angle, prompt plus wander, and the wander's best prediction from it
    explains wander² / (wander² + spread) of its variance (rad²)."""
    total = wander_var_rad2 + prompt_spread_rad2
    return wander_var_rad2 * wander_var_rad2 / total if total > 0 else 0.0


def leaned_on(prompt_rad: float, prompt_var_rad2: float, glove_rad: float,
              glove_var_rad2: float) -> float:  # fmt: skip
    """The other angle a label is inverted at: the prompt's and the glove's reading, each
    weighed by the inverse of the error variance a fit would learn from it (the prompt's:
    :func:`learned_var`; the reading's: all of it)."""
    total = prompt_var_rad2 + glove_var_rad2
    trust = prompt_var_rad2 / total if total > 0 else 0.0
    return prompt_rad + trust * (glove_rad - prompt_rad)


def relabel(angles: np.ndarray, confidence: np.ndarray, leaning: Leaning,
            glove: GloveReading) -> Relabelled:  # fmt: skip
    """Every label with a :func:`usable` observation of a joint in :data:`LEANS_ON` and a
    stored prompt, inverted again at :func:`leaned_on` of the angle it leans on, the prompt's
    error :func:`prompt_var` over the frames of its motion, of which a fit would learn
    :func:`learned_var` (0: the motion's labels stand).

    ``angles``, ``confidence`` (n, 25): the labels (NaN: none); ``leaning``: what they were
    inverted from; ``glove``: the fitted map's reading of each row. A row without an
    observation or a prompt, or whose glove reading has no finite variance (nothing tells how
    far the map carries), is returned as it is.
    """
    from handeyed.vision.features import OUTSIDE_TM_ABD_CONFIDENCE

    out, conf = angles.copy(), confidence.copy()
    todo: dict[tuple[str, int], list[int]] = {}  # (joint, motion) → rows to invert again
    for i, seen in enumerate(leaning.observations):
        for joint, observation in (seen or {}).items():
            if joint not in LEANS_ON or not usable(joint, observation):
                continue
            o = JOINT_INDEX[LEANS_ON[joint]]
            known = (angles[i, JOINT_INDEX[joint]], leaning.prompts[i, o],
                     glove.angles_rad[i, o], glove.var_rad2[i, o])  # fmt: skip
            if np.isfinite(known).all():
                todo.setdefault((joint, int(leaning.motion[i])), []).append(i)
    moved: list[float] = []
    spread: dict[str, float] = {}
    for (joint, motion), rows in sorted(todo.items()):
        j, o = JOINT_INDEX[joint], JOINT_INDEX[LEANS_ON[joint]]
        p, g, v = leaning.prompts[rows, o], glove.angles_rad[rows, o], glove.var_rad2[rows, o]
        off = prompt_var(p, g, v)
        spread[f"{LEANS_ON[joint]}@{motion}"] = float(np.sqrt(off))
        learned = learned_var(off, float(np.var(p)))
        if learned == 0.0:
            continue  # the prompt is as good as anything here: the vision's labels stand
        for i, pi, gi, vi in zip(rows, p, g, v, strict=True):
            value, inside = invert(joint, leaning.observations[i][joint],
                                   leaned_on(float(pi), learned, float(gi), float(vi)))  # fmt: skip
            moved.append(value - angles[i, j])
            out[i, j] = value
            if not inside:  # the hand model cannot show it there: as the vision caps it
                conf[i, j] = min(conf[i, j], OUTSIDE_TM_ABD_CONFIDENCE)
    rms = float(np.sqrt(np.mean(np.square(moved)))) if moved else 0.0
    return Relabelled(out, conf, len(moved), rms, spread)


def refit_with_relabelling(
    angles: np.ndarray, confidence: np.ndarray, leaning: Leaning,
    fit: Callable[[np.ndarray, np.ndarray], R], glove_of: Callable[[R], GloveReading],
) -> tuple[R, Relabelled | None]:  # fmt: skip
    """Fit, relabel at the fit's glove reading, fit again (see the module docstring for why
    once); without a label to invert again, or when the relabelling moved none, the first
    fit.

    ``fit(angles, confidence)`` fits the labels; ``glove_of(result)`` is that fit's reading of
    the rows' counts. Returns the fit kept and the relabelling (None: none).
    """
    result = fit(angles, confidence)
    if not leaning.any():
        return result, None
    step = relabel(angles, confidence, leaning, glove_of(result))
    if step.count == 0:
        return result, step  # nothing inverted again: the first fit is the fit
    return fit(step.angles, step.confidence), step
