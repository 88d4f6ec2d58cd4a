"""What a video calibration's fit is still unsure of, and which part of the guided motion would
make it surer: the measure the guidance (:mod:`handeyed.calibration.guidance`) spends the time
left on.

The session is fitted as it will be at the end (:func:`~handeyed.calibration.refit.fit_session`'s
models, pairing and latency estimate), and each joint's chosen map has a posterior
(:class:`~handeyed.calibration.fit.JointPosterior`). A joint's *uncertainty* is the posterior sd
of its mapped angle, RMS over the poses the session visited (the fit report's ``sd_deg``).

A *part* of a played segment is a run of its moves (keyframe to keyframe). Played again, it
would give about the labels it gave the first time: the same poses, through the same view, with
the same fingers hidden. So its worth for a joint is how much those labels, once more, would
lower the joint's posterior variance: with covariance ``C``, the part's labelled design rows
``D`` with weights ``W`` and the label precision ``λ`` (noise and design effect included),
``C' = (C⁻¹ + λ·DᵀWD)⁻¹``, and the drop is ``tr((C − C')·M)``, ``M`` the mean outer product of
the session's design rows: the mean drop in the squared sd of the mapped angle (given in
degrees²).
That is the expected improvement of a Bayesian linear model, the classical optimal-design
criterion (A-optimality weighted by where the map is used); it cannot see a label's bias, only
how much the labels pin the map down.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from handeyed.calibration.fit import JointPosterior
from handeyed.calibration.motion import Segment
from handeyed.calibration.video import REACTION_S

log = logging.getLogger(__name__)

@dataclass(frozen=True)
class Played:
    """One played ``segment`` and when it started (``start_ns``, the camera's clock)."""

    segment: Segment
    start_ns: int

    @property
    def name(self) -> str:
        return self.segment.name

    def move_of(self, stamps_ns: np.ndarray) -> np.ndarray:
        """The move (0..moves-1) each frame stamp of this segment belongs to: the one the
        animation showed :data:`~handeyed.calibration.video.REACTION_S` before the stamp (the
        user follows it late), the first during the lead-in."""
        seg = self.segment
        t = (np.asarray(stamps_ns, dtype=np.int64) - self.start_ns) / 1e9 - REACTION_S
        move = np.floor((t - seg.lead_in_s) / seg.move_s)
        return np.clip(move, 0, seg.moves - 1).astype(int)

    @classmethod
    def from_json(cls, segment: Mapping[str, Any]) -> Played:
        """From a stored segment's JSON (:meth:`~handeyed.calibration.motion.Segment.to_json`
        with its ``start_ns``)."""
        return cls(Segment.from_json(segment), int(segment["start_ns"]))


@dataclass
class Uncertainty:
    """Every fitted joint's posterior (``posteriors``), and for each row of the fit's data the
    played segment (``segment_of``, an index into ``played``, -1 for none) and move
    (``move_of``) it was recorded in. :meth:`drop` tells what playing a part again would
    give; :meth:`take` counts it as played."""

    posteriors: dict[str, JointPosterior]
    played: list[Played]
    segment_of: np.ndarray
    move_of: np.ndarray
    _info: dict[tuple[str, int, int], np.ndarray] = field(default_factory=dict, repr=False)

    @classmethod
    def of(cls, posteriors: Mapping[str, JointPosterior], played: Sequence[Played],
           stamps_ns: np.ndarray) -> Uncertainty:  # fmt: skip
        """From a fit's ``posteriors``, the ``played`` segments in order, and the fit's rows'
        camera stamps (-1 for a still capture)."""
        stamps = np.asarray(stamps_ns, dtype=np.int64)
        segment_of = np.full(len(stamps), -1)
        move_of = np.zeros(len(stamps), dtype=int)
        for i, p in enumerate(played):
            end = played[i + 1].start_ns if i + 1 < len(played) else np.iinfo(np.int64).max
            rows = (stamps >= p.start_ns) & (stamps < end)
            segment_of[rows] = i
            move_of[rows] = p.move_of(stamps[rows])
        return cls(dict(posteriors), list(played), segment_of, move_of)

    def sd_deg(self) -> dict[str, float]:
        """Per joint, the posterior sd of its mapped angle, RMS over the session's poses."""
        return {j: float(np.degrees(np.sqrt(max(_mean_variance(p, p.cov), 0.0))))
                for j, p in self.posteriors.items()}  # fmt: skip

    def _information(self, joint: str, segment: int, move: int) -> np.ndarray:
        """The precision one more take of ``move`` of ``segment`` adds to ``joint``'s map."""
        key = (joint, segment, move)
        if key not in self._info:
            p = self.posteriors[joint]
            mine = (self.segment_of[p.rows] == segment) & (self.move_of[p.rows] == move)
            d = p.design[p.rows[mine]]
            self._info[key] = p.precision * (d.T * p.weights[mine]) @ d
        return self._info[key]

    def _played_again(self, joint: str, segment: int, first: int, moves: int,
                      pace: float) -> np.ndarray | None:  # fmt: skip
        """``joint``'s posterior covariance once those moves are played again, or None when
        they label it nowhere."""
        info = sum(self._information(joint, segment, m) for m in range(first, first + moves))
        if not np.any(info):
            return None
        return _updated(self.posteriors[joint].cov, pace * np.asarray(info))

    def drop(self, segment: int, first: int, moves: int, pace: float = 1.0) -> dict[str, float]:
        """Per joint, how much the mean squared sd of its mapped angle (degrees²) would fall if
        moves ``first``..``first + moves - 1`` of ``played[segment]`` were played again, ``pace``
        times as slow (as many times the frames)."""
        out = {}
        for joint, p in self.posteriors.items():
            after = self._played_again(joint, segment, first, moves, pace)
            if after is not None:
                out[joint] = float(np.degrees(1.0) ** 2 * (_mean_variance(p, p.cov)
                                                           - _mean_variance(p, after)))  # fmt: skip
        return out

    def take(self, segment: int, first: int, moves: int, pace: float = 1.0) -> None:
        """Count that part as played: every joint's posterior takes its labels once more."""
        for joint, p in list(self.posteriors.items()):
            after = self._played_again(joint, segment, first, moves, pace)
            if after is not None:
                # the labels are not taken yet: the mean they would move is unknown
                self.posteriors[joint] = dataclasses.replace(p, cov=after, theta=None)


def _updated(cov: np.ndarray, information: np.ndarray) -> np.ndarray:
    """``(cov⁻¹ + information)⁻¹``, as ``cov − cov·(I + information·cov)⁻¹·information·cov``
    (no inverse of ``cov`` itself, which may be nearly singular where the prior is tight)."""
    k = len(cov)
    gain = np.linalg.solve(np.eye(k) + information @ cov, information @ cov)
    out = cov - cov @ gain
    return (out + out.T) / 2.0


def _mean_variance(p: JointPosterior, cov: np.ndarray) -> float:
    """Mean over the session's design rows ``d`` of ``dᵀ·cov·d`` (radians²)."""
    return float(np.sum(cov * p.moments))


def session_uncertainty(session: Any) -> Uncertainty | None:
    """The uncertainty of a video session's fit so far (None: nothing to fit yet)."""
    from handeyed.calibration.refit import fit_session
    from handeyed.errors import CalibrationError, SessionError

    try:
        fit = fit_session(session)
        played = [Played.from_json(s.segment) for s in session.segments()]
    except (CalibrationError, SessionError, KeyError, TypeError, ValueError) as err:
        # the guidance is a help, not a step the session needs: without it the session ends
        # with the script (the final fit says what is wrong with it)
        log.warning("guidance: the session so far could not be fitted: %s", err)
        return None
    if fit.data.stamps_ns is None:
        return None
    return Uncertainty.of(fit.result.posteriors, played, fit.data.stamps_ns)
