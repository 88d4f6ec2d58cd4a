"""The printable marker sheet (``handeyed markers``): the discs to cut out, and where they go.

Page 1 holds the title, the hand length the sheet is drawn for, a 50 mm scale bar (the user's
check that the printer did not scale the page) and the marker discs grouped by colour: one per
marker of :data:`~handeyed.vision.layout.MARKERS` plus spares, each at the true diameter
``2 * MARKER_RADIUS * hand_length`` and filled with the colour the pipeline's filter expects.
Page 2 is the placement diagram: the flat hand of :func:`~handeyed.vision.layout.hand_geometry`
projected orthographically onto the back-of-hand plane at true scale, every marker drawn at its
``marker_pos`` and labelled with its name, and a legend of what each colour marks.

One layout step (:func:`sheet_pages`) turns all that into a list of drawing items per page
(circles, closed Bézier paths, lines, Helvetica text; millimetres, origin at the page's top
left, ``y`` down); :func:`sheet_svg` and :func:`sheet_pdf` only translate those items, so the two
formats cannot disagree. The PDF is written by hand (no dependency): A4 pages, uncompressed
content streams, the standard Helvetica font, circles as four Bézier arcs.

Seen from the back with the fingers up, a real right hand has its thumb on the *left*; the hand
frame's ``+x`` points to the thumb (:mod:`handeyed.hand`), so the diagram's page ``x`` runs
along ``-x``. A left hand, mirrored in ``x`` by ``hand_geometry``, then comes out as the mirror
image with its thumb on the right, as the user sees it.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, replace
from types import MappingProxyType
from xml.sax.saxutils import escape, quoteattr

import numpy as np

from handeyed import hand as hand_model
from handeyed.vision import layout

RGB = tuple[int, int, int]
Point = tuple[float, float]

PAGE_W_MM, PAGE_H_MM = 210.0, 297.0  # A4
#: Nothing is drawn closer than this to the page edge (printers cannot print to the edge).
MARGIN_MM = 10.0
#: The hand lengths the sheet is drawn for: the labels are laid out for, and the diagram fits
#: one A4 page over, this range (wrist crease to the tip of the middle finger).
HAND_LENGTH_RANGE_MM = (120.0, 260.0)
PT_PER_MM = 72.0 / 25.4
SCALE_BAR_MM = 50.0
#: The cut guide ring sits this far outside the disc: cutting on it keeps the whole coloured
#: disc (a thin white rim is no colour to the filter), cutting on the colour's edge would not.
RING_GAP_MM = 0.5
#: Spares per colour: this fraction of the colour's markers, at least MIN_SPARES (stickers get
#: lost, and a crooked one is easier to replace than to peel off and re-stick).
SPARE_FRACTION = 0.25
MIN_SPARES = 2
#: What each colour marks, in the order a finger's markers run (wrist → tip).
COLOUR_ROLES: Mapping[str, str] = MappingProxyType(
    {
        "yellow": "metacarpal (60% along the bone) and nail",
        "red": "MCP knuckle",
        "green": "PIP knuckle (thumb: IP)",
        "blue": "DIP knuckle (thumb: metacarpal)",
    }
)

BLACK: RGB = (0, 0, 0)
GREY: RGB = (110, 110, 110)
PALE: RGB = (236, 236, 236)
LABEL_MM = 2.1  # label font size, ≈ 6 pt: readable, and small enough to sit between markers
#: Helvetica's cap height and descender (em), for text boxes: labels must not cover markers.
ASCENT, DESCENT = 0.72, 0.21
#: Helvetica advance widths (1/1000 em) of ASCII 32..126, from the standard font's AFM.
_HELVETICA = (
    278, 278, 355, 556, 556, 889, 667, 222, 333, 333, 389, 584, 278, 333, 278, 278,
    556, 556, 556, 556, 556, 556, 556, 556, 556, 556, 278, 278, 584, 584, 584, 556,
    1015, 667, 667, 722, 722, 667, 611, 778, 722, 278, 500, 667, 556, 833, 722, 778,
    667, 778, 722, 667, 611, 722, 667, 944, 667, 667, 611, 278, 278, 278, 469, 556,
    222, 556, 556, 500, 556, 556, 278, 556, 556, 222, 222, 500, 222, 833, 556, 556,
    556, 556, 333, 500, 278, 556, 500, 722, 500, 500, 500, 334, 260, 334, 584,
)  # fmt: skip
#: Bézier control distance (fraction of the radius) of a quarter circle.
_KAPPA = 4.0 * (math.sqrt(2.0) - 1.0) / 3.0


# --- drawing items ------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Circle:
    """A circle, mm. ``kind``: ``disc`` (to cut out), ``cut`` (its guide ring), ``marker`` (on
    the diagram), ``swatch`` (legend); ``tag``: the disc's colour or the marker's name."""

    cx: float
    cy: float
    r: float
    fill: RGB | None = None
    stroke: RGB | None = None
    stroke_mm: float = 0.0
    kind: str = ""
    tag: str = ""


@dataclass(frozen=True, slots=True)
class Path:
    """A closed outline from ``start``: each segment is one point (a line to it) or three (a
    cubic Bézier: two control points and the end), mm."""

    start: Point
    segments: tuple[tuple[Point, ...], ...]
    fill: RGB | None = None
    stroke: RGB | None = None
    stroke_mm: float = 0.0
    kind: str = ""
    tag: str = ""


@dataclass(frozen=True, slots=True)
class Line:
    """A straight stroke, mm (the scale bar and its ticks)."""

    x1: float
    y1: float
    x2: float
    y2: float
    stroke: RGB = BLACK
    stroke_mm: float = 0.2
    kind: str = ""


@dataclass(frozen=True, slots=True)
class Text:
    """One line of Helvetica: baseline at ``y``, ``anchor`` start/middle/end at ``x`` (mm)."""

    x: float
    y: float
    text: str
    size_mm: float
    anchor: str = "start"
    kind: str = ""
    tag: str = ""


Item = Circle | Path | Line | Text


@dataclass(frozen=True, slots=True)
class Box:
    """An axis-aligned rectangle, mm."""

    x0: float
    y0: float
    x1: float
    y1: float

    def overlaps(self, other: Box, pad: float = 0.0) -> bool:
        return not (
            self.x1 + pad <= other.x0
            or other.x1 + pad <= self.x0
            or self.y1 + pad <= other.y0
            or other.y1 + pad <= self.y0
        )

    def hits_circle(self, cx: float, cy: float, r: float) -> bool:
        nx, ny = min(max(cx, self.x0), self.x1), min(max(cy, self.y0), self.y1)
        return math.hypot(cx - nx, cy - ny) < r

    def inside(self, other: Box) -> bool:
        return (
            other.x0 <= self.x0
            and self.x1 <= other.x1
            and other.y0 <= self.y0
            and self.y1 <= other.y1
        )


#: Where a page may be drawn on.
PRINTABLE = Box(MARGIN_MM, MARGIN_MM, PAGE_W_MM - MARGIN_MM, PAGE_H_MM - MARGIN_MM)
#: Shapes are laid out this far inside PRINTABLE, so that their strokes stay on it too.
INSET_MM = 0.5


def text_width_mm(text: str, size_mm: float) -> float:
    """Advance width of ``text`` in Helvetica at ``size_mm``. ``ValueError`` for anything but
    printable ASCII: that is all the widths, and the PDF font's standard encoding, cover."""
    if not all(32 <= ord(c) <= 126 for c in text):
        raise ValueError(f"not printable ASCII: {text!r}")
    return sum(_HELVETICA[ord(c) - 32] for c in text) * size_mm / 1000.0


