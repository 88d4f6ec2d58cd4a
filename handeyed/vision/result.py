"""What the vision pipeline measured in one frame (DESIGN §4.5: stored with each capture)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field


@dataclass(frozen=True, slots=True)
class Marker:
    """A marker blob: its ``colour`` name, centroid (``x_px``, ``y_px``, pixels, image x right
    and y down), ``area_px`` (pixels), and once identified the marker ``point`` it is
    (a :data:`handeyed.vision.layout.MARKER_NAMES` entry) and its ``finger``."""

    colour: str
    x_px: float
    y_px: float
    area_px: float
    point: str | None = None
    finger: str | None = None

    def as_json(self) -> dict[str, object]:
        return {
            "colour": self.colour,
            "x_px": self.x_px,
            "y_px": self.y_px,
            "area_px": self.area_px,
            "point": self.point,
            "finger": self.finger,
        }


@dataclass(frozen=True, slots=True)
class VisionResult:
    """The features of one frame.

    ``angles``: joint → measured angle (radians); ``confidence``: joint → 0..1;
    ``unmeasured``: joint → why it could not be measured (every joint the view should measure
    is in exactly one of ``angles`` and ``unmeasured``). ``link_lengths``: ``"F_proximal"``,
    ``"F_middle"``, ``"F_distal"`` (thumb: ``"thumb_proximal"``, ``"thumb_distal"``) as
    fractions of the finger's phalanges' total length. ``fingertip``: finger → (x, y) pixels,
    from the edge map. ``notes``: frame-level warnings (ambiguous markers, unknown blobs).
    ``observations``: joint → the raw view measurement its angle was inverted from, for
    combining two views of one pose (:func:`handeyed.vision.thumb_tm.combine_thumb_tm`):
    ``"thumb_tm_abd"`` the back view's thumb–index metacarpal angle (rad), ``"thumb_tm_flex"``
    the thumb view's metacarpal directions (unit vectors, hand frame).

    Confidence (0..1) is how far a label can be trusted, the weight a fit gives it:
    marker labels multiply the identification quality of each marker used (1 near its
    predicted place, less with distance, halved when ambiguous, ×0.6 when partly hidden) by
    the view factor (how squarely the joint's plane faces the camera); outline labels
    (curled links, :mod:`handeyed.vision.links`) multiply each link's outline quality
    (coverage × parallelism × width fit × uniqueness) instead. docs/vision.md gives the
    measured error per confidence band.
    """

    view: str
    markers: list[Marker]
    angles: dict[str, float]
    confidence: dict[str, float]
    unmeasured: dict[str, str]
    link_lengths: dict[str, float] = field(default_factory=dict)
    fingertip: dict[str, tuple[float, float]] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    observations: dict[str, list[float]] = field(default_factory=dict)

    def to_json(self) -> str:
        """The result as a JSON document (angles in radians, positions in pixels)."""
        data = {
            "view": self.view,
            "markers": [m.as_json() for m in self.markers],
            "angles": self.angles,
            "confidence": self.confidence,
            "unmeasured": self.unmeasured,
            "link_lengths": self.link_lengths,
            "fingertip": {k: [float(v[0]), float(v[1])] for k, v in self.fingertip.items()},
            "notes": self.notes,
            "observations": self.observations,
        }
        return json.dumps(data, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> VisionResult:
        """The inverse of :meth:`to_json`."""
        d = json.loads(text)
        return cls(
            view=d["view"],
            markers=[Marker(**m) for m in d["markers"]],
            angles=d["angles"],
            confidence=d["confidence"],
            unmeasured=d["unmeasured"],
            link_lengths=d.get("link_lengths", {}),
            fingertip={k: (v[0], v[1]) for k, v in d.get("fingertip", {}).items()},
            notes=d.get("notes", []),
            observations={k: list(v) for k, v in d.get("observations", {}).items()},
        )
