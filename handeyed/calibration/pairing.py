"""Pairing video frames with the glove: counts interpolated to each frame's exposure time.

A video session has the glove's raw records (100 Hz, stamped ``t_ns`` when read) and the
camera's labelled frames (30 Hz, stamped ``t_ns`` by the camera, some ``latency`` after the
exposure on the records' clock). A frame is paired with the counts linearly interpolated to
``stamp - latency`` between the two records around it; a frame outside the records, or across
a gap in them (lost records, a stall), is not paired. The latency comes from
:mod:`handeyed.calibration.latency`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from handeyed.hand import JOINT_NAMES

#: Records further apart than this around a frame leave it unpaired (ns): the glove's stream had
#: a gap there, and interpolating across it would invent counts.
MAX_GAP_NS = 50_000_000


@dataclass(frozen=True)
class GloveTrack:
    """The glove's records of a session: ``t_ns`` (n,) increasing, ``counts`` (n, S)."""

    t_ns: np.ndarray
    counts: np.ndarray

    def __post_init__(self) -> None:
        if self.t_ns.ndim != 1 or self.counts.ndim != 2 or len(self.t_ns) != len(self.counts):
            raise ValueError("glove track: t_ns (n,) and counts (n, S) must match")

    def at(self, when_ns: np.ndarray, max_gap_ns: int = MAX_GAP_NS) -> np.ndarray:
        """Counts interpolated at each time in ``when_ns`` (m,), (m, S); a row of NaN where
        the time is outside the records or between two more than ``max_gap_ns`` apart."""
        when = np.asarray(when_ns, dtype=np.int64)
        t = self.t_ns.astype(np.int64)
        out = np.full((len(when), self.counts.shape[1]), np.nan)
        if len(t) < 2 or len(when) == 0:
            return out
        i = np.searchsorted(t, when, side="right")
        ok = (i > 0) & (i < len(t))
        i = np.clip(i, 1, len(t) - 1)
        t0, t1 = t[i - 1], t[i]
        ok &= (t1 - t0) <= max_gap_ns
        frac = ((when - t0) / np.maximum(t1 - t0, 1)).astype(float)[:, None]
        rows = self.counts[i - 1] + (self.counts[i] - self.counts[i - 1]) * frac
        out[ok] = rows[ok]
        return out


@dataclass(frozen=True)
class FrameLabels:
    """The labelled frames of a session: camera stamps ``t_ns`` (m,), ``angles`` (m, 25)
    radians (NaN: not measured), ``confidence`` (m, 25) 0..1, for synthetic sessions
    ``truth`` (m, 25, the hand at the true exposure time; NaN when unknown), and
    ``observations`` (m,): per frame a dict joint → the view measurement a label was inverted
    from, ``prompts`` (m, 25) the pose the vision measured it against, radians, and
    ``motion`` (m,) which motion of the script the frame was filmed in, a part played again
    counting as its segment's (:mod:`handeyed.calibration.relabel`; default: none, NaN, -1)."""

    t_ns: np.ndarray
    angles: np.ndarray
    confidence: np.ndarray
    truth: np.ndarray
    observations: np.ndarray = field(default_factory=lambda: no_observations(0))
    prompts: np.ndarray = field(default_factory=lambda: np.zeros((0, len(JOINT_NAMES))))
    motion: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    def __post_init__(self) -> None:
        m = len(self.t_ns)
        defaults = {"observations": lambda: no_observations(m),
                    "prompts": lambda: np.full((m, len(JOINT_NAMES)), np.nan),
                    "motion": lambda: np.full(m, -1, np.int64)}  # fmt: skip
        for name, default in defaults.items():
            given = getattr(self, name)
            if len(given) == m:
                continue
            if len(given):
                raise ValueError(f"frame labels: {name} must have one row per frame ({m})")
            object.__setattr__(self, name, default())  # not given: none for every frame

    @classmethod
    def empty(cls) -> FrameLabels:
        n = len(JOINT_NAMES)
        return cls(np.zeros(0, np.int64), np.zeros((0, n)), np.zeros((0, n)), np.zeros((0, n)))

    @staticmethod
    def concat(parts: list[FrameLabels]) -> FrameLabels:
        if not parts:
            return FrameLabels.empty()
        return FrameLabels(
            np.concatenate([p.t_ns for p in parts]),
            np.concatenate([p.angles for p in parts]),
            np.concatenate([p.confidence for p in parts]),
            np.concatenate([p.truth for p in parts]),
            np.concatenate([p.observations for p in parts]),
            np.concatenate([p.prompts for p in parts]),
            np.concatenate([p.motion for p in parts]),
        )


@dataclass(frozen=True)
class PairedRows:
    """Fitter rows: ``counts`` (n, S) at each frame's exposure, its ``angles``, ``confidence``
    and ``truth`` (n, 25), its stamp ``t_ns`` (n,), ``observations`` (n,), ``prompts``
    (n, 25) and ``motion`` (n,), for the frames that could be paired."""

    counts: np.ndarray
    angles: np.ndarray
    confidence: np.ndarray
    truth: np.ndarray
    t_ns: np.ndarray
    observations: np.ndarray
    prompts: np.ndarray
    motion: np.ndarray


def pair(labels: FrameLabels, glove: GloveTrack, latency_ns: int) -> PairedRows:
    """Each labelled frame with the glove counts at ``stamp - latency_ns`` (see the module
    docstring); frames that measured nothing or cannot be paired are left out."""
    counts = glove.at(labels.t_ns - int(latency_ns))
    keep = np.isfinite(counts).all(axis=1) & np.isfinite(labels.angles).any(axis=1)
    return PairedRows(counts[keep], labels.angles[keep], labels.confidence[keep],
                      labels.truth[keep], np.asarray(labels.t_ns)[keep],
                      labels.observations[keep], labels.prompts[keep],
                      labels.motion[keep])  # fmt: skip


def no_observations(m: int) -> np.ndarray:
    """An object array of ``m`` empty observation dicts."""
    out = np.empty(m, dtype=object)
    for i in range(m):
        out[i] = {}
    return out
