"""Feature extraction (paper §6.4): joint angles, fingertips and relative link lengths.

Angles are measured in 2-D from the marker lines, on the plane the joint moves in: each
identified marker is back-projected from the view's camera onto that plane (the finger's
flexion plane in side and thumb views; in the back view a plane facing the camera at the
marker's predicted depth), which undoes the foreshortening of an oblique view. The markers sit
on the dorsal surface, a link radius away from the joint centre along the bisector of the two
links (see :mod:`~handeyed.vision.layout`); a few fixed-point passes move them back onto the
joint centres before the angles between consecutive links are taken. The fingertip is found by
casting rays from the distal joint outward, in a fan about the middle phalanx' direction, to
the LoG edge map: the longest ray to an edge ends at the tip's edge (paper §6.4, "extrapolate
distally until the end edge of the finger is intersected").

What each view measures: ``side_radial``/``side_ulnar`` the MCP, PIP and DIP flexion of every
long finger whose markers show, the links whose markers are hidden from their
outlines (:mod:`~handeyed.vision.links`), and the palm arch (index CMC from the radial side,
ring and pinky CMC from the ulnar side, against the middle metacarpal); ``back`` the abduction
of each long finger (phalanx line against its own metacarpal line) and the thumb's TM
abduction; ``thumb`` the thumb's MCP and IP flexion (outlines too) and TM flexion. The wrist
views measure ``wrist_pitch`` (``side_wrist``) and ``wrist_yaw`` (``back_wrist``) from the
cuff's markers against the metacarpals (:mod:`~handeyed.vision.wrist`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

from handeyed import hand as hand_model
from handeyed.vision import links, wrist
from handeyed.vision.edges import edge_map
from handeyed.vision.identify import ExpectedLayout, Identification
from handeyed.vision.layout import (
    CUFF_MARKER_TURN,
    CUFF_MARKERS,
    CUFF_RADIUS,
    FINGER_MARKERS,
    HAND_MARKERS,
    MARKER_NAMES,
    metacarpal_radius,
)
from handeyed.vision.views import VIEWS

_MIRROR = np.array([-1.0, 1.0, 1.0])
#: Fingertip search: fan half-width (rad) and number of rays.
TIP_FAN = float(np.radians(40.0))
#: Narrower when the nail marker gives the distal phalanx' direction.
TIP_FAN_NAIL = float(np.radians(25.0))
TIP_RAYS = 33
#: Fixed-point passes moving marker positions onto joint centres.
OFFSET_PASSES = 3
#: The views that measure the long fingers' flexion chains.
SIDE_VIEWS = ("side_radial", "side_ulnar")
#: The CMC joints (palm arch) each side view measures, against the middle metacarpal.
SIDE_CMC = {v: tuple(j for j in VIEWS[v].measures if j.endswith("_cmc"))
            for v in SIDE_VIEWS}  # fmt: skip
#: CMC labels rest on two short marker lines (≈ 20 mm): their confidence is scaled by this.
ARCH_CONFIDENCE = 0.8
#: A TM abduction the back view's angle gives outside what the hand model can show at the
#: TM flexion it is inverted at (the value clamped to the table's end) keeps at most this
#: confidence (a factor on the markers' quality here; a cap where two views or the glove's
#: reading invert it again: :mod:`~handeyed.vision.thumb_tm`, ``calibration.relabel``).
OUTSIDE_TM_ABD_CONFIDENCE = 0.2
#: A CMC angle farther than this (rad) outside the joint's range of motion is not a label.
ARCH_MARGIN = float(np.radians(8.0))
#: A blob this many times a marker's expected area (foreshortened) is two markers merged: its
#: centroid is not the marker's, so the wrist's palm reference leaves it out.
MERGED_AREA = 1.6
#: An outline link that started at a PIP or DIP marker's joint centre is searched again from
#: the centre placed with the outline's direction when the two are this far apart (mm).
RESTART_MM = 1.0
#: Searched again from a PIP centre, a middle phalanx whose outline axis passes this far from
#: it (mm) gives no PIP label, and a nearer miss a proportionally weaker one (the phalanx' axis
#: runs through its joint centres; on curled side views 4 of the 11 PIP links that missed by
#: more than 1.5 mm were over 5° off, 19 of the 91 nearer ones). Not applied to the DIP: there
#: it only removed good labels.
AXIS_MISS_MM = 2.0


def _unit(v: np.ndarray) -> np.ndarray:
    """``v`` (a 2- or 3-vector) scaled to unit length (unchanged if zero)."""
    n = math.sqrt(float(v @ v))
    return v / n if n > 0 else v


@functools.lru_cache(maxsize=8)
def _fan_offsets(fan: float) -> np.ndarray:
    """The fingertip rays' angles about the search direction, ±``fan`` radians (read-only)."""
    offsets = np.linspace(-fan, fan, TIP_RAYS)
    offsets.flags.writeable = False
    return offsets


def _unit3(x: float, y: float, z: float) -> tuple[float, float, float]:
    """The 3-vector (x, y, z) scaled to unit length (unchanged if zero), in Python floats."""
    n = math.sqrt(x * x + y * y + z * z)
    return (x / n, y / n, z / n) if n > 0 else (x, y, z)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    # np.cross costs ~40 µs of argument handling per call; the chain needs dozens per frame.
    a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
    b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def flex_angle(u_prev: np.ndarray, u_next: np.ndarray, axis: np.ndarray) -> float:
    """Flexion (radians, positive toward the palm) from link ``u_prev`` to ``u_next``.

    The FK flexes by a rotation of ``-θ`` about the joint's ``+x`` axis, hence the sign.
    """
    s = float(_cross(u_prev, u_next) @ axis)
    return -float(np.arctan2(s, float(u_prev @ u_next)))