def _text_x0(t: Text) -> float:
    """The left end of ``t`` (what a PDF's ``Td`` needs; SVG has ``text-anchor``)."""
    shift = {"start": 0.0, "middle": 0.5, "end": 1.0}[t.anchor]
    return t.x - shift * text_width_mm(t.text, t.size_mm)


def _path_extreme_points(path: Path) -> list[np.ndarray]:
    """The points of ``path`` where ``x`` or ``y`` can peak: the segment ends, and each cubic's
    interior extremes (roots of its derivative). The control points themselves stick out
    beyond a diagonal arc, and would push the hand past the margins on paper it fits."""
    out, p0 = [np.array(path.start)], np.array(path.start)
    for seg in path.segments:
        if len(seg) == 3:
            p1, p2, p3 = (np.array(p) for p in seg)
            d0, d1, d2 = p1 - p0, p2 - p1, p3 - p2  # B'(t) / 3 = d0 (1-t)² + 2 d1 (1-t) t + d2 t²
            for k in range(2):
                for t in np.roots([d0[k] - 2 * d1[k] + d2[k], 2 * (d1[k] - d0[k]), d0[k]]):
                    if np.isreal(t) and 0.0 < t.real < 1.0:
                        u = t.real
                        out.append((1 - u) ** 3 * p0 + 3 * (1 - u) ** 2 * u * p1
                                   + 3 * (1 - u) * u**2 * p2 + u**3 * p3)  # fmt: skip
        p0 = np.array(seg[-1])
        out.append(p0)
    return out


