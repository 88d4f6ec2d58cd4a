"""Phalanx directions from parallel edges (paper §6.3): the labels where markers face away.

The paper: "two parallel line segments probably indicate a single segment, such as a bone in a
finger". A phalanx is a capsule; seen from the side its outline is two parallel lines, one
link radius either side of its axis, and their direction is the link's direction. Curled
fingers (MCP ≳ 50°, PIP ≳ 60°, fists) turn their dorsal markers away from every camera, but
their outlines stay in sight, so this is what measures them.

How one link is found (:func:`find_link`). The chain is followed from a known joint centre
(the MCP from its marker, then each measured link's far end): for the next link, candidate
directions on the finger's flexion plane (±:data:`SEARCH_DEG` about the previous link turned
by the prompted flexion) and lateral shifts (±:data:`SHIFT_PX`) each predict the two outline
lines in the image. The LoG edge map's line segments (:meth:`~handeyed.vision.edges.EdgeMap.
segments`) vote for a candidate when they run parallel to it (within :data:`PARALLEL_DEG`) on
one of its outline lines (within :data:`LINE_PX`) over the link's middle span; a candidate
needs segments on *both* sides. The best candidate's supporting segments give the two outline
directions (length-weighted), their mean the link's direction and their mid-line its axis,
which is back-projected onto the flexion plane.

Which outlines can be seen at all comes from the prompt (:func:`outline_visibility`): a side
line is hidden where another capsule lies in front of it. A link whose either side is mostly
hidden is not searched ("outline hidden"), so a far finger behind a near one is not measured
from the near one's edges.

Confidence of a link (0..1) = ``coverage × parallel × unique``: ``coverage`` the lesser side's
supported length over :data:`FULL_SUPPORT` of the visible span (capped at 1), ``parallel`` 1 −
(angle between the two sides)/(2 × :data:`PARALLEL_DEG`), ``unique`` 0.5 when a clearly
different direction (≥ 8° away) scores at least 85% as well, else 1. A joint angle from two
links takes the product of both links' confidences and the view factor (how squarely the
flexion plane faces the camera).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from handeyed.vision.camera import PinholeCamera
from handeyed.vision.layout import HandGeometry

#: Half-width of the direction search about the predicted link direction, degrees.
SEARCH_DEG = 30.0
#: Direction search step, degrees (coarse: the candidate only picks the edge pixels, the
#: fitted outline segments give the direction).
STEP_DEG = 2.5
#: Lateral shift search, pixels (either way) and its step: the joint centre's uncertainty.
SHIFT_PX = 6.0
SHIFT_STEP_PX = 2.0
#: The two fitted outlines may differ by up to twice this angle (degrees; confidence falls
#: linearly to 0 there).
PARALLEL_DEG = 5.0
#: The two outlines' distance may differ from the link's diameter by this fraction.
WIDTH_TOL = 0.2
#: Edge pixels within this distance (pixels) of a candidate outline line are fitted to it.
LINE_PX = 2.5
#: The refit keeps the edge pixels within this distance (pixels) of the first fitted line: a
#: neighbouring finger's edge inside the band does not drag the line off.
REFIT_PX = 1.2
#: A sample of a candidate line counts as on an edge within this distance (pixels).
ON_EDGE_PX = 1.5
#: The pixel offsets within ON_EDGE_PX (a 3×3 square for 1.5): the edges dilated by it are the
#: pixels near an edge.
_REACH = int(ON_EDGE_PX)
_NEIGHBOURS = (
    np.hypot(*np.mgrid[-_REACH : _REACH + 1, -_REACH : _REACH + 1]) <= ON_EDGE_PX
).astype(np.uint8)
#: Samples along each candidate line.
LINE_SAMPLES = 12
#: The middle part of a link whose outline is searched (fractions of its length from each end,
#: plus one radius: near a joint, neighbouring capsules merge).
SPAN = (0.1, 0.8)
#: Supported fraction of the visible span that counts as full coverage.
FULL_SUPPORT = 0.5
#: A side counts only when this fraction of its span is supported.
MIN_SUPPORT = 0.2
#: A joint angle from outlines below this confidence is not a label (measured on curled side
#: views: PIP outline labels under 0.15 were 11° RMS, against 2–3° for the prompt).
MIN_CONFIDENCE = 0.15
#: A link is searched only when both outline sides are at least this visible (prompt).
MIN_VISIBLE = 0.4
#: Coverage a candidate gives up per degree away from the predicted direction (ties go to the
#: prediction; a clearly better-covered pair still wins).
PRIOR_PER_DEG = 0.006
#: Edge thresholds for the outline edge map: lower than the fingertip search's, because one
#: glove part in front of another (same fabric) gives only a shading step.
OUTLINE_LOW = 1.2
OUTLINE_HIGH = 3.5


@dataclass(frozen=True, slots=True)
class LinkEdges:
    """A phalanx found between two parallel outline segments.

    ``start_uv``/``end_uv``: its mid-line over the searched span (pixels); ``direction_uv``
    unit 2-D; ``width_px`` the distance between the two outlines; ``parallel_deg`` the angle
    between them; ``support`` the lesser side's supported fraction; ``confidence`` 0..1 (see
    the module docstring).
    """

    start_uv: np.ndarray
    end_uv: np.ndarray
    direction_uv: np.ndarray
    width_px: float
    parallel_deg: float
    support: float
    confidence: float


@dataclass(frozen=True, slots=True, eq=False)
class OutlineMap:
    """The outline edge map of a region of the frame.

    ``edges`` (bool h×w) and ``near`` (bool h×w: within :data:`ON_EDGE_PX` of an edge pixel;
    for 1.5 px, one of its 8 neighbours or itself) cover the box whose top-left corner is ``origin``
    (x, y) in the frame; :attr:`points` (E×2) are the edge pixels in frame coordinates. ``framed``
    is ``near`` inside a border of one False pixel, flattened ((h+2)·(w+2)): a sample outside
    the box, clipped onto that border, is near no edge.
    """

    edges: np.ndarray
    near: np.ndarray
    origin: np.ndarray
    framed: np.ndarray

    @classmethod
    def empty(cls) -> OutlineMap:
        return cls(np.zeros((1, 1), bool), np.zeros((1, 1), bool), np.zeros(2), np.zeros(9, bool))

    @property
    def points(self) -> np.ndarray:
        """The edge pixels (E×2, frame coordinates), row by row. The link search takes a
        side's from its box (:func:`_edge_points_in`), so they are listed only when asked."""
        import cv2

        found = cv2.findNonZero(self.edges.view(np.uint8))
        return np.zeros((0, 2)) if found is None else found.reshape(-1, 2) + self.origin