@dataclass
class _Measured:
    angles: dict[str, float]
    confidence: dict[str, float]
    unmeasured: dict[str, str]
    link_lengths: dict[str, float]
    fingertip: dict[str, tuple[float, float]]
    observations: dict[str, list[float]] = field(default_factory=dict)


@dataclass(frozen=True)
class _OutlinePass:
    """One pass of the outline search along a finger's chain, per link (right frame): its
    direction (None: not measured) and confidence, why it was not measured, which links came
    from their outlines, and how far the joint at each link's start is trusted (0..1)."""

    dirs: list[np.ndarray | None]
    conf: list[float]
    why: list[str]
    from_outline: set[int]
    trust: list[float]


class FeatureExtractor:
    """Measures the joints of one view from identified markers (and the image, for tips)."""

    def __init__(self, image: np.ndarray, layout: ExpectedLayout, ident: Identification, *,
                 outlines: bool = True) -> None:  # fmt: skip
        self.image = image
        self.layout = layout
        self.ident = ident
        self.cam = layout.camera
        self.mirror = layout.hand == "left"
        self.length = layout.hand_length
        self.axes = layout.axes  # right-hand frame
        self.out = _Measured({}, {}, {}, {}, {})
        self.outlines = outlines
        #: finger → (metacarpal point, MCP joint centre), right frame, from its chain's markers.
        self._metacarpals: dict[str, tuple[np.ndarray | None, np.ndarray | None]] = {}
        self._outline: dict[str, links.OutlineMap] = {}
        self._shift: np.ndarray | None = None

    # --- geometry helpers ------------------------------------------------------------------

    def _to_right(self, pts: np.ndarray) -> np.ndarray:
        return pts * _MIRROR if self.mirror else pts

    def _from_right(self, pts: np.ndarray) -> np.ndarray:
        return pts * _MIRROR if self.mirror else pts

    def _uv(self, names: tuple[str, ...]) -> np.ndarray:
        xy = [[self.ident.points[n].x_px, self.ident.points[n].y_px] for n in names]
        return np.array(xy, float).reshape(-1, 2)

    def _on_plane(
        self, uv: np.ndarray, normal_right: np.ndarray, through: np.ndarray
    ) -> np.ndarray:
        """Right-hand-frame 3-D points where pixels ``uv`` meet a plane (given right-hand)."""
        n = self._from_right(normal_right)
        pts = self.cam.backproject_to_plane(uv, n, through)
        return self._to_right(pts)

    def _project(self, pts_right: np.ndarray) -> np.ndarray:
        uv, _ = self.cam.project(self._from_right(np.atleast_2d(pts_right)))
        return uv

    def _marker_expected(self, name: str) -> np.ndarray:
        return self.layout.geometry.marker_pos[MARKER_NAMES.index(name)]

    def _metacarpal_axis(self, finger: str) -> np.ndarray:
        """The axis normal to the metacarpal's flexion plane (right frame, before abduction)."""
        pts = self.layout.geometry.points
        chain = hand_model.CHAIN_POINTS[finger]
        meta_dir = _unit(self._to_right(pts[chain[1]] - pts[chain[0]]))
        return _unit(_cross(meta_dir, self.axes[finger][1]))

    def _quality(self, names: tuple[str, ...]) -> float:
        return float(math.prod(self.ident.quality[n] for n in names))

    def _missing_reason(self, names: tuple[str, ...]) -> str | None:
        gone = [n for n in names if n not in self.ident.points]
        if not gone:
            return None
        return "; ".join(self.ident.missing.get(n, f"marker {n} not found") for n in gone)

    def _set(self, joint: str, value: float, conf: float) -> None:
        self.out.angles[joint] = float(value)
        self.out.confidence[joint] = float(min(max(conf, 0.0), 1.0))

    def _skip(self, joint: str, reason: str) -> None:
        self.out.unmeasured[joint] = reason

    # --- joint centres from dorsal markers --------------------------------------------------

    def _joints_from_markers(
        self, finger: str, m: list[np.ndarray | None], axis: np.ndarray,
        known: list[np.ndarray | None] | None = None,
    ) -> list[np.ndarray | None]:  # fmt: skip
        """Points on the bones (right frame) under markers ``m`` (meta, knuckles…, nail).

        Returns [metacarpal point, MCP, (PIP, DIP | IP), distal-phalanx point]: the meta and
        nail markers sit straight above their bone, knuckle markers along the bisector of the
        two links; the links' directions come from the previous pass, or from ``known`` (link
        directions measured otherwise, e.g. from outlines) where a link's markers are missing.
        """
        r_m = metacarpal_radius(finger) * self.length
        r_f = hand_model.LINK_RADIUS[finger] * self.length
        radii = [r_m, r_m] + [r_f] * (len(m) - 2)
        # In Python floats (3-tuples): numpy's calls on 3-vectors cost more than the sums. A
        # norm is summed in order, not by BLAS' dot: the centres move by ≲ 1e-14 mm.
        ax, ay, az = axis.tolist()
        marks = [None if p is None else tuple(p.tolist()) for p in m]
        hints = [None if d is None else tuple(d.tolist()) for d in known or [None] * len(m)]
        joints: list[tuple[float, float, float] | None] = list(marks)
        last = len(m) - 1
        for _ in range(OFFSET_PASSES):
            dirs: list[tuple[float, float, float] | None] = []
            for k in range(last):
                a, b = joints[k], joints[k + 1]
                dirs.append(hints[k] if a is None or b is None
                            else _unit3(b[0] - a[0], b[1] - a[1], b[2] - a[2]))  # fmt: skip
            normals = [None if d is None else  # axis × d
                       _unit3(ay * d[2] - az * d[1], az * d[0] - ax * d[2], ax * d[1] - ay * d[0])
                       for d in dirs]  # fmt: skip
            new: list[tuple[float, float, float] | None] = []
            for k, mk in enumerate(marks):
                if mk is None:
                    new.append(None)
                    continue
                if k == 0:
                    n = normals[0]
                elif k == last:
                    n = normals[last - 1]
                else:
                    n_in, n_out = normals[k - 1], normals[k]
                    if n_in is not None and n_out is not None:
                        n = _unit3(n_in[0] + n_out[0], n_in[1] + n_out[1], n_in[2] + n_out[2])
                    else:
                        n = n_in if n_in is not None else n_out
                r = radii[k]
                new.append(
                    mk if n is None else (mk[0] - r * n[0], mk[1] - r * n[1], mk[2] - r * n[2])
                )
            joints = new
        return [None if p is None else np.array(p) for p in joints]

    # --- fingertip from the edge map --------------------------------------------------------

    def fingertip(self, start_uv: np.ndarray, direction_uv: np.ndarray, reach_px: float,
                  skip: list[tuple[np.ndarray, float]], fan: float = TIP_FAN,
                  ) -> np.ndarray | None:  # fmt: skip
        """The tip's edge point (pixels) from the distal joint ``start_uv``, or None.

        Rays fan ±``fan`` (radians) about ``direction_uv``; each stops at its first edge pixel
        (ignoring discs ``skip`` = [(centre, radius)], the markers' own rims). The longest
        rays end on the tip's round end; the middle of that run is returned.
        """
        h, w = self.image.shape[:2]
        ang = float(np.arctan2(direction_uv[1], direction_uv[0])) + _fan_offsets(fan)
        steps = np.arange(2.0, reach_px, 0.7)
        xs = start_uv[0] + np.cos(ang)[:, None] * steps[None, :]
        ys = start_uv[1] + np.sin(ang)[:, None] * steps[None, :]
        reach = (xs.min(), xs.max(), ys.min(), ys.max())  # the samples, unclipped
        # Edges only where the rays go (plus the kernel's reach), not the whole frame.
        x0, x1 = int(max(0, reach[0] - 6)), int(min(w, reach[1] + 7))
        y0, y1 = int(max(0, reach[2] - 6)), int(min(h, reach[3] + 7))
        if x1 - x0 < 12 or y1 - y0 < 12:
            return None
        edges = edge_map(self.image[y0:y1, x0:x1]).edges
        ix = np.clip(np.round(xs).astype(int) - x0, 0, x1 - x0 - 1)
        iy = np.clip(np.round(ys).astype(int) - y0, 0, y1 - y0 - 1)
        hit = edges[iy, ix]
        # A disc that does not reach the samples' box cannot hide any of them.
        discs = [
            (c, r)
            for c, r in skip
            if reach[0] - r <= c[0] <= reach[1] + r and reach[2] - r <= c[1] <= reach[3] + r
        ]
        if discs:
            # Only the samples on an edge can be hidden: a few percent of them.
            rows, cols = np.nonzero(hit)
            px, py = xs[rows, cols], ys[rows, cols]
            hidden = np.zeros(len(rows), bool)
            for centre, radius in discs:
                hidden |= ~(np.hypot(px - centre[0], py - centre[1]) > radius)
            hit[rows[hidden], cols[hidden]] = False
        any_hit = hit.any(axis=1)
        if not any_hit.any():
            return None
        dist = np.where(any_hit, hit.argmax(axis=1), 0)
        # A ray slipping through a gap in the tip's edge runs on to something farther: a
        # 3-ray median ignores such lone spikes before taking the longest.
        padded = np.concatenate([dist[:1], dist, dist[-1:]])
        a, b, c = padded[:-2], padded[1:-1], padded[2:]
        smooth = np.maximum(np.minimum(a, b), np.minimum(np.maximum(a, b), c))  # median of 3
        best = int(np.argmax(smooth))
        # The tip's round end gives a flat-topped run of near-longest rays: its middle ray
        # points along the finger's axis.
        near = any_hit & (dist >= smooth[best] - 2.5)
        lo = best
        while lo > 0 and near[lo - 1]:
            lo -= 1
        hi = best
        while hi < len(dist) - 1 and near[hi + 1]:
            hi += 1
        if not near[best] and not near[lo : hi + 1].any():
            return None
        mid = (lo + hi) // 2
        r = np.array([k for k in (mid - 1, mid, mid + 1) if lo <= k <= hi and near[k]])
        if len(r) == 0:
            return None
        return np.array([xs[r, dist[r]].mean(), ys[r, dist[r]].mean()])

    def _find_tip(self, finger: str, joint: np.ndarray, toward: np.ndarray, axis: np.ndarray,
                  plane_point: np.ndarray, fan: float = TIP_FAN) -> np.ndarray | None:  # fmt: skip
        """The fingertip edge as a right-frame point on the finger plane, or None.

        The search starts at the last joint centre ``joint`` and fans about the direction to
        ``toward`` (a point further along the distal phalanx, or the previous joint mirrored).
        """
        uv = self._project(np.vstack([joint, toward]))
        direction = uv[1] - uv[0]
        span = float(np.linalg.norm(direction))
        if span < 2.0:
            return None
        expected = float(np.linalg.norm(toward - joint))
        links = hand_model.LINK_LENGTHS[finger]
        reach = (links[-1] + hand_model.LINK_RADIUS[finger]) * self.length / expected * span
        skip = [(self._uv((n,))[0], self.layout.marker_px + 3.0)
                for n in FINGER_MARKERS[finger] if n in self.ident.points]  # fmt: skip
        tip_uv = self.fingertip(uv[0], direction, 1.4 * reach, skip, fan)
        if tip_uv is None:
            return None
        self.out.fingertip[finger] = (float(tip_uv[0]), float(tip_uv[1]))
        return self._on_plane(tip_uv[None, :], axis, plane_point)[0]

    # --- views ------------------------------------------------------------------------------

    def _markers_on_plane(self, finger: str, axis: np.ndarray,
                          through: np.ndarray) -> list[np.ndarray | None]:  # fmt: skip
        """The finger's identified markers (None where missing) on its flexion plane."""
        names = FINGER_MARKERS[finger]
        seen = tuple(n for n in names if n in self.ident.points)
        on_plane = (dict(zip(seen, self._on_plane(self._uv(seen), axis, through), strict=True))
                    if seen else {})  # fmt: skip
        m: list[np.ndarray | None] = [on_plane.get(n) for n in names]
        if finger != "thumb" and m[0] is not None:
            # An abducted finger's plane is turned from its metacarpal's: the metacarpal marker
            # goes onto the metacarpal's own plane, through the MCP knuckle as measured (so
            # both planes scale together when the hand is nearer or farther than predicted).
            knuckle = m[1] if m[1] is not None else through
            m[0] = self._on_plane(self._uv((names[0],)), self._metacarpal_axis(finger), knuckle)[0]
        return m

    def chain(self, finger: str) -> None:
        """Flexion of one finger's chain from its markers on its flexion plane."""
        names = FINGER_MARKERS[finger]
        axis = self.axes[finger][0]
        joints: tuple[str, ...]
        if finger == "thumb":
            joints = ("thumb_mcp", "thumb_ip")
        else:
            joints = (f"{finger}_mcp", f"{finger}_pip", f"{finger}_dip")
        through = self._marker_expected(names[1])
        m = self._markers_on_plane(finger, axis, through)
        pts = self._joints_from_markers(finger, m, axis)
        # The fingertip (edge map), from the last joint along the distal phalanx.
        last_joint, nail = pts[-2], pts[-1]
        tip = None
        if last_joint is not None and (nail is not None or pts[-3] is not None):
            # Without the nail marker the distal phalanx is taken to continue the middle one
            # (the tip then only serves the link lengths, never the DIP angle: measured
            # that way the DIP came out up to 60° wrong when the tip's edge was crowded).
            before = pts[-3]
            toward = nail if nail is not None else 2 * last_joint - before
            fan = TIP_FAN_NAIL if nail is not None else TIP_FAN
            tip = self._find_tip(finger, last_joint, toward, axis, through, fan)
        view_factor = abs(float(self._from_right(axis) @ self.cam.axis))
        for k, joint in enumerate(joints):
            a, b, c = pts[k], pts[k + 1], pts[k + 2]
            needed = names[k : k + 3]
            if a is None or b is None or c is None:
                why = self._missing_reason(tuple(needed)) or "markers not found"
                self._skip(joint, why)
                continue
            theta = flex_angle(_unit(b - a), _unit(c - b), axis)
            conf = self._quality(tuple(n for n in needed if n in self.ident.points)) * view_factor
            self._set(joint, theta, conf)
        self._link_lengths(finger, pts, tip)
        measured: list[np.ndarray | None] = [None] * (len(names) - 1)
        if self.outlines and any(j in self.out.unmeasured for j in joints):
            measured = self._outline_chain(finger, joints, m, pts, axis, through, view_factor)
        # The metacarpal line (palm arch): knuckle centres with every link's direction known,
        # measured or else prompted (a curled MCP's marker sits on the bisector: taking it
        # straight above the joint put the centre 5 mm off). With every marker seen, each
        # link's direction is its markers' own and the centres are those found above.
        arch = pts
        if any(p is None for p in m):
            prompted = self._prompted_dirs(finger)
            known = [d if d is not None else p for d, p in zip(measured, prompted, strict=True)]
            arch = self._joints_from_markers(finger, m, axis, known=known)
        self._metacarpals[finger] = (arch[0], arch[1])

    # --- curled fingers from the phalanges' outlines (links.py) --------------------------------

    def _marker_shift(self) -> np.ndarray:
        """Median displacement (pixels) of the identified markers from their prediction
        (computed once a frame)."""
        if self._shift is None:
            names = [n for n in self.ident.points if n in HAND_MARKERS]  # the cuff turns apart
            k = [MARKER_NAMES.index(n) for n in names]
            self._shift = (np.median(self._uv(tuple(names)) - self.layout.uv[k], axis=0)
                           if names else np.zeros(2))  # fmt: skip
        return self._shift

    def _outline_map(self, finger: str) -> links.OutlineMap:
        """The outline edge map around ``finger``'s chain, computed once a frame when first
        needed: only where its links can be, not the whole hand (the map costs in proportion
        to its area; in the thumb view the hand's box was 2.5× the thumb's)."""
        if finger not in self._outline:
            h, w = self.image.shape[:2]
            pts = self.layout.geometry.points
            chain = np.array([pts[p] for p in hand_model.CHAIN_POINTS[finger]])
            uv, _ = self.cam.project(chain)
            uv = uv + self._marker_shift()
            pad = 40.0 * w / 640.0
            x0, y0 = (max(0, int(v)) for v in uv.min(axis=0) - pad)
            x1, y1 = int(min(w, uv[:, 0].max() + pad)), int(min(h, uv[:, 1].max() + pad))
            self._outline[finger] = links.outline_map(self.image, (x0, y0, x1, y1))
        return self._outline[finger]

    def _predicted_joint(self, finger: str, k: int, axis: np.ndarray,
                         through: np.ndarray) -> np.ndarray:  # fmt: skip
        """Joint ``k`` of the finger's chain as prompted, moved with the markers' shift, on
        the flexion plane (right frame)."""
        point = self.layout.geometry.points[hand_model.CHAIN_POINTS[finger][k]]
        uv, _ = self.cam.project(point[None, :])
        return self._on_plane(uv + self._marker_shift(), axis, through)[0]

    def _prompted_dirs(self, finger: str) -> list[np.ndarray | None]:
        """The unit directions (right frame) of the finger's links as prompted."""
        pts = self.layout.geometry.points
        chain = [self._to_right(pts[n]) for n in hand_model.CHAIN_POINTS[finger]]
        return [_unit(chain[k + 1] - chain[k]) for k in range(len(chain) - 1)]

    def _follow_outlines(
        self, finger: str, joints: tuple[str, ...], pts: list[np.ndarray | None],
        axis: np.ndarray, through: np.ndarray, centred: bool = False,
    ) -> _OutlinePass:  # fmt: skip
        """One pass along the chain from the joint centres ``pts`` (:class:`_OutlinePass`).

        ``centred``: the PIP/DIP centres in ``pts`` were placed with both their links, so a
        link's axis must pass through the centre it starts at: where its outline misses the
        centre, the joint there is trusted the less (not at all at :data:`AXIS_MISS_MM`)."""
        names = FINGER_MARKERS[finger]
        lengths = [x * self.length for x in hand_model.LINK_LENGTHS[finger]]
        r_f = hand_model.LINK_RADIUS[finger] * self.length
        visible = links.outline_visibility(self.layout.geometry, self.cam)
        n_links = len(lengths)
        dirs: list[np.ndarray | None] = [None] * n_links
        conf: list[float] = [0.0] * n_links
        why: list[str] = [""] * n_links
        trust: list[float] = [1.0] * n_links
        if pts[0] is not None and pts[1] is not None:
            dirs[0], conf[0] = _unit(pts[1] - pts[0]), self._quality(names[:2])
        else:
            # The prompted metacarpal, as the hand is held: the hold's turn is not taken out.
            p0 = self._predicted_joint(finger, 0, axis, through)
            p1 = self._predicted_joint(finger, 1, axis, through)
            dirs[0], conf[0] = _unit(p1 - p0), 0.5
        start: np.ndarray | None = (
            pts[1] if pts[1] is not None else self._predicted_joint(finger, 1, axis, through)
        )
        from_outline: set[int] = set()
        for k in range(1, n_links):
            begin, end = pts[k], pts[k + 1]
            if begin is not None and end is not None:
                dirs[k], conf[k] = _unit(end - begin), self._quality(names[k : k + 2])
                start = end if k + 1 < n_links else None
                continue
            prev = dirs[k - 1]
            if begin is not None:
                start = begin
            if prev is None or start is None:
                why[k] = "the link before it was not measured"
                continue
            if visible.get(f"{finger}_{k}", 0.0) < links.MIN_VISIBLE:
                why[k] = f"{finger} link {k} outline hidden in this view"
                start = None
                continue
            flex = float(self.layout.prompt[hand_model.JOINT_INDEX[joints[k - 1]]])
            found = links.follow_link(
                self._outline_map(finger), start, prev, flex, lengths[k], r_f, axis,
                lambda p: self.cam.project(self._from_right(np.atleast_2d(p))),
                lambda uv: self._on_plane(uv, axis, through), self.cam.fx,
            )  # fmt: skip
            if found is None:
                why[k] = f"no parallel outline edges for {finger} link {k}"
                start = None
                continue
            dirs[k], conf[k] = found.direction, found.confidence
            if centred and k == 2 and begin is not None:
                miss = float(np.linalg.norm(found.start - begin))
                trust[k] = max(0.0, 1.0 - miss / AXIS_MISS_MM)
            start = found.end
            from_outline.add(k)
        return _OutlinePass(dirs, conf, why, from_outline, trust)

    def _outline_chain(self, finger: str, joints: tuple[str, ...], m: list[np.ndarray | None],
                       pts: list[np.ndarray | None], axis: np.ndarray, through: np.ndarray,
                       view_factor: float) -> list[np.ndarray | None]:  # fmt: skip
        """Joints the markers left unmeasured, from the links' parallel outline edges; returns
        the link directions the outlines measured (None for the others).

        Each link's direction comes from its two markers when both are seen, otherwise from
        its outline (:func:`handeyed.vision.links.follow_link`), following the chain from the
        MCP joint; a joint angle needs both its links. Once the outlines have given the
        missing links, the markers' joint centres are placed again with those directions (a
        knuckle marker sits on the bisector of *both* its links: with only one known, a curled
        MCP's centre was 5 mm off and the metacarpal's direction 4° off). ``m`` are the
        markers on the flexion plane, ``pts`` the joint centres placed from them.
        """
        found = self._follow_outlines(finger, joints, pts, axis, through)
        if found.from_outline:
            placed = self._joints_from_markers(finger, m, axis, known=found.dirs)
            # A PIP or DIP marker whose next link's marker is hidden had its centre placed
            # with the link before alone (6 mm off at a 95° PIP), and the next link's outline
            # search started there: it read a hooked finger's PIP 9° high and its DIP 9° low.
            # From the centre placed with both links the search is run again (links before
            # the PIP start where they did, so they are found as before).
            restart = pts[:2] + placed[2:]
            if any(k >= 2 and pts[k] is not None and placed[k] is not None
                   and float(np.linalg.norm(placed[k] - pts[k])) > RESTART_MM  # type: ignore[operator]
                   for k in found.from_outline):  # fmt: skip
                again = self._follow_outlines(finger, joints, restart, axis, through, True)
                if again.from_outline >= found.from_outline:  # never loses a link found before
                    found = again
                    placed = self._joints_from_markers(finger, m, axis, known=found.dirs)
            pts = placed
            for k in range(len(found.dirs)):
                if k not in found.from_outline and pts[k] is not None and pts[k + 1] is not None:
                    found.dirs[k] = _unit(pts[k + 1] - pts[k])  # type: ignore[operator]
        dirs, conf, why, from_outline, trust = (found.dirs, found.conf, found.why,
                                                found.from_outline, found.trust)  # fmt: skip
        for k, joint in enumerate(joints, start=1):
            if joint not in self.out.unmeasured:
                continue
            u_prev, u_next = dirs[k - 1], dirs[k]
            if u_prev is None or u_next is None or not from_outline & {k - 1, k}:
                reason = why[k] or why[k - 1] or "its links' markers are missing"
                self.out.unmeasured[joint] += f"; outline: {reason}"
                continue
            c = conf[k - 1] * conf[k] * trust[k] * view_factor
            if c < links.MIN_CONFIDENCE:
                self.out.unmeasured[joint] += (
                    f"; outline: too weak to be a label (confidence {c:.2f} < "
                    f"{links.MIN_CONFIDENCE})"
                )
                continue
            del self.out.unmeasured[joint]
            self._set(joint, flex_angle(u_prev, u_next, axis), c)
        return [d if k in from_outline else None for k, d in enumerate(dirs)]

    def _link_lengths(self, finger: str, pts: list[np.ndarray | None],
                      tip: np.ndarray | None) -> None:  # fmt: skip
        """Phalanx lengths as fractions of the finger's phalanges, when all are found."""
        joints = [p for p in pts[1:-1] if p is not None]
        if tip is None or len(joints) != len(pts) - 2:
            return
        r_f = hand_model.LINK_RADIUS[finger] * self.length
        end = tip - r_f * _unit(tip - joints[-1])
        chain = [*joints, end]
        seg = [float(np.linalg.norm(chain[i + 1] - chain[i])) for i in range(len(chain) - 1)]
        labels = ("proximal", "middle", "distal") if finger != "thumb" else ("proximal", "distal")
        total = sum(seg)
        for lab, length in zip(labels, seg, strict=True):
            self.out.link_lengths[f"{finger}_{lab}"] = length / total

    def side(self) -> None:
        for finger in hand_model.LONG_FINGERS:
            self.chain(finger)
        for joint in SIDE_CMC[self.layout.view]:
            self._palm_arch(joint)

    def _palm_arch(self, joint: str) -> None:
        """A CMC joint (palm arch): the finger's metacarpal turned toward the palm against the
        middle metacarpal (which has no CMC joint), about the finger's CMC flexion axis.

        Both metacarpals come from their ``meta`` marker and MCP knuckle (the chain's joint
        centres); the angle between them at rest (the metacarpals fan out) is taken off.
        """
        finger = joint.split("_")[0]
        names = (f"{finger}_meta", f"{finger}_mcp", "middle_meta", "middle_mcp")
        reason = self._missing_reason(names)
        own = self._metacarpals.get(finger, (None, None))
        ref = self._metacarpals.get("middle", (None, None))
        if reason:
            self._skip(joint, reason)
            return
        if own[0] is None or own[1] is None or ref[0] is None or ref[1] is None:
            self._skip(joint, "metacarpal markers not on their planes")
            return
        axis = self._metacarpal_axis(finger)
        d_own, d_ref = _unit(own[1] - own[0]), _unit(ref[1] - ref[0])
        value = flex_angle(d_ref, d_own, axis) - _rest_arch(finger, self.layout.prompt)
        if not hand_model.within_range(joint, value, ARCH_MARGIN):
            self._skip(joint, f"metacarpal lines give {np.degrees(value):.0f}°, outside the "
                              "joint's range (a marker taken for another?)")  # fmt: skip
            return
        view_factor = abs(float(self._from_right(axis) @ self.cam.axis))
        self._set(joint, value, self._quality(names) * view_factor * ARCH_CONFIDENCE)

    # --- the wrist: the cuff's line against the middle metacarpal (wrist.py) ---------------

    def wrist(self) -> None:
        """The wrist angles this view measures."""
        measures = VIEWS[self.layout.view].measures
        if "wrist_pitch" in measures:
            self._wrist_pitch()
        if "wrist_yaw" in measures:
            self._wrist_yaw()

    def _prompted_wrist(self) -> tuple[float, float]:
        p = self.layout.prompt
        return (float(p[hand_model.JOINT_INDEX["wrist_pitch"]]),
                float(p[hand_model.JOINT_INDEX["wrist_yaw"]]))  # fmt: skip

    def _wrist_angle(self, joint: str, plane: tuple[np.ndarray, np.ndarray, np.ndarray],
                     cuff_through: list[np.ndarray]) -> None:  # fmt: skip
        """``joint`` from the cuff's line against the palm's turn, both on planes with the
        normal ``plane[0]`` (in-plane axes ``plane[1]`` at 0, ``plane[2]`` at +π/2; right
        frame), the cuff markers' through the points ``cuff_through`` (this camera's frame)."""
        reason = self._missing_reason(CUFF_MARKERS)
        if reason:
            self._skip(joint, reason)
            return
        normal, e, f = plane
        wanted = wrist.PALM_MARKERS[joint]
        area = dict(zip(MARKER_NAMES, self.layout.area_px, strict=True))
        palm = [n for n in wanted if n in self.ident.points and n not in self.ident.ambiguous
                and self.ident.points[n].area_px < MERGED_AREA * area[n]]  # fmt: skip
        if len(palm) < wrist.MIN_PALM_MARKERS[joint]:
            why = self._missing_reason(wanted) or "merged with or as near as a neighbour's blob"
            self._skip(joint, f"{len(palm)} of the hand's reference markers ({', '.join(wanted)})"
                              f" found whole: {why}")  # fmt: skip
            return
        cuff = np.vstack([self._on_plane(self._uv((n,)), normal, p)
                          for n, p in zip(CUFF_MARKERS, cuff_through, strict=True)])  # fmt: skip
        predicted = self._to_right(np.array([self._marker_expected(n) for n in palm]))
        observed = np.vstack([self._on_plane(self._uv((n,)), normal, self._marker_expected(n))
                              for n in palm])  # fmt: skip
        quality = np.array([self.ident.quality[n] for n in palm])
        turn = wrist.palm_turn(observed, predicted, e, f, quality)
        value = wrist.wrist_angle(_unit(cuff[0] - cuff[1]), turn, e, f)
        if not hand_model.within_range(joint, value, wrist.WRIST_MARGIN):
            self._skip(joint, f"cuff line gives {np.degrees(value):.0f}°, outside the joint's "
                              "range (a blob taken for a cuff marker?)")  # fmt: skip
            return
        view_factor = abs(float(self._from_right(normal) @ self.cam.axis))
        conf = self._quality(CUFF_MARKERS) * float(quality.mean()) * view_factor
        self._set(joint, value, conf * len(palm) / len(wanted))

    def _wrist_pitch(self) -> None:
        """Pitch: the cuff line on the forearm's pitch plane at the prompted yaw."""
        _, yaw = self._prompted_wrist()
        plane = wrist.pitch_plane(yaw)
        # The markers sit CUFF_RADIUS from the axis, turned toward the thumb: their line is
        # off the axis' plane by this much along its normal.
        offset = CUFF_RADIUS * math.sin(CUFF_MARKER_TURN) * self.length
        centre = self._to_right(self.layout.geometry.points["wrist"])
        through = self._from_right(centre + offset * plane[0])
        self._wrist_angle("wrist_pitch", plane, [through, through])

    def _wrist_yaw(self) -> None:
        """Yaw: the cuff line on planes parallel to the back of the hand, each marker's at its
        predicted depth."""
        through = [self._marker_expected(n) for n in CUFF_MARKERS]
        self._wrist_angle("wrist_yaw", wrist.YAW_PLANE, through)

    def thumb(self) -> None:
        self.chain("thumb")
        # TM flexion: the metacarpal's turn about the TM flexion axis (the FK's rotated x).
        names = FINGER_MARKERS["thumb"][:2]
        reason = self._missing_reason(names)
        if reason:
            self._skip("thumb_tm_flex", reason)
            return
        axis = self.axes["thumb"][0]
        p = self._on_plane(self._uv(names), axis, self._marker_expected(names[1]))
        u = _unit(p[1] - p[0])
        tm_abd = float(self.layout.prompt[hand_model.JOINT_INDEX["thumb_tm_abd"]])
        pre, _ = _thumb_tm_frames(tm_abd)
        # The whole hand turned in the user's grip turns the thumb with it: the index
        # metacarpal, seen in the same view, measures that turn so it can be taken out.
        ref = ("index_meta", "index_mcp")
        conf = self._quality(names)
        obs = [*u]
        if self._missing_reason(ref) is None:
            normal = pre[:, 0]
            q = self._on_plane(self._uv(ref), normal, self._marker_expected(ref[1]))
            k = [MARKER_NAMES.index(n) for n in ref]
            q0 = self._on_plane(self.layout.uv[k], normal, self._marker_expected(ref[1]))
            obs += [*_unit(q[1] - q[0]), *_unit(q0[1] - q0[0])]
            conf *= self._quality(ref)
        else:
            conf *= 0.5
        self.out.observations["thumb_tm_flex"] = [float(x) for x in obs]
        self._set("thumb_tm_flex", tm_flex_from_observation(obs, tm_abd), conf * 0.9)

    def back(self) -> None:
        normal = self.cam.axis  # planes facing the camera, one per marker at its predicted depth
        names = tuple(self.ident.points)
        through = np.array([self._marker_expected(n) for n in names])
        # One plane per marker, all facing the camera: the ray meets it at the marker's
        # predicted distance along the viewing axis.
        rays = self.cam.rays(self._uv(names))
        centre = self.cam.centre
        s = ((through - centre) @ normal) / (rays @ normal)
        pts = dict(zip(names, self._to_right(centre + rays * s[:, None]), strict=True))
        for finger in hand_model.LONG_FINGERS:
            joint = f"{finger}_abd"
            meta, mcp = f"{finger}_meta", f"{finger}_mcp"
            reason = self._missing_reason((meta, mcp))
            chain = (f"{finger}_pip", f"{finger}_dip", f"{finger}_nail")
            distal = [n for n in chain if n in pts]
            if reason is None and not distal:
                reason = self._missing_reason(chain)
            if reason:
                self._skip(joint, reason)
                continue
            u0 = _unit((pts[mcp] - pts[meta])[:2])
            line = np.array([pts[n][:2] for n in (mcp, *distal)])
            centred = line - line.mean(0)
            direction = np.linalg.svd(centred)[2][0]
            if direction @ u0 < 0:
                direction = -direction
            phi = float(np.arctan2(u0[0] * direction[1] - u0[1] * direction[0], u0 @ direction))
            conf = self._quality((meta, mcp, *distal)) * (1.0 if len(distal) >= 2 else 0.7)
            self._set(joint, -phi, conf)
        self._thumb_abduction(pts)
        self._back_lengths(pts)

    def _back_lengths(self, pts: dict[str, np.ndarray]) -> None:
        """Fingertips and phalanx lengths of the long fingers seen from the back.

        From the back the dorsal markers lie over their joints, so marker spacing is bone
        length (for fingers held straight; flexed ones are foreshortened).
        """
        normal = self._to_right(self.cam.axis)
        for finger in hand_model.LONG_FINGERS:
            names = (f"{finger}_mcp", f"{finger}_pip", f"{finger}_dip", f"{finger}_nail")
            if any(n not in pts for n in names):
                continue
            mcp, pip, dip, nail = (pts[n] for n in names)
            tip = self._find_tip(finger, dip, nail, normal, self._marker_expected(names[-1]),
                                 TIP_FAN_NAIL)  # fmt: skip
            self._link_lengths(finger, [None, mcp, pip, dip, nail], tip)

    def _thumb_abduction(self, pts: dict[str, np.ndarray]) -> None:
        names = ("thumb_meta", "thumb_mcp", "index_meta", "index_mcp")
        reason = self._missing_reason(names)
        if reason:
            self._skip("thumb_tm_abd", reason)
            return
        thumb = (pts["thumb_mcp"] - pts["thumb_meta"])[:2]
        index = (pts["index_mcp"] - pts["index_meta"])[:2]
        measured = float(np.arctan2(thumb[1], thumb[0]) - np.arctan2(index[1], index[0]))
        flex = float(self.layout.prompt[hand_model.JOINT_INDEX["thumb_tm_flex"]])
        value, inside = tm_abd_from_observation(measured, flex)
        self.out.observations["thumb_tm_abd"] = [measured]
        factor = 0.9 if inside else OUTSIDE_TM_ABD_CONFIDENCE
        self._set("thumb_tm_abd", value, self._quality(names) * factor)