def item_bounds(item: Item) -> Box:
    """The area ``item`` inks, mm (conservatively for strokes: their full width all round)."""
    if isinstance(item, Circle):
        r = item.r + item.stroke_mm / 2.0
        return Box(item.cx - r, item.cy - r, item.cx + r, item.cy + r)
    if isinstance(item, Path):
        pts = np.array(_path_extreme_points(item))
        (x0, y0), (x1, y1), w = pts.min(0), pts.max(0), item.stroke_mm / 2.0
        return Box(float(x0) - w, float(y0) - w, float(x1) + w, float(y1) + w)
    if isinstance(item, Line):
        w = item.stroke_mm / 2.0
        return Box(
            min(item.x1, item.x2) - w,
            min(item.y1, item.y2) - w,
            max(item.x1, item.x2) + w,
            max(item.y1, item.y2) + w,
        )
    x0 = _text_x0(item)
    return Box(
        x0,
        item.y - ASCENT * item.size_mm,
        x0 + text_width_mm(item.text, item.size_mm),
        item.y + DESCENT * item.size_mm,
    )


# --- geometry ---------------------------------------------------------------------------------


def _quarter(c: np.ndarray, u: np.ndarray, v: np.ndarray, r: float) -> tuple[Point, ...]:
    """The cubic Bézier of the quarter circle about ``c`` from ``c + r u`` to ``c + r v``."""
    p0, p3 = c + r * u, c + r * v
    return _pt2(p0 + _KAPPA * r * v), _pt2(p3 + _KAPPA * r * u), _pt2(p3)


def _pt2(p: np.ndarray) -> Point:
    return float(p[0]), float(p[1])


def circle_segments(cx: float, cy: float, r: float) -> tuple[Point, tuple[tuple[Point, ...], ...]]:
    """A circle as a start point and four quarter-circle Béziers (PDF has no circle)."""
    c = np.array([cx, cy])
    axes = [np.array(a, float) for a in ((1, 0), (0, 1), (-1, 0), (0, -1), (1, 0))]
    return _pt2(c + r * axes[0]), tuple(_quarter(c, axes[k], axes[k + 1], r) for k in range(4))


def capsule_path(a: np.ndarray, b: np.ndarray, r: float) -> Path:
    """The outline of a capsule ``a``→``b`` of radius ``r`` seen along its cross axis: a
    stadium (two sides, two half circles), which is exactly what an orthographic view of a
    sphere-swept segment shows."""
    d = b - a
    length = float(np.hypot(*d))
    u = d / length if length > 1e-9 else np.array([0.0, 1.0])
    n = np.array([-u[1], u[0]])
    segments = (
        (_pt2(b + r * n),),
        _quarter(b, n, u, r),
        _quarter(b, u, -n, r),
        (_pt2(a - r * n),),
        _quarter(a, -n, -u, r),
        _quarter(a, -u, n, r),
    )
    return Path(_pt2(a + r * n), segments)


# --- page 1: the discs --------------------------------------------------------------------------


def disc_diameter_mm(hand_length_mm: float) -> float:
    """The marker disc's diameter for a hand of ``hand_length_mm``: the size the renderer and
    the blob-size thresholds assume."""
    return 2.0 * layout.MARKER_RADIUS * hand_length_mm


