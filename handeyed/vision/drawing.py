"""Vector drawing for printable pages: a few item types and an SVG and a PDF writer for them.

A drawing is a sequence of :class:`Page` objects, each with its size (mm) and its items, drawn in
order (later items on top): :class:`Circle`, :class:`Rect`, :class:`Path` (closed, of lines and
cubic Béziers), :class:`Line` and :class:`Text` (one line of Helvetica). Item coordinates are
millimetres with the origin at the page's top left and ``y`` down; colours are 8-bit RGB.
:func:`item_bounds` says what an item inks, :func:`text_width_mm` how wide a text runs, so a
layout can keep everything off the unprintable :data:`MARGIN_MM`.

:func:`svg_document` and :func:`pdf_document` only translate items, so the two formats cannot
disagree. The SVG is at true scale (1 user unit = 1 mm), the pages stacked top to bottom. The
PDF is written by hand (no dependency): uncompressed content streams, the standard Helvetica
font (printable ASCII only), points (1 mm = 72/25.4 pt) with ``y`` up, circles as four Bézier
arcs. Items carry a ``kind`` and a ``tag``, which the SVG writes as ``class`` and a ``data-*``
attribute so tests (or a person editing the drawing) can find them; the PDF ignores both.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from xml.sax.saxutils import escape, quoteattr

import numpy as np

RGB = tuple[int, int, int]
Point = tuple[float, float]

#: Paper sizes, portrait (width, height), mm.
PAPER_MM: Mapping[str, tuple[float, float]] = MappingProxyType(
    {"A4": (210.0, 297.0), "Letter": (215.9, 279.4)}
)
A4_MM = PAPER_MM["A4"]
#: Nothing is drawn closer than this to the page edge (printers cannot print to the edge).
MARGIN_MM = 10.0
PT_PER_MM = 72.0 / 25.4

BLACK: RGB = (0, 0, 0)
WHITE: RGB = (255, 255, 255)
#: Helvetica's cap height and descender (em), for text boxes.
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


# --- items --------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Circle:
    """A circle, mm; ``kind`` and ``tag`` name it in the SVG (see the module docstring)."""

    cx: float
    cy: float
    r: float
    fill: RGB | None = None
    stroke: RGB | None = None
    stroke_mm: float = 0.0
    kind: str = ""
    tag: str = ""


@dataclass(frozen=True, slots=True)
class Rect:
    """An axis-aligned rectangle: top left (``x``, ``y``), ``w`` wide, ``h`` high, mm."""

    x: float
    y: float
    w: float
    h: float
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
    """A straight stroke, mm."""

    x1: float
    y1: float
    x2: float
    y2: float
    stroke: RGB = BLACK
    stroke_mm: float = 0.2
    kind: str = ""


@dataclass(frozen=True, slots=True)
class Text:
    """One line of black Helvetica: baseline at ``y``, ``anchor`` start/middle/end at ``x``,
    ``size_mm`` the em (font size) in mm."""

    x: float
    y: float
    text: str
    size_mm: float
    anchor: str = "start"
    kind: str = ""
    tag: str = ""


Item = Circle | Rect | Path | Line | Text


@dataclass(frozen=True, slots=True)
class Page:
    """One page: its ``items``, drawn in order (later items on top), and its size (mm)."""

    items: tuple[Item, ...]
    width_mm: float = A4_MM[0]
    height_mm: float = A4_MM[1]


@dataclass(frozen=True, slots=True)
class Box:
    """An axis-aligned rectangle by its corners, mm."""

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


def printable(width_mm: float, height_mm: float) -> Box:
    """Where a page of that size may be drawn on: all but :data:`MARGIN_MM` round the edge."""
    return Box(MARGIN_MM, MARGIN_MM, width_mm - MARGIN_MM, height_mm - MARGIN_MM)


# --- text ---------------------------------------------------------------------------------------


def text_width_mm(text: str, size_mm: float) -> float:
    """Advance width of ``text`` in Helvetica at ``size_mm``. ``ValueError`` for anything but
    printable ASCII: that is all the widths, and the PDF font's standard encoding, cover."""
    if not all(32 <= ord(c) <= 126 for c in text):
        raise ValueError(f"not printable ASCII: {text!r}")
    return sum(_HELVETICA[ord(c) - 32] for c in text) * size_mm / 1000.0