def _rest_arch(finger: str, prompt: np.ndarray) -> float:
    """The flexion angle (rad) from the middle metacarpal to ``finger``'s about its CMC axis
    with the palm flat (the finger's CMC at 0), for the prompt's other joints."""
    flat = np.asarray(prompt, float).copy()
    flat[hand_model.JOINT_INDEX[f"{finger}_cmc"]] = 0.0
    links_rot = hand_model.skeleton_pose(flat).links
    i, m = hand_model.FINGERS.index(finger), hand_model.FINGERS.index("middle")
    own, ref = links_rot[i, 0][:, 1], links_rot[m, 0][:, 1]
    axis = _unit(_cross(own, links_rot[i, 0][:, 2]))
    return flex_angle(ref, own, axis)


def tm_flex_from_observation(obs: list[float] | np.ndarray, tm_abd: float) -> float:
    """Thumb TM flexion (rad) from the thumb view's observation at TM abduction ``tm_abd``.

    ``obs``: the thumb metacarpal's measured unit direction (right frame), then optionally the
    index metacarpal's measured and predicted directions (the hand's turn in the grip, taken
    out): 3 or 9 numbers, :attr:`VisionResult.observations` ``["thumb_tm_flex"]``.
    """
    o = np.asarray(obs, float)
    pre, post = _thumb_tm_frames(tm_abd)

    def turn(d: np.ndarray) -> float:  # direction about the TM flexion axis (pre's x)
        v = pre.T @ d
        return float(np.arctan2(v[2], v[1]))

    w = post @ np.array([0.0, 1.0, 0.0])
    raw = turn(o[:3]) - float(np.arctan2(w[2], w[1]))
    if len(o) >= 9:
        raw -= turn(o[3:6]) - turn(o[6:9])
    return -raw