def disc_counts() -> dict[str, tuple[int, int]]:
    """Colour → (markers of that colour on one hand, spares), in :data:`COLOUR_ROLES` order."""
    needed = Counter(layout.MARKERS.values())
    return {
        c: (needed[c], max(MIN_SPARES, math.ceil(SPARE_FRACTION * needed[c]))) for c in COLOUR_ROLES
    }


def sticker_rgb(colour: str) -> RGB:
    """The printed fill of a marker ``colour``: :data:`layout.COLOURS` is BGR (OpenCV's order)."""
    b, g, r = layout.COLOURS[colour]
    return r, g, b


def _check_hand(hand_length_mm: float, hand: str) -> None:
    lo, hi = HAND_LENGTH_RANGE_MM
    if not lo <= hand_length_mm <= hi:
        raise ValueError(f"hand length {hand_length_mm:g} mm is outside {lo:g}..{hi:g} mm")
    if hand not in ("right", "left"):
        raise ValueError(f"hand must be 'right' or 'left', got {hand!r}")


def _scale_bar(x: float, y: float) -> list[Item]:
    """A 50 mm bar with 10 mm ticks, its left end at (``x``, ``y``)."""
    items: list[Item] = [Line(x, y, x + SCALE_BAR_MM, y, stroke_mm=0.4, kind="scale")]
    for k in range(6):
        tick = 2.5 if k in (0, 5) else 1.5
        items.append(Line(x + 10.0 * k, y - tick, x + 10.0 * k, y, stroke_mm=0.2, kind="tick"))
    items.append(Text(x + SCALE_BAR_MM + 2.0, y + 1.0, "50 mm", 3.0))
    return items