def wrap_text(text: str, size_mm: float, width_mm: float) -> list[str]:
    """``text`` broken at spaces into lines no wider than ``width_mm`` at ``size_mm`` (a single
    word wider than that gets a line of its own)."""
    lines: list[str] = []
    for word in text.split():
        if lines and text_width_mm(f"{lines[-1]} {word}", size_mm) <= width_mm:
            lines[-1] = f"{lines[-1]} {word}"
        else:
            lines.append(word)
    return lines


def _text_x0(t: Text) -> float:
    """The left end of ``t`` (what a PDF's ``Td`` needs; SVG has ``text-anchor``)."""
    shift = {"start": 0.0, "middle": 0.5, "end": 1.0}[t.anchor]
    return t.x - shift * text_width_mm(t.text, t.size_mm)


# --- bounds -------------------------------------------------------------------------------------


def _path_extreme_points(path: Path) -> list[np.ndarray]:
    """The points of ``path`` where ``x`` or ``y`` can peak: the segment ends, and each cubic's
    interior extremes (roots of its derivative). The control points themselves stick out
    beyond a diagonal arc, and would overstate the bounds."""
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
    if isinstance(item, Rect):
        w = item.stroke_mm / 2.0
        return Box(item.x - w, item.y - w, item.x + item.w + w, item.y + item.h + w)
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


# --- shapes -------------------------------------------------------------------------------------


def _quarter(c: np.ndarray, u: np.ndarray, v: np.ndarray, r: float) -> tuple[Point, ...]:
    """The cubic Bézier of the quarter circle about ``c`` from ``c + r u`` to ``c + r v``."""
    p0, p3 = c + r * u, c + r * v
    return point(p0 + _KAPPA * r * v), point(p3 + _KAPPA * r * u), point(p3)


def point(p: np.ndarray) -> Point:
    """The first two coordinates of ``p`` as a :data:`Point` of floats."""
    return float(p[0]), float(p[1])


def circle_segments(cx: float, cy: float, r: float) -> tuple[Point, tuple[tuple[Point, ...], ...]]:
    """A circle as a start point and four quarter-circle Béziers (PDF has no circle)."""
    c = np.array([cx, cy])
    axes = [np.array(a, float) for a in ((1, 0), (0, 1), (-1, 0), (0, -1), (1, 0))]
    return point(c + r * axes[0]), tuple(_quarter(c, axes[k], axes[k + 1], r) for k in range(4))


def capsule_path(a: np.ndarray, b: np.ndarray, r: float) -> Path:
    """The outline of a capsule ``a``→``b`` of radius ``r`` seen along its cross axis: a
    stadium (two sides, two half circles), which is exactly what an orthographic view of a
    sphere-swept segment shows."""
    d = b - a
    length = float(np.hypot(*d))
    u = d / length if length > 1e-9 else np.array([0.0, 1.0])
    n = np.array([-u[1], u[0]])
    segments = (
        (point(b + r * n),),
        _quarter(b, n, u, r),
        _quarter(b, u, -n, r),
        (point(a - r * n),),
        _quarter(a, -n, -u, r),
        _quarter(a, -u, n, r),
    )
    return Path(point(a + r * n), segments)