def outline_map(image: np.ndarray, box: tuple[int, int, int, int]) -> OutlineMap:
    """The outline edge map (LoG, :data:`OUTLINE_LOW`/:data:`OUTLINE_HIGH`) inside ``box`` =
    (x0, y0, x1, y1) of ``image``, with the pixels near an edge (the edges dilated by the
    offsets within :data:`ON_EDGE_PX`: what a distance transform thresholded there gives, at
    a fraction of its cost)."""
    import cv2

    from handeyed.vision.edges import edge_map

    x0, y0, x1, y1 = box
    if x1 - x0 < 16 or y1 - y0 < 16:
        return OutlineMap.empty()
    edges = edge_map(image[y0:y1, x0:x1], low=OUTLINE_LOW, high=OUTLINE_HIGH).edges
    framed = cv2.copyMakeBorder(cv2.dilate(edges.view(np.uint8), _NEIGHBOURS), 1, 1, 1, 1,
                                cv2.BORDER_CONSTANT, value=0).view(bool)  # fmt: skip
    return OutlineMap(edges, framed[1:-1, 1:-1], np.array([float(x0), float(y0)]),
                      framed.ravel())  # fmt: skip


#: Where along a line its samples lie (fractions of its length).
_SAMPLES_T = np.linspace(0.0, 1.0, LINE_SAMPLES)


