"""The printable checkerboard for ``handeyed camera calibrate`` (``handeyed camera board``).

One page: a header line saying the board (its inner corners and square size) with a 50 mm
scale bar beside it, a line of instructions below, and under them the board itself at true
size, centred on what is left of the page: (cols+1)×(rows+1) black and white squares of
``square_mm``, the paper round them its white margin (at least the printer's
:data:`~handeyed.vision.drawing.MARGIN_MM`). The squares are coloured as
:func:`handeyed.synthetic.checkerboard.render_board` has them: with the first inner corner at
the board's origin, the square diagonally before it (the page's top left square) is dark, and
so is every square whose ``floor(x / square) + floor(y / square)`` is even.

The page is portrait or landscape, whichever fits the larger squares; a board too big for it
raises ``ValueError`` naming the largest square size that fits. Drawing items and writers are
:mod:`handeyed.vision.drawing`'s (mm, origin at the page's top left, ``y`` down).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType

from handeyed.vision.drawing import (
    BLACK,
    DESCENT,
    PAPER_MM,
    WHITE,
    Box,
    Item,
    Page,
    Rect,
    Text,
    item_bounds,
    pdf_document,
    printable,
    scale_bar,
    svg_document,
    text_width_mm,
    wrap_text,
)
from handeyed.vision.lens_calibration import BoardSpec

SCALE_BAR_MM = 50.0
#: Header font sizes (em, mm): the board line ≈ 9 pt, the instructions ≈ 7.4 pt.
TITLE_MM, NOTE_MM = 3.2, 2.6
#: Baseline to baseline of the instruction lines, mm.
NOTE_PITCH_MM = 3.6
#: The least white between the header and the board, mm.
GAP_MM = 3.0
#: How far the scale bar's ticks rise above it, and its label reaches below it (mm, with the
#: strokes; see :func:`~handeyed.vision.drawing.scale_bar`).
_BAR_ABOVE_MM, _BAR_BELOW_MM = 2.6, 1.7
_TAG_ATTRS = MappingProxyType({"square": "data-shade"})


@dataclass(frozen=True, slots=True)
class _Fit:
    """One orientation: its page size, its header, and the area left for the board (mm)."""

    width_mm: float
    height_mm: float
    header: tuple[Item, ...]
    area: Box

    def largest_square_mm(self, board: BoardSpec) -> float:
        return min(
            (self.area.x1 - self.area.x0) / (board.cols + 1),
            (self.area.y1 - self.area.y0) / (board.rows + 1),
        )


def _title(board: BoardSpec) -> str:
    return (
        f"handeyed checkerboard: {board.cols}x{board.rows} inner corners, "
        f"{board.square_mm:g} mm squares ({board.cols + 1}x{board.rows + 1} squares)"
    )


def _instructions(board: BoardSpec) -> str:
    return (
        f"Print at 100 %, measure a square, pass --board {board.cols}x{board.rows} --square-mm "
        "MEASURED to handeyed camera calibrate; glue it on something flat and stiff. No "
        f"fit-to-page: the bar must measure {SCALE_BAR_MM:g} mm."
    )


def _fit(board: BoardSpec, width_mm: float, height_mm: float) -> _Fit:
    """The header of a page ``width_mm``×``height_mm`` and the area below it for the board:
    the title at the left of the first line and the scale bar at its right (or on a line of
    its own if the title leaves it no room), then the instructions, wrapped to the width."""
    page = printable(width_mm, height_mm)
    baseline = page.y0 + _BAR_ABOVE_MM
    title = Text(page.x0, baseline, _title(board), TITLE_MM, kind="title")
    bar_x = page.x1 - SCALE_BAR_MM - 2.0 - text_width_mm(f"{SCALE_BAR_MM:g} mm", 3.0)
    if item_bounds(title).x1 + 3.0 > bar_x:  # no room beside the title: a line of its own
        baseline += _BAR_BELOW_MM + _BAR_ABOVE_MM + 1.0
        bar_x = page.x0 + 0.5  # the strokes stay on the printable area too
    header: list[Item] = [title, *scale_bar(bar_x, baseline, SCALE_BAR_MM)]
    baseline += _BAR_BELOW_MM + NOTE_PITCH_MM
    for line in wrap_text(_instructions(board), NOTE_MM, page.x1 - page.x0):
        header.append(Text(page.x0, baseline, line, NOTE_MM, kind="note"))
        baseline += NOTE_PITCH_MM
    top = baseline - NOTE_PITCH_MM + DESCENT * NOTE_MM + GAP_MM  # below the last descender
    return _Fit(width_mm, height_mm, tuple(header), Box(page.x0, top, page.x1, page.y1))


def _orientations(board: BoardSpec, paper: str) -> list[_Fit]:
    """Portrait then landscape on ``paper``."""
    if paper not in PAPER_MM:
        raise ValueError(f"unknown paper {paper!r} (known: {', '.join(PAPER_MM)})")
    w, h = PAPER_MM[paper]
    return [_fit(board, w, h), _fit(board, h, w)]


def largest_square_mm(board: BoardSpec, paper: str = "A4") -> float:
    """The largest square side (mm, rounded down to 0.1 mm) that fits a board of ``board``'s
    corner counts on one page of ``paper``, in the better orientation."""
    best = max(f.largest_square_mm(board) for f in _orientations(board, paper))
    return math.floor(best * 10.0 + 1e-9) / 10.0


def _squares(board: BoardSpec, area: Box) -> list[Item]:
    """The board's squares, centred on ``area``, row by row from the top left (dark)."""
    s = board.square_mm
    x0 = (area.x0 + area.x1 - (board.cols + 1) * s) / 2.0
    y0 = (area.y0 + area.y1 - (board.rows + 1) * s) / 2.0
    items: list[Item] = []
    for j in range(board.rows + 1):
        for i in range(board.cols + 1):
            dark = (i + j) % 2 == 0
            items.append(
                Rect(x0 + i * s, y0 + j * s, s, s, fill=BLACK if dark else WHITE,
                     kind="square", tag="dark" if dark else "light")
            )  # fmt: skip
    return items