def scale_bar(x: float, y: float, length_mm: float = 50.0) -> list[Item]:
    """A bar ``length_mm`` long with 10 mm ticks (a print's scale check), its left end at
    (``x``, ``y``) mm, and its length written after it; ticks rise 2.5 mm above it."""
    items: list[Item] = [Line(x, y, x + length_mm, y, stroke_mm=0.4, kind="scale")]
    ticks = int(length_mm // 10.0)
    for k in range(ticks + 1):
        tick = 2.5 if k in (0, ticks) else 1.5
        items.append(Line(x + 10.0 * k, y - tick, x + 10.0 * k, y, stroke_mm=0.2, kind="tick"))
    items.append(Text(x + length_mm + 2.0, y + 1.0, f"{length_mm:g} mm", 3.0))
    return items


# --- SVG ----------------------------------------------------------------------------------------


def _num(v: float) -> str:
    text = f"{v:.3f}".rstrip("0").rstrip(".")
    return "0" if text == "-0" else text


def _hex(c: RGB | None) -> str:
    return "none" if c is None else "#{:02x}{:02x}{:02x}".format(*c)


def _svg_style(fill: RGB | None, stroke: RGB | None, stroke_mm: float) -> str:
    style = f'fill="{_hex(fill)}" stroke="{_hex(stroke)}"'
    return style + (f' stroke-width="{_num(stroke_mm)}"' if stroke else "")


def _svg_tags(kind: str, tag: str, tag_attrs: Mapping[str, str]) -> str:
    """`` class=…`` and the ``tag`` as the ``data-*`` attribute ``tag_attrs`` gives its kind
    (``data-tag`` by default), each with its leading space."""
    attrs = [f' class="{kind}"'] if kind else []
    if tag:
        attrs.append(f" {tag_attrs.get(kind, 'data-tag')}={quoteattr(tag)}")
    return "".join(attrs)


def _svg_item(item: Item, tag_attrs: Mapping[str, str]) -> str:
    if isinstance(item, Circle):
        return (
            f'<circle cx="{_num(item.cx)}" cy="{_num(item.cy)}" r="{_num(item.r)}" '
            f"{_svg_style(item.fill, item.stroke, item.stroke_mm)}"
            f"{_svg_tags(item.kind, item.tag, tag_attrs)}/>"
        )
    if isinstance(item, Rect):
        return (
            f'<rect x="{_num(item.x)}" y="{_num(item.y)}" width="{_num(item.w)}" '
            f'height="{_num(item.h)}" {_svg_style(item.fill, item.stroke, item.stroke_mm)}'
            f"{_svg_tags(item.kind, item.tag, tag_attrs)}/>"
        )
    if isinstance(item, Path):
        d = [f"M{_num(item.start[0])} {_num(item.start[1])}"]
        for seg in item.segments:
            d.append(
                ("L" if len(seg) == 1 else "C") + " ".join(f"{_num(x)} {_num(y)}" for x, y in seg)
            )
        return (
            f'<path d="{" ".join(d)}Z" {_svg_style(item.fill, item.stroke, item.stroke_mm)}'
            f"{_svg_tags(item.kind, item.tag, tag_attrs)}/>"
        )
    if isinstance(item, Line):
        return (
            f'<line x1="{_num(item.x1)}" y1="{_num(item.y1)}" x2="{_num(item.x2)}" '
            f'y2="{_num(item.y2)}" stroke="{_hex(item.stroke)}" '
            f'stroke-width="{_num(item.stroke_mm)}"{_svg_tags(item.kind, "", tag_attrs)}/>'
        )
    return (
        f'<text x="{_num(item.x)}" y="{_num(item.y)}" font-size="{_num(item.size_mm)}" '
        f'text-anchor="{item.anchor}"{_svg_tags(item.kind, item.tag, tag_attrs)}>'
        f"{escape(item.text)}</text>"
    )


def svg_document(
    pages: Sequence[Page], title: str, tag_attrs: Mapping[str, str] = MappingProxyType({})
) -> str:
    """``pages`` as one SVG drawing at true scale (1 user unit = 1 mm) on white: stacked top to
    bottom, each a ``<g class="page">`` shifted down by the pages above it. ``tag_attrs``:
    item kind → the ``data-*`` attribute its ``tag`` is written as."""
    width = max(p.width_mm for p in pages)
    height = sum(p.height_mm for p in pages)
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{_num(width)}mm" '
        f'height="{_num(height)}mm" viewBox="0 0 {_num(width)} {_num(height)}" '
        'font-family="Helvetica, Arial, sans-serif">',
        f"<title>{escape(title)}</title>",
        f'<rect width="{_num(width)}" height="{_num(height)}" fill="#ffffff"/>',
    ]
    top = 0.0
    for page in pages:
        out.append(f'<g class="page" transform="translate(0 {_num(top)})">')
        out.extend(_svg_item(item, tag_attrs) for item in page.items)
        out.append("</g>")
        top += page.height_mm
    out.append("</svg>")
    return "\n".join(out) + "\n"