def _coverage(outline: OutlineMap, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Fraction of each line's samples (pixels: ``xs``, ``ys`` …×LINE_SAMPLES) that lie on the
    edge map (within :data:`ON_EDGE_PX` of an edge pixel)."""
    h, w = outline.near.shape
    col = np.round(xs - outline.origin[0]).astype(np.intp)
    row = np.round(ys - outline.origin[1]).astype(np.intp)
    at = (np.clip(row, -1, h) + 1) * (w + 2) + (np.clip(col, -1, w) + 1)
    return outline.framed[at].mean(axis=-1)


def _edge_points_in(outline: OutlineMap, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The edge pixels (frame coordinates, in ``outline.points``' order) with ``lo <= p <= hi``
    (both x and y): those of the edge map's rows and columns about the box, tested."""
    import cv2

    (x_lo, y_lo), (x_hi, y_hi) = lo.tolist(), hi.tolist()
    if not all(map(math.isfinite, (x_lo, y_lo, x_hi, y_hi))):
        return np.zeros((0, 2))
    h, w = outline.edges.shape
    ox, oy = outline.origin.tolist()
    # One pixel of slack either side: the test below is the exact one.
    c0, c1 = max(0, math.floor(x_lo - ox) - 1), min(w, math.ceil(x_hi - ox) + 2)
    r0, r1 = max(0, math.floor(y_lo - oy) - 1), min(h, math.ceil(y_hi - oy) + 2)
    found = None
    if c1 > c0 and r1 > r0:
        found = cv2.findNonZero(outline.edges[r0:r1, c0:c1].view(np.uint8))
    if found is None:
        return np.zeros((0, 2))
    pts = found.reshape(-1, 2) + (c0 + ox, r0 + oy)
    x, y = pts[:, 0], pts[:, 1]
    return pts[(x >= x_lo) & (x <= x_hi) & (y >= y_lo) & (y <= y_hi)]


def _fit_side(outline: OutlineMap, a: np.ndarray, u: np.ndarray, n: np.ndarray, offset: float,
              span: float) -> tuple[np.ndarray, float, int] | None:  # fmt: skip
    """The line segment fitted (total least squares) to the edge pixels along one outline:
    (unit direction along ``u``, offset across ``n`` from ``a`` at the span's middle, pixels
    used), or None with too few."""
    # Only the edge pixels in the segment's box (plus the band) are looked at.
    b = a + span * u + offset * n
    lo = np.minimum(a + offset * n, b) - LINE_PX - 1.0
    hi = np.maximum(a + offset * n, b) + LINE_PX + 1.0
    pts = _edge_points_in(outline, lo, hi)
    rel = pts - a
    across = rel @ n - offset
    along = rel @ u
    near = (np.abs(across) <= LINE_PX) & (along >= 0.0) & (along <= span)
    if near.sum() < max(4, 0.25 * span):
        return None
    p = pts[near]
    for _ in range(2):  # fit, then refit to the pixels within REFIT_PX of the first line
        c = p.mean(axis=0)
        q = p - c
        sxx, syy, sxy = float(q[:, 0] @ q[:, 0]), float(q[:, 1] @ q[:, 1]), float(q[:, 0] @ q[:, 1])
        theta = 0.5 * math.atan2(2.0 * sxy, sxx - syy)  # the scatter's major axis
        d = np.array([math.cos(theta), math.sin(theta)])
        d = d * (1.0 if d @ u >= 0 else -1.0)
        normal = np.array([-d[1], d[0]])
        tight = np.abs((p - c) @ normal) <= REFIT_PX
        if tight.sum() < 4 or tight.all():
            break
        p = p[tight]
    off = float((c - a) @ n + ((0.5 * span - (c - a) @ u) * (d @ n)) / max(d @ u, 1e-6))
    return d, off, int(near.sum())


def find_link(
    outline: OutlineMap,
    candidates_uv: np.ndarray,
    radius_px: np.ndarray,
) -> tuple[int, LinkEdges] | None:
    """The best candidate link and what its two outlines measured, or None.

    ``candidates_uv`` (C×2×2): each candidate's axis over the searched span (start, end
    pixels, before any lateral shift); ``radius_px`` (C): its link radius in pixels there.
    Every candidate is also tried shifted sideways by up to ±:data:`SHIFT_PX`; a candidate
    scores the lesser of its two outline lines' coverage by edges.
    """
    if not outline.edges.any() or len(candidates_uv) == 0:
        return None
    shifts = np.arange(-SHIFT_PX, SHIFT_PX + 1e-9, SHIFT_STEP_PX)
    a = candidates_uv[:, 0]
    d = candidates_uv[:, 1] - a
    span = np.hypot(d[:, 0], d[:, 1])
    if not (span > 4.0).any():
        return None
    u = d / np.maximum(span, 1e-9)[:, None]
    n = np.column_stack([-u[:, 1], u[:, 0]])
    off_l = shifts[None, :] + radius_px[:, None]  # C×S
    off_r = shifts[None, :] - radius_px[:, None]
    span_cs = np.broadcast_to(span[:, None], off_l.shape)
    # Both sides' lines (2×C×S starts) sampled along the candidate's direction (C×T), x and
    # y apart: numpy's loops over a last axis of 2 cost more than the arithmetic.
    off = np.stack([off_l, off_r])
    xs, ys = (a[:, i][:, None] + off * n[:, i][:, None] for i in (0, 1))
    along = span[:, None] * _SAMPLES_T[None, :]
    left, right = _coverage(outline, xs[..., None] + (along * u[:, 0, None])[:, None, :],
                            ys[..., None] + (along * u[:, 1, None])[:, None, :])  # fmt: skip
    # Candidates are ordered about the predicted direction (the middle one): far from it a
    # candidate must cover more edge to win (PRIOR_PER_DEG of coverage per degree).
    ang = np.arctan2(u[:, 1], u[:, 0])
    mid = ang[len(ang) // 2]
    off_deg = np.degrees(np.abs(np.angle(np.exp(1j * (ang - mid)))))
    score = np.where((span_cs > 4.0) & (left >= MIN_SUPPORT) & (right >= MIN_SUPPORT),
                     np.minimum(left, right) - PRIOR_PER_DEG * off_deg[:, None], 0.0)  # fmt: skip
    k, sh = np.unravel_index(int(np.argmax(score)), score.shape)
    best = float(score[k, sh])
    if best <= 0:
        return None
    # Uniqueness: a clearly different direction scoring nearly as well.
    dir_score = score.max(axis=1)
    diff = np.degrees(np.abs(np.angle(np.exp(1j * (ang - ang[k])))))
    rival = dir_score[diff >= 8.0]
    unique = 0.5 if len(rival) and rival.max() >= 0.85 * dir_score[k] else 1.0
    sides = [_fit_side(outline, a[k], u[k], n[k], float(off), float(span[k]))
             for off in (off_l[k, sh], off_r[k, sh])]  # fmt: skip
    side_l, side_r = sides
    if side_l is None or side_r is None:
        return None
    (dl, o_l, _), (dr, o_r, _) = side_l, side_r
    parallel = float(np.degrees(np.arccos(np.clip(dl @ dr, -1.0, 1.0))))
    if parallel > 2.0 * PARALLEL_DEG:
        return None
    direction = dl + dr
    direction /= np.linalg.norm(direction)
    middle = a[k] + 0.5 * span[k] * u[k] + 0.5 * (o_l + o_r) * n[k]
    start = middle - 0.5 * span[k] * direction
    end = middle + 0.5 * span[k] * direction
    width = o_l - o_r
    width_err = abs(width - 2.0 * float(radius_px[k])) / (2.0 * float(radius_px[k]))
    turn = float(np.degrees(np.arccos(np.clip(direction @ u[k], -1.0, 1.0))))
    if width_err > WIDTH_TOL or turn > 2.0 * STEP_DEG + PARALLEL_DEG:
        return None
    coverage = min(1.0, best / FULL_SUPPORT)
    par = max(0.0, 1.0 - parallel / (2.0 * PARALLEL_DEG))
    fits = 1.0 - width_err / WIDTH_TOL
    return int(k), LinkEdges(start, end, direction, width, parallel, best,
                             coverage * par * unique * fits)  # fmt: skip


@functools.lru_cache(maxsize=64)
def outline_visibility(geometry: HandGeometry, camera: PinholeCamera) -> dict[str, float]:
    """Per capsule part (``"index_1"`` …): the lesser visible fraction of its two outline
    lines in ``camera``, for the posed ``geometry`` (the prompt).

    Samples along the middle span of each side, just outside the outline, are hidden where
    another capsule's image covers them and its front surface is nearer there (a capsule taken
    as a cylinder about its projected axis: a 2-D test, vectorised over every sample and
    capsule). A farther capsule behind the outline does not hide it: the depth step still
    shows as an edge.
    """
    parts = [i for i, p in enumerate(geometry.cap_part) if p not in ("cuff", "carpus")]
    ts = np.linspace(SPAN[0], SPAN[1], 7)
    pa, pb, r = geometry.cap_a, geometry.cap_b, geometry.cap_r
    ro = camera.centre
    # Sample points: part i, side ±, t → 3-D just outside the outline.
    mid = pa[parts][:, None, :] + ts[None, :, None] * (pb - pa)[parts][:, None, :]  # P×T×3
    axis = (pb - pa)[parts][:, None, :]
    side = np.cross(mid - ro, axis)
    side /= np.maximum(np.linalg.norm(side, axis=-1, keepdims=True), 1e-9)
    rr = r[parts][:, None, None]
    samples = np.concatenate([mid + 1.08 * rr * side, mid - 1.08 * rr * side], axis=1)  # P×2T×3
    s_uv, s_z = camera.project(samples.reshape(-1, 3))
    # Capsules in the image: axis end points, depths and pixel radii.
    a_uv, a_z = camera.project(pa)
    b_uv, b_z = camera.project(pb)
    ab = b_uv - a_uv
    ab2 = np.maximum((ab * ab).sum(axis=1), 1e-9)
    rel = s_uv[:, None, :] - a_uv[None, :, :]  # Q×K×2
    t = np.clip((rel * ab[None]).sum(axis=2) / ab2[None], 0.0, 1.0)
    dist = np.linalg.norm(rel - t[..., None] * ab[None], axis=2)
    depth = a_z[None] + t * (b_z - a_z)[None]
    # Where the sample's ray meets the capsule's front surface (a cylinder across the ray).
    across_mm = dist * depth / camera.fx
    inside = across_mm < r[None, :]
    front = depth - np.sqrt(np.where(inside, r[None, :] ** 2 - across_mm**2, 0.0))
    covers = inside & (front < s_z[:, None] - 1.0)
    # A capsule does not hide its own outline, nor do the links either side of it in the same
    # finger (they overlap it only at the joint, which the searched span starts past).
    owner = np.repeat(np.array(parts), 2 * len(ts))
    names = geometry.cap_part
    for q_rows, i in zip(np.split(np.arange(len(owner)), len(parts)), parts, strict=True):
        finger, _, k = names[i].rpartition("_")
        for j in (i, *(names.index(f"{finger}_{int(k) + d}") for d in (-1, 1)
                       if f"{finger}_{int(k) + d}" in names)):  # fmt: skip
            covers[q_rows, j] = False
    hidden = covers.any(axis=1).reshape(len(parts), 2, len(ts))
    frac = 1.0 - hidden.mean(axis=2)  # P×2
    return {geometry.cap_part[i]: float(frac[k].min()) for k, i in enumerate(parts)}


@dataclass(frozen=True, slots=True)
class ChainLink:
    """A link direction measured from edges: ``direction`` (unit, right-hand frame, on the
    flexion plane), ``start``/``end`` its joint centres (mm), ``confidence`` 0..1."""

    direction: np.ndarray
    start: np.ndarray
    end: np.ndarray
    confidence: float


def in_plane(u_prev: np.ndarray, axis: np.ndarray, flex: np.ndarray) -> np.ndarray:
    """Unit directions (K×3) flexed by ``flex`` (K, radians, toward the palm) from ``u_prev``
    about ``axis`` (the inverse of :func:`handeyed.vision.features.flex_angle`)."""
    e1 = u_prev - (u_prev @ axis) * axis
    e1 = e1 / np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    return np.cos(flex)[:, None] * e1[None, :] - np.sin(flex)[:, None] * e2[None, :]


def follow_link(
    outline: OutlineMap,
    start: np.ndarray,
    u_prev: np.ndarray,
    flex_prompt: float,
    length_mm: float,
    radius_mm: float,
    axis: np.ndarray,
    project: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    on_plane: Callable[[np.ndarray], np.ndarray],
    fx: float,
) -> ChainLink | None:
    """Measure the link that starts at joint centre ``start`` (right frame, mm).

    Candidates flex from the previous link's direction ``u_prev`` by ``flex_prompt`` ±
    :data:`SEARCH_DEG` about ``axis``. ``project`` maps right-frame points to (pixels, depths),
    ``on_plane`` pixels back onto the flexion plane; ``fx`` is the focal length (pixels).
    """
    flex = flex_prompt + np.radians(np.arange(-SEARCH_DEG, SEARCH_DEG + 1e-9, STEP_DEG))
    dirs = in_plane(u_prev, axis, flex)
    lo = SPAN[0] * length_mm + 0.5 * radius_mm
    hi = SPAN[1] * length_mm
    if hi - lo < 2.0:
        return None
    p_lo = start[None, :] + lo * dirs
    p_hi = start[None, :] + hi * dirs
    uv, z = project(np.vstack([p_lo, p_hi]))
    k = len(dirs)
    cand = np.stack([uv[:k], uv[k:]], axis=1)
    radius_px = fx * radius_mm / (0.5 * (z[:k] + z[k:]))
    found = find_link(outline, cand, radius_px)
    if found is None:
        return None
    _, link = found
    pts = on_plane(np.vstack([link.start_uv, link.end_uv]))
    direction = pts[1] - pts[0]
    direction = direction - (direction @ axis) * axis
    norm = float(np.linalg.norm(direction))
    if not np.isfinite(norm) or norm < 1e-6:
        return None
    direction /= norm
    # The link's axis passes the measured mid-line: the joint centre moves onto it.
    rel = start - pts[0]
    start_on = pts[0] + (rel @ direction) * direction
    return ChainLink(direction, start_on, start_on + length_mm * direction, link.confidence)
