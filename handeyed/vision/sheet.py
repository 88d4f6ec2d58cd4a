"""The printable marker sheet (``handeyed markers``): the discs to cut out, and where they go.

Page 1 holds the title, the hand length the sheet is drawn for, a 50 mm scale bar (the user's
check that the printer did not scale the page) and the marker discs grouped by colour: one per
marker of :data:`~handeyed.vision.layout.MARKERS` plus spares, each at the true diameter
``2 * MARKER_RADIUS * hand_length`` and filled with the colour the pipeline's filter expects.
Page 2 is the placement diagram: the flat hand of :func:`~handeyed.vision.layout.hand_geometry`
projected orthographically onto the back-of-hand plane at true scale, every marker of the hand
drawn at its ``marker_pos`` and labelled with its name, and a legend of what each colour marks;
the cuff's two markers are placed by page 1's instructions instead.

This module is only the layout: :func:`sheet_pages` turns all that into A4 pages of drawing
items (:mod:`handeyed.vision.drawing`: millimetres, origin at the page's top left, ``y`` down),
and :func:`sheet_svg` and :func:`sheet_pdf` hand them to that module's writers, so the two
formats cannot disagree.

Seen from the back with the fingers up, a real right hand has its thumb on the *left*; the hand
frame's ``+x`` points to the thumb (:mod:`handeyed.hand`), so the diagram's page ``x`` runs
along ``-x``. A left hand, mirrored in ``x`` by ``hand_geometry``, then comes out as the mirror
image with its thumb on the right, as the user sees it.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import replace
from types import MappingProxyType

import numpy as np

from handeyed import hand as hand_model
from handeyed.vision import layout
from handeyed.vision.drawing import (
    A4_MM,
    ASCENT,
    DESCENT,
    RGB,
    Box,
    Circle,
    Item,
    Page,
    Text,
    capsule_path,
    item_bounds,
    pdf_document,
    point,
    printable,
    scale_bar,
    svg_document,
)

PAGE_W_MM, PAGE_H_MM = A4_MM
#: The hand lengths the sheet is drawn for: the labels are laid out for, and the diagram fits
#: one A4 page over, this range (wrist crease to the tip of the middle finger).
HAND_LENGTH_RANGE_MM = (120.0, 260.0)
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
        "green": "PIP knuckle (thumb: IP), and two on the cuff",
        "blue": "DIP knuckle (thumb: metacarpal)",
    }
)

GREY: RGB = (110, 110, 110)
PALE: RGB = (236, 236, 236)
LABEL_MM = 2.1  # label font size, ≈ 6 pt: readable, and small enough to sit between markers

#: Where a page may be drawn on (all of A4 but the printer's margin).
PRINTABLE = printable(PAGE_W_MM, PAGE_H_MM)
#: Shapes are laid out this far inside PRINTABLE, so that their strokes stay on it too.
INSET_MM = 0.5
#: The SVG attribute an item's ``tag`` becomes, by its kind: the disc's colour, the marker's
#: name or the hand part a capsule outlines.
_TAG_ATTRS: Mapping[str, str] = MappingProxyType(
    {
        "disc": "data-colour",
        "cut": "data-colour",
        "swatch": "data-colour",
        "heading": "data-colour",
        "legend": "data-colour",
        "marker": "data-marker",
        "label": "data-marker",
        "outline": "data-part",
        "fill": "data-part",
    }
)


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
        *scale_bar(x, 42.0, SCALE_BAR_MM),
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
        *cuff_step(hand_length_mm),
        "4. Check under your lights: handeyed camera check --source 0 --view back -o check.png",
        "Full guide: docs/markers.md in the handeyed sources.",
    )
    y += 6.0
    for line in steps:
        items.append(Text(x, y, line, 3.0, kind="step"))
        y += 4.6
    return items


def cuff_step(hand_length_mm: float) -> tuple[str, str]:
    """The sheet's instruction for the two cuff markers (page 2's diagram stops at the wrist):
    where along the forearm and how far round the cuff, for a hand ``hand_length_mm`` long."""
    near, far = (at * hand_length_mm for at in layout.CUFF_MARKER_AT)
    turn = math.degrees(layout.CUFF_MARKER_TURN)
    return (
        f"   Cuff: two green discs on one line along the forearm, {near:.0f} mm and {far:.0f} mm",
        f"   behind the wrist crease, {turn:.0f} deg round from the back of the cuff toward the "
        "thumb.",
    )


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
    cuff is left out (drawing it would push a large hand off A4): page 1 says where its two
    markers go (:func:`cuff_step`)."""
    geo = _flat_geometry(hand_length_mm, hand)
    keep = [i for i, part in enumerate(geo.cap_part) if part != "cuff"]
    x0, y0 = _diagram_origin(geo, keep)

    def to_page(p: np.ndarray) -> np.ndarray:
        return np.array([x0 - p[0], y0 - p[1]])

    side = -1.0 if hand == "right" else 1.0  # page direction of the thumb
    header = _placement_header(hand_length_mm, hand, side)
    r = layout.MARKER_RADIUS * hand_length_mm
    markers = [
        (n, *point(to_page(p)))
        for n, p in zip(layout.MARKER_NAMES, geo.marker_pos, strict=True)
        if n in layout.HAND_MARKERS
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


def sheet_pages(hand_length_mm: float = 185.0, hand: str = "right") -> tuple[Page, Page]:
    """The two pages of the sheet for a ``hand`` (right/left) ``hand_length_mm`` long.

    ``ValueError`` outside :data:`HAND_LENGTH_RANGE_MM`, or for another ``hand``.
    """
    _check_hand(hand_length_mm, hand)
    return (
        Page(tuple(_disc_page(hand_length_mm, hand))),
        Page(tuple(_placement_page(hand_length_mm, hand))),
    )


def _title(hand_length_mm: float, hand: str) -> str:
    return f"handeyed marker sheet, {hand} hand, {hand_length_mm:g} mm"


def sheet_svg(hand_length_mm: float = 185.0, hand: str = "right") -> str:
    """The sheet as one SVG drawing at true scale (1 user unit = 1 mm): the A4 pages stacked
    top to bottom, each a ``<g class="page">`` shifted down by its page's height."""
    pages = sheet_pages(hand_length_mm, hand)
    return svg_document(pages, _title(hand_length_mm, hand), _TAG_ATTRS)


def sheet_pdf(hand_length_mm: float = 185.0, hand: str = "right") -> bytes:
    """The sheet as a two-page A4 PDF at true scale (1 mm = 72/25.4 pt)."""
    return pdf_document(sheet_pages(hand_length_mm, hand), _title(hand_length_mm, hand))