def board_pages(board: BoardSpec, paper: str = "A4") -> tuple[Page]:
    """The one page of ``board`` on ``paper`` (A4 or Letter), portrait or landscape, whichever
    fits the larger squares. ``ValueError`` when the board does not fit (naming the largest
    square size that does) or for another paper."""
    fits = _orientations(board, paper)
    fit = max(fits, key=lambda f: f.largest_square_mm(board))  # portrait on a tie
    if board.square_mm > fit.largest_square_mm(board) + 1e-9:
        s = board.square_mm
        raise ValueError(
            f"a {board.cols}x{board.rows} board of {s:g} mm squares is "
            f"{(board.cols + 1) * s:g}x{(board.rows + 1) * s:g} mm and does not fit on {paper}: "
            f"the largest square that fits is {largest_square_mm(board, paper):g} mm"
        )
    items = (*fit.header, *_squares(board, fit.area))
    return (Page(items, fit.width_mm, fit.height_mm),)


def _document_title(board: BoardSpec) -> str:
    return f"handeyed checkerboard {board.cols}x{board.rows}, {board.square_mm:g} mm squares"


def board_svg(board: BoardSpec, paper: str = "A4") -> str:
    """The board as an SVG drawing at true scale (1 user unit = 1 mm); each square a
    ``<rect class="square" data-shade="dark|light">``."""
    return svg_document(board_pages(board, paper), _document_title(board), _TAG_ATTRS)


def board_pdf(board: BoardSpec, paper: str = "A4") -> bytes:
    """The board as a one-page PDF at true scale (1 mm = 72/25.4 pt)."""
    return pdf_document(board_pages(board, paper), _document_title(board))