def _disc_rows(x: float, y: float, colour: str, count: int, r: float) -> tuple[list[Item], float]:
    """``count`` discs of ``colour`` with their cut rings in rows from (``x``, ``y``), their
    top left; also the ``y`` below the last row."""
    ring = r + RING_GAP_MM
    pitch = 2.0 * ring + 3.0
    per_row = int((PRINTABLE.x1 - INSET_MM - x + 3.0) // pitch)
    items: list[Item] = []
    for k in range(count):
        row, col = divmod(k, per_row)
        cx, cy = x + ring + col * pitch, y + ring + row * pitch
        items.append(Circle(cx, cy, ring, stroke=GREY, stroke_mm=0.12, kind="cut", tag=colour))
        items.append(Circle(cx, cy, r, fill=sticker_rgb(colour), kind="disc", tag=colour))
    rows = -(-count // per_row)
    return items, y + rows * pitch


def _disc_page(hand_length_mm: float, hand: str) -> list[Item]:
    r = layout.MARKER_RADIUS * hand_length_mm
    counts = disc_counts()
    total = sum(n + s for n, s in counts.values())
    x = PRINTABLE.x0 + INSET_MM
    items: list[Item] = [
        Text(x, 17.0, "handeyed marker sheet", 7.0, kind="title"),
        Text(
            x,
            25.0,
            f"For a {hand} hand {hand_length_mm:.0f} mm long (wrist crease to the tip "
            "of the middle finger).",
            3.2,
        ),
        Text(
            x,
            30.0,
            f"{total} discs of {2 * r:.1f} mm diameter: one for each of the "
            f"{len(layout.MARKERS)} markers of one hand, plus spares.",
            3.2,
        ),
        Text(
            x,
            35.0,
            "Print at 100 % (actual size), no fit-to-page: the bar below must "
            "measure exactly 50 mm.",
            3.2,
        ),
        *_scale_bar(x, 42.0),
    ]
    y = 52.0
    for colour, (needed, spares) in counts.items():
        y += 4.5
        heading = f"{colour}: {COLOUR_ROLES[colour]}  ({needed} needed + {spares} spare)"
        items.append(Text(x, y, heading, 3.4, kind="heading", tag=colour))
        discs, y = _disc_rows(x, y + 2.0, colour, needed + spares, r)
        items.extend(discs)
    steps = (
        "1. Print on matte sticker paper, or matte paper and double-sided tape: glossy highlights",
        "    look white to the camera and break the colour detection.",
        "2. Cut along the thin grey rings (scissors or a craft punch of the disc's size).",
        "3. Glove on, hand flat: stick each disc where page 2 shows, centred on the finger's "
        "midline.",
        "4. Check under your lights: handeyed camera check --source 0 --view back -o check.png",
        "Full guide: docs/markers.md in the handeyed sources.",
    )
    y += 6.0
    for line in steps:
        items.append(Text(x, y, line, 3.0, kind="step"))
        y += 4.6
    return items


# --- page 2: the placement diagram --------------------------------------------------------------


def _flat_geometry(hand_length_mm: float, hand: str) -> layout.HandGeometry:
    return layout.hand_geometry(
        np.zeros(len(hand_model.JOINT_NAMES)), hand_length=hand_length_mm, side=hand
    )


def _diagram_origin(geo: layout.HandGeometry, keep: list[int]) -> tuple[float, float]:
    """(page x, page y) of the hand frame's origin that places the capsules ``keep``
    centred across the printable width and standing on its bottom edge: page x = x0 - x (the
    back view, see the module docstring), page y = y0 - y (fingers up)."""
    a, b, r = geo.cap_a[keep, :2], geo.cap_b[keep, :2], geo.cap_r[keep, None]
    lo = np.minimum(a - r, b - r).min(0)
    hi = np.maximum(a + r, b + r).max(0)
    x0 = (PRINTABLE.x0 + PRINTABLE.x1) / 2.0 + (lo[0] + hi[0]) / 2.0
    y0 = PRINTABLE.y1 - INSET_MM + lo[1]
    return float(x0), float(y0)


def _hand_outline(
    geo: layout.HandGeometry, to_page: Callable[[np.ndarray], np.ndarray], keep: list[int]
) -> list[Item]:
    """The hand's silhouette: every capsule stroked, then every capsule filled over the
    strokes, so only the outer half of the strokes, the union's outline, stays visible."""
    paths = [
        capsule_path(to_page(geo.cap_a[i, :2]), to_page(geo.cap_b[i, :2]), float(geo.cap_r[i]))
        for i in keep
    ]
    return [
        *(
            replace(p, stroke=GREY, stroke_mm=0.6, kind="outline", tag=geo.cap_part[i])
            for p, i in zip(paths, keep, strict=True)
        ),
        *(
            replace(p, fill=PALE, kind="fill", tag=geo.cap_part[i])
            for p, i in zip(paths, keep, strict=True)
        ),
    ]


def _label_candidates(cx: float, cy: float, r: float, name: str, ulnar: float) -> Iterator[Text]:
    """Places for a marker's label, best first: just below (toward the wrist, where a finger
    has the most room), above, on the little-finger side, on the thumb side. ``ulnar``: +1
    when the little finger is on the page's right, so a left hand gets the mirror image of a
    right hand's choices."""
    s, gap = LABEL_MM, 0.6
    yield Text(cx, cy + r + gap + ASCENT * s, name, s, anchor="middle", kind="label", tag=name)
    yield Text(cx, cy - r - gap - DESCENT * s, name, s, anchor="middle", kind="label", tag=name)
    mid = (ASCENT - DESCENT) / 2.0 * s  # baseline below the text's centre line
    for dx in (ulnar, -ulnar):
        anchor = "start" if dx > 0 else "end"
        yield Text(cx + dx * (r + gap), cy + mid, name, s, anchor=anchor, kind="label", tag=name)


def _place_labels(
    markers: Sequence[tuple[str, float, float]], r: float, fixed: Sequence[Box], ulnar: float
) -> list[Item]:
    """A label for every marker, greedily at the first candidate place that stays on the
    printable area and clear of every marker disc, of the labels already placed and of the
    ``fixed`` boxes. ``ValueError`` if a marker has no such place (the tests check that
    every hand length in :data:`HAND_LENGTH_RANGE_MM` has one)."""
    taken = list(fixed)
    labels: list[Item] = []
    for name, cx, cy in markers:
        for text in _label_candidates(cx, cy, r, name, ulnar):
            box = item_bounds(text)
            if _free(box, markers, r, taken):
                taken.append(box)
                labels.append(text)
                break
        else:
            raise ValueError(f"no room for the label of {name}")
    return labels


def _free(
    box: Box, markers: Sequence[tuple[str, float, float]], r: float, taken: list[Box]
) -> bool:
    """``box`` is on the printable area, off every marker disc and off everything ``taken``."""
    return (
        box.inside(PRINTABLE)
        and not any(box.hits_circle(x, y, r + 0.4) for _, x, y in markers)
        and not any(box.overlaps(t, 0.4) for t in taken)
    )


def _placement_header(hand_length_mm: float, hand: str, side: float) -> list[Item]:
    """Title (top) and colour legend (bottom), both in the corners on the thumb's side, which
    the splayed-out thumb leaves free; ``side`` is -1 when the thumb is on the page's left."""
    x = PRINTABLE.x0 if side < 0 else PRINTABLE.x1
    anchor = "start" if side < 0 else "end"
    items: list[Item] = [
        Text(x, 16.0, "Where each marker goes", 6.0, anchor, "title"),
        Text(x, 22.0, f"{hand} hand, seen from the back, fingers up", 3.2, anchor),
        Text(x, 26.5, f"true size for a {hand_length_mm:.0f} mm hand", 3.2, anchor),
    ]
    rows = [*COLOUR_ROLES.items(), ("", "markers at true size; labels: finger_joint")]
    y = PRINTABLE.y1 - 5.0 * (len(rows) - 1) - 1.0
    for colour, role in rows:
        if colour:
            items.append(
                Circle(
                    x - 2.0 * side,
                    y - 1.0,
                    1.8,
                    fill=sticker_rgb(colour),
                    stroke=GREY,
                    stroke_mm=0.12,
                    kind="swatch",
                    tag=colour,
                )
            )
        text = f"{colour}: {role}" if colour else role
        items.append(Text(x - 5.5 * side, y, text, 2.8, anchor, "legend", colour))
        y += 5.0
    return items


def _placement_page(hand_length_mm: float, hand: str) -> list[Item]:
    """The flat hand from the back at true scale, its markers and their labels. The glove's
    cuff is left out: it carries no marker, and drawing it would push a large hand off A4."""
    geo = _flat_geometry(hand_length_mm, hand)
    keep = [i for i, part in enumerate(geo.cap_part) if part != "cuff"]
    x0, y0 = _diagram_origin(geo, keep)

    def to_page(p: np.ndarray) -> np.ndarray:
        return np.array([x0 - p[0], y0 - p[1]])

    side = -1.0 if hand == "right" else 1.0  # page direction of the thumb
    header = _placement_header(hand_length_mm, hand, side)
    r = layout.MARKER_RADIUS * hand_length_mm
    markers = [
        (n, *_pt2(to_page(p))) for n, p in zip(layout.MARKER_NAMES, geo.marker_pos, strict=True)
    ]
    discs: list[Item] = [
        Circle(
            x,
            y,
            r,
            fill=sticker_rgb(layout.MARKERS[n]),
            stroke=(60, 60, 60),
            stroke_mm=0.12,
            kind="marker",
            tag=n,
        )
        for n, x, y in markers
    ]
    labels = _place_labels(markers, r, [item_bounds(i) for i in header], -side)
    return [*header, *_hand_outline(geo, to_page, keep), *discs, *labels]


@dataclass(frozen=True, slots=True)
class Page:
    """One A4 page's items, drawn in order (later items on top)."""

    items: tuple[Item, ...]


def sheet_pages(hand_length_mm: float = 185.0, hand: str = "right") -> tuple[Page, Page]:
    """The two pages of the sheet for a ``hand`` (right/left) ``hand_length_mm`` long.

    ``ValueError`` outside :data:`HAND_LENGTH_RANGE_MM`, or for another ``hand``.
    """
    _check_hand(hand_length_mm, hand)
    return (
        Page(tuple(_disc_page(hand_length_mm, hand))),
        Page(tuple(_placement_page(hand_length_mm, hand))),
    )


# --- SVG ----------------------------------------------------------------------------------------


def _num(v: float) -> str:
    text = f"{v:.3f}".rstrip("0").rstrip(".")
    return "0" if text == "-0" else text


def _hex(c: RGB | None) -> str:
    return "none" if c is None else "#{:02x}{:02x}{:02x}".format(*c)


def _svg_style(fill: RGB | None, stroke: RGB | None, stroke_mm: float) -> str:
    style = f'fill="{_hex(fill)}" stroke="{_hex(stroke)}"'
    return style + (f' stroke-width="{_num(stroke_mm)}"' if stroke else "")


#: The attribute an item's ``tag`` becomes, by its kind.
_TAG_ATTR = {
    "marker": "data-marker",
    "label": "data-marker",
    "outline": "data-part",
    "fill": "data-part",
}


def _svg_tags(kind: str, tag: str) -> str:
    """`` class=…`` and the colour, marker or capsule the item is (each with its leading space),
    so a test, or a person editing the drawing, can find the items."""
    attrs = [f' class="{kind}"'] if kind else []
    if tag:
        attrs.append(f" {_TAG_ATTR.get(kind, 'data-colour')}={quoteattr(tag)}")
    return "".join(attrs)


def _svg_item(item: Item) -> str:
    if isinstance(item, Circle):
        return (
            f'<circle cx="{_num(item.cx)}" cy="{_num(item.cy)}" r="{_num(item.r)}" '
            f"{_svg_style(item.fill, item.stroke, item.stroke_mm)}"
            f"{_svg_tags(item.kind, item.tag)}/>"
        )
    if isinstance(item, Path):
        d = [f"M{_num(item.start[0])} {_num(item.start[1])}"]
        for seg in item.segments:
            d.append(
                ("L" if len(seg) == 1 else "C") + " ".join(f"{_num(x)} {_num(y)}" for x, y in seg)
            )
        return (
            f'<path d="{" ".join(d)}Z" {_svg_style(item.fill, item.stroke, item.stroke_mm)}'
            f"{_svg_tags(item.kind, item.tag)}/>"
        )
    if isinstance(item, Line):
        return (
            f'<line x1="{_num(item.x1)}" y1="{_num(item.y1)}" x2="{_num(item.x2)}" '
            f'y2="{_num(item.y2)}" stroke="{_hex(item.stroke)}" '
            f'stroke-width="{_num(item.stroke_mm)}"{_svg_tags(item.kind, "")}/>'
        )
    return (
        f'<text x="{_num(item.x)}" y="{_num(item.y)}" font-size="{_num(item.size_mm)}" '
        f'text-anchor="{item.anchor}"{_svg_tags(item.kind, item.tag)}>'
        f"{escape(item.text)}</text>"
    )


def sheet_svg(hand_length_mm: float = 185.0, hand: str = "right") -> str:
    """The sheet as one SVG drawing at true scale (1 user unit = 1 mm): the A4 pages stacked
    top to bottom, each a ``<g class="page">`` shifted down by its page's height."""
    pages = sheet_pages(hand_length_mm, hand)
    height = PAGE_H_MM * len(pages)
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{_num(PAGE_W_MM)}mm" '
        f'height="{_num(height)}mm" viewBox="0 0 {_num(PAGE_W_MM)} {_num(height)}" '
        'font-family="Helvetica, Arial, sans-serif">',
        f"<title>handeyed marker sheet, {hand} hand, {hand_length_mm:g} mm</title>",
        f'<rect width="{_num(PAGE_W_MM)}" height="{_num(height)}" fill="#ffffff"/>',
    ]
    for k, page in enumerate(pages):
        out.append(f'<g class="page" transform="translate(0 {_num(k * PAGE_H_MM)})">')
        out.extend(_svg_item(item) for item in page.items)
        out.append("</g>")
    out.append("</svg>")
    return "\n".join(out) + "\n"


# --- PDF ----------------------------------------------------------------------------------------


def _pt(x_mm: float, y_mm: float) -> str:
    """A page point in PDF user space: points, origin bottom left, ``y`` up."""
    return f"{x_mm * PT_PER_MM:.3f} {(PAGE_H_MM - y_mm) * PT_PER_MM:.3f}"


def _pdf_colour(c: RGB, op: str) -> str:
    return " ".join(f"{v / 255:.4f}" for v in c) + f" {op}"


def _pdf_paint(fill: RGB | None, stroke: RGB | None, stroke_mm: float) -> tuple[list[str], str]:
    """The colour operators and the painting operator (f, S or B) of a filled/stroked path."""
    ops = []
    if fill is not None:
        ops.append(_pdf_colour(fill, "rg"))
    if stroke is not None:
        ops += [_pdf_colour(stroke, "RG"), f"{stroke_mm * PT_PER_MM:.3f} w"]
    if fill is not None:
        return ops, "f" if stroke is None else "B"
    return ops, "S"


def _pdf_path(start: Point, segments: Sequence[tuple[Point, ...]]) -> list[str]:
    ops = [f"{_pt(*start)} m"]
    for seg in segments:
        ops.append(" ".join(_pt(*p) for p in seg) + (" l" if len(seg) == 1 else " c"))
    return [*ops, "h"]


def _pdf_string(text: str) -> str:
    return "(" + text.replace("\\", "\\\\").replace("(", "\\(").replace(")", "\\)") + ")"


def _pdf_item(item: Item) -> list[str]:
    if isinstance(item, Circle | Path):
        start, segments = (
            circle_segments(item.cx, item.cy, item.r)
            if isinstance(item, Circle)
            else (item.start, item.segments)
        )
        colours, paint = _pdf_paint(item.fill, item.stroke, item.stroke_mm)
        return [*colours, *_pdf_path(start, segments), paint]
    if isinstance(item, Line):
        return [
            _pdf_colour(item.stroke, "RG"),
            f"{item.stroke_mm * PT_PER_MM:.3f} w",
            f"{_pt(item.x1, item.y1)} m {_pt(item.x2, item.y2)} l S",
        ]
    return [
        _pdf_colour(BLACK, "rg"),
        f"BT /F1 {item.size_mm * PT_PER_MM:.3f} Tf {_pt(_text_x0(item), item.y)} Td "
        f"{_pdf_string(item.text)} Tj ET",
    ]


def _pdf_objects(contents: Sequence[bytes], title: str) -> list[bytes]:
    """The bodies of objects 1…N: catalog, page tree, font, info, then each page and its
    content stream."""
    n = len(contents)
    page_ids = [5 + 2 * k for k in range(n)]
    media = f"[0 0 {PAGE_W_MM * PT_PER_MM:.3f} {PAGE_H_MM * PT_PER_MM:.3f}]"
    objects = [
        b"<< /Type /Catalog /Pages 2 0 R >>",
        f"<< /Type /Pages /Kids [{' '.join(f'{i} 0 R' for i in page_ids)}] /Count {n} >>".encode(),
        b"<< /Type /Font /Subtype /Type1 /BaseFont /Helvetica >>",
        f"<< /Title {_pdf_string(title)} /Producer (handeyed) >>".encode(),
    ]
    for pid, data in zip(page_ids, contents, strict=True):
        objects.append(
            f"<< /Type /Page /Parent 2 0 R /MediaBox {media} /Contents {pid + 1} 0 R "
            "/Resources << /Font << /F1 3 0 R >> >> >>".encode()
        )
        objects.append(b"<< /Length %d >>\nstream\n" % len(data) + data + b"\nendstream")
    return objects


def _pdf_file(objects: Sequence[bytes]) -> bytes:
    """Objects numbered from 1, the cross-reference table of their byte offsets, the trailer."""
    out = bytearray(b"%PDF-1.4\n%\xe2\xe3\xcf\xd3\n")  # the binary comment marks it not text
    offsets = []
    for number, body in enumerate(objects, start=1):
        offsets.append(len(out))
        out += b"%d 0 obj\n" % number + body + b"\nendobj\n"
    xref = len(out)
    out += b"xref\n0 %d\n0000000000 65535 f \n" % (len(objects) + 1)
    out += b"".join(b"%010d 00000 n \n" % off for off in offsets)
    out += b"trailer\n<< /Size %d /Root 1 0 R /Info 4 0 R >>\n" % (len(objects) + 1)
    out += b"startxref\n%d\n%%%%EOF\n" % xref
    return bytes(out)


def sheet_pdf(hand_length_mm: float = 185.0, hand: str = "right") -> bytes:
    """The sheet as a two-page A4 PDF at true scale (1 mm = 72/25.4 pt)."""
    pages = sheet_pages(hand_length_mm, hand)
    contents = [
        "\n".join(op for item in page.items for op in _pdf_item(item)).encode("ascii") + b"\n"
        for page in pages
    ]
    return _pdf_file(
        _pdf_objects(contents, f"handeyed marker sheet, {hand} hand, {hand_length_mm:g} mm")
    )