# --- PDF ----------------------------------------------------------------------------------------


class _PdfPage:
    """Turns one page's items into content-stream operators: PDF user space is points, origin
    at the bottom left, ``y`` up."""

    def __init__(self, height_mm: float) -> None:
        self.height_mm = height_mm

    def pt(self, x_mm: float, y_mm: float) -> str:
        """A page point (mm, ``y`` down) in PDF user space."""
        return f"{x_mm * PT_PER_MM:.3f} {(self.height_mm - y_mm) * PT_PER_MM:.3f}"

    def path(self, start: Point, segments: Sequence[tuple[Point, ...]]) -> list[str]:
        ops = [f"{self.pt(*start)} m"]
        for seg in segments:
            ops.append(" ".join(self.pt(*p) for p in seg) + (" l" if len(seg) == 1 else " c"))
        return [*ops, "h"]

    def item(self, item: Item) -> list[str]:
        if isinstance(item, Circle | Path | Rect):
            colours, paint = _pdf_paint(item.fill, item.stroke, item.stroke_mm)
            if isinstance(item, Rect):
                corner = self.pt(item.x, item.y + item.h)  # the bottom left in PDF space
                shape = [f"{corner} {item.w * PT_PER_MM:.3f} {item.h * PT_PER_MM:.3f} re"]
            elif isinstance(item, Circle):
                shape = self.path(*circle_segments(item.cx, item.cy, item.r))
            else:
                shape = self.path(item.start, item.segments)
            return [*colours, *shape, paint]
        if isinstance(item, Line):
            return [
                _pdf_colour(item.stroke, "RG"),
                f"{item.stroke_mm * PT_PER_MM:.3f} w",
                f"{self.pt(item.x1, item.y1)} m {self.pt(item.x2, item.y2)} l S",
            ]
        return [
            _pdf_colour(BLACK, "rg"),
            f"BT /F1 {item.size_mm * PT_PER_MM:.3f} Tf {self.pt(_text_x0(item), item.y)} Td "
            f"{_pdf_string(item.text)} Tj ET",
        ]

    def content(self, items: Sequence[Item]) -> bytes:
        return "\n".join(op for item in items for op in self.item(item)).encode("ascii") + b"\n"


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


def _pdf_string(text: str) -> str:
    return "(" + text.replace("\\", "\\\\").replace("(", "\\(").replace(")", "\\)") + ")"


def _pdf_objects(pages: Sequence[Page], title: str) -> list[bytes]:
    """The bodies of objects 1…N: catalog, page tree, font, info, then each page and its
    content stream."""
    n = len(pages)
    page_ids = [5 + 2 * k for k in range(n)]
    objects = [
        b"<< /Type /Catalog /Pages 2 0 R >>",
        f"<< /Type /Pages /Kids [{' '.join(f'{i} 0 R' for i in page_ids)}] /Count {n} >>".encode(),
        b"<< /Type /Font /Subtype /Type1 /BaseFont /Helvetica >>",
        f"<< /Title {_pdf_string(title)} /Producer (handeyed) >>".encode(),
    ]
    for pid, page in zip(page_ids, pages, strict=True):
        media = f"[0 0 {page.width_mm * PT_PER_MM:.3f} {page.height_mm * PT_PER_MM:.3f}]"
        data = _PdfPage(page.height_mm).content(page.items)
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


def pdf_document(pages: Sequence[Page], title: str) -> bytes:
    """``pages`` as a PDF, one PDF page each at its own size, at true scale."""
    return _pdf_file(_pdf_objects(pages, title))