def tm_abd_from_observation(measured: float, tm_flex: float) -> tuple[float, bool]:
    """Thumb TM abduction (rad) from the back view's angle between the thumb and index
    metacarpals (``measured``, rad) at TM flexion ``tm_flex``; and whether ``measured`` lies
    inside what the hand model can show (else the value is clamped to the table's end)."""
    grid, predicted = _thumb_abd_table(round(float(tm_flex), 4))
    order = np.argsort(predicted)
    value = float(np.interp(measured, predicted[order], grid[order]))
    inside = bool(predicted.min() - 0.05 <= measured <= predicted.max() + 0.05)
    return value, inside


def _thumb_tm_frames(tm_abd: float) -> tuple[np.ndarray, np.ndarray]:
    """The fixed rotations before and after the TM flexion in the FK's thumb chain."""
    from handeyed.hand import _frame_along, _rot_y, _rot_z

    pre = _frame_along(hand_model.REST_DIRECTION["thumb"]) @ _rot_z(-tm_abd * 0.5)
    pre = pre @ _rot_y(hand_model.THUMB_ROLL)
    return pre, _rot_z(-tm_abd * 0.5)


_ABD_TABLE: dict[float, tuple[np.ndarray, np.ndarray]] = {}


def _thumb_abd_table(tm_flex: float) -> tuple[np.ndarray, np.ndarray]:
    """TM abduction grid (rad) and the back-view angle of the thumb metacarpal it gives,
    relative to the index metacarpal (rad), at TM flexion ``tm_flex``."""
    if tm_flex in _ABD_TABLE:
        return _ABD_TABLE[tm_flex]
    from handeyed.hand import _rot_x

    j = hand_model.JOINT_BY_NAME["thumb_tm_abd"]
    grid = np.linspace(j.lower - 0.3, j.upper + 0.3, 49)
    index_dir = np.asarray(hand_model.REST_DIRECTION["index"], float)
    ref = np.arctan2(index_dir[1], index_dir[0])
    pred = np.empty_like(grid)
    for i, a in enumerate(grid):
        pre, post = _thumb_tm_frames(float(a))
        u = pre @ _rot_x(-tm_flex) @ post @ np.array([0.0, 1.0, 0.0])
        pred[i] = np.arctan2(u[1], u[0]) - ref
    if len(_ABD_TABLE) > 256:
        _ABD_TABLE.clear()
    _ABD_TABLE[tm_flex] = (grid, pred)
    return grid, pred


def extract(image: np.ndarray, layout: ExpectedLayout, ident: Identification, *,
            outlines: bool = True) -> _Measured:  # fmt: skip
    """Measure every joint ``layout.view`` can measure (see the module docstring);
    ``outlines`` False leaves joints without markers unmeasured (no outline search)."""
    fx = FeatureExtractor(image, layout, ident, outlines=outlines)
    if layout.view in SIDE_VIEWS:
        fx.side()
    elif layout.view in ("thumb", "thumb_bent"):
        fx.thumb()
    elif layout.view == "back":
        fx.back()
    fx.wrist()
    return fx.out
