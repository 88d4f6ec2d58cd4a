"""The printable checkerboard (``handeyed camera board``): true-size squares coloured as the
synthetic board has them, inside the margins, a valid SVG and PDF, a board too big named with
the size that fits, the command, and a board OpenCV finds."""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from handeyed.cli import main as cli_main
from handeyed.vision import board_sheet, drawing
from handeyed.vision.lens_calibration import BoardSpec

SVG = "{http://www.w3.org/2000/svg}"
DEFAULT = BoardSpec(9, 6, 25.0)
BLACK, WHITE = "#000000", "#ffffff"


def _page(board: BoardSpec = DEFAULT) -> drawing.Page:
    (page,) = board_sheet.board_pages(board)
    return page


def _squares(page: drawing.Page) -> list[drawing.Rect]:
    return [i for i in page.items if isinstance(i, drawing.Rect) and i.kind == "square"]


def _svg_squares(
    board: BoardSpec,
) -> tuple[ET.Element, list[tuple[float, float, float, float, str]]]:
    root = ET.fromstring(board_sheet.board_svg(board))
    rects = [
        (
            float(r.get("x")),
            float(r.get("y")),
            float(r.get("width")),
            float(r.get("height")),
            r.get("fill"),
        )
        for r in root.iter(SVG + "rect")
        if r.get("class") == "square"
    ]
    return root, rects


# --- the layout ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("board", "size"),
    [
        (DEFAULT, ("297mm", "210mm")),  # 10x7 squares: landscape
        (BoardSpec(5, 8, 25.0), ("210mm", "297mm")),  # 6x9 squares: portrait
        (BoardSpec(7, 4, 12.5), ("297mm", "210mm")),
    ],
)
def test_svg_has_true_size_squares_alternating_dark_first_inside_the_margins(board, size):
    root, rects = _svg_squares(board)
    width, height = (float(v[:-2]) for v in size)
    assert (root.get("width"), root.get("height")) == size
    assert root.get("viewBox") == f"0 0 {width:g} {height:g}"  # 1 unit = 1 mm
    s = board.square_mm
    assert len(rects) == (board.cols + 1) * (board.rows + 1)
    x0 = min(r[0] for r in rects)
    y0 = min(r[1] for r in rects)
    seen = set()
    for x, y, w, h, fill in rects:
        assert (w, h) == pytest.approx((s, s), abs=1e-3)
        i, j = round((x - x0) / s), round((y - y0) / s)
        assert (x, y) == pytest.approx((x0 + i * s, y0 + j * s), abs=1e-3)  # a grid, no gaps
        assert 0 <= i <= board.cols and 0 <= j <= board.rows
        seen.add((i, j))
        # render_board: inner corner (0, 0) at the origin, squares from -s; dark where
        # floor(x/s) + floor(y/s) is even, i.e. the page's top left square (i-1, j-1 = -1, -1)
        bx, by = (i - 1) * s + s / 2, (j - 1) * s + s / 2  # the square's centre, board plane
        dark = (math.floor(bx / s) + math.floor(by / s)) % 2 == 0
        assert fill == (BLACK if dark else WHITE), (i, j)
    assert len(seen) == len(rects)
    # everything, squares and text, within 10 mm of the edge, and the board centred across
    printable = drawing.Box(10.0, 10.0, width - 10.0, height - 10.0)
    (page,) = board_sheet.board_pages(board)
    assert (page.width_mm, page.height_mm) == (width, height)
    for item in page.items:
        assert drawing.item_bounds(item).inside(printable), item
    x1 = max(r[0] + r[2] for r in rects)
    assert x0 - 10.0 == pytest.approx(width - 10.0 - x1, abs=1e-6)


def test_the_page_states_the_board_a_50_mm_bar_and_how_to_use_it():
    root = ET.fromstring(board_sheet.board_svg(BoardSpec(8, 5, 24.0)))
    text = " ".join(t.text or "" for t in root.iter(SVG + "text"))
    assert "8x5 inner corners" in text and "24 mm squares" in text
    assert (
        "Print at 100 %, measure a square, pass --board 8x5 --square-mm MEASURED to handeyed "
        "camera calibrate; glue it on something flat and stiff" in text
    )
    assert "fit-to-page" in text
    bar = next(line for line in root.iter(SVG + "line") if line.get("class") == "scale")
    assert float(bar.get("x2")) - float(bar.get("x1")) == pytest.approx(50.0)
    assert "50 mm" in text
    # the header stays clear of the board
    page = _page(BoardSpec(8, 5, 24.0))
    top = min(r.y for r in _squares(page))
    for item in page.items:
        if not isinstance(item, drawing.Rect):
            assert drawing.item_bounds(item).y1 < top - 2.0, item


@pytest.mark.parametrize(
    ("board", "largest"), [(BoardSpec(9, 6, 40.0), 25.5), (BoardSpec(5, 8, 30.0), 29.1)]
)
def test_a_board_too_big_for_the_page_names_the_largest_square_that_fits(board, largest):
    assert board_sheet.largest_square_mm(board) == pytest.approx(largest)
    with pytest.raises(ValueError, match=rf"largest square that fits is {largest:g} mm"):
        board_sheet.board_pages(board)
    fits = BoardSpec(board.cols, board.rows, largest)
    assert len(_squares(_page(fits))) == (board.cols + 1) * (board.rows + 1)


def test_an_unknown_paper_is_refused():
    with pytest.raises(ValueError, match="unknown paper"):
        board_sheet.board_pages(DEFAULT, "A3")
    (letter,) = board_sheet.board_pages(DEFAULT, "Letter")
    assert (letter.width_mm, letter.height_mm) == (279.4, 215.9)


# --- PDF ----------------------------------------------------------------------------------------


def test_pdf_is_well_formed_with_exact_xref_offsets_and_stream_lengths():
    pdf = board_sheet.board_pdf(DEFAULT)
    assert pdf.startswith(b"%PDF-")
    assert pdf.rstrip().endswith(b"%%EOF")
    start = int(re.search(rb"startxref\n(\d+)\n%%EOF\s*$", pdf).group(1))
    assert pdf[start:].startswith(b"xref\n")
    lines = pdf[start:].split(b"\n")
    first, count = (int(v) for v in lines[1].split())
    assert lines[2] == b"0000000000 65535 f "
    size = int(re.search(rb"/Size (\d+)", pdf).group(1))
    assert first == 0 and count == size
    for number, entry in enumerate(lines[3 : 2 + count], start=1):
        offset, gen, kind = entry.split()
        assert len(entry) == 19 and gen == b"00000" and kind == b"n"
        assert pdf[int(offset) :].startswith(b"%d 0 obj\n" % number), number
    streams = list(re.finditer(rb"<< /Length (\d+) >>\nstream\n", pdf))
    assert len(streams) == 1
    end = streams[0].end() + int(streams[0].group(1))
    assert pdf[end:].startswith(b"\nendstream"), "declared /Length is not the stream's"
    assert pdf.count(b"/Type /Page ") == 1
    assert b"/MediaBox [0 0 841.890 595.276]" in pdf  # landscape A4 in points
    # the squares are filled rectangles of the true size: 25 mm = 70.866 pt
    squares = re.findall(rb"(-?[\d.]+) (-?[\d.]+) ([\d.]+) ([\d.]+) re\nf", pdf)
    assert len(squares) == 70
    assert {(w, h) for _, _, w, h in squares} == {(b"70.866", b"70.866")}


# --- the command --------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["board.svg", "board.pdf"])
def test_command_writes_the_default_board(tmp_path, capsys, name):
    out = tmp_path / name
    assert cli_main(["camera", "board", "-o", str(out)]) == 0
    data = out.read_bytes()
    if name.endswith(".pdf"):
        assert data == board_sheet.board_pdf(DEFAULT)
    else:
        assert data.decode() == board_sheet.board_svg(DEFAULT)
    printed = capsys.readouterr().out
    assert len(printed.strip().splitlines()) == 1
    assert str(out) in printed and "9x6" in printed and "25 mm" in printed
    assert "print at 100 %" in printed
    assert [p.name for p in tmp_path.iterdir()] == [name]  # no temporary left behind


def test_command_takes_the_board_and_square_size(tmp_path, capsys):
    out = tmp_path / "b.svg"
    assert cli_main(["camera", "board", "-o", str(out), "--board", "7x4", "--square-mm", "30"]) == 0
    assert out.read_text() == board_sheet.board_svg(BoardSpec(7, 4, 30.0))
    assert "7x4" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("extra", "key"),
    [
        (["-o", "board.png"], "--output"),
        (["-o", "board.svg", "--board", "5x5"], "--board"),
        (["-o", "board.svg", "--board", "nine"], "--board"),
        (["-o", "board.svg", "--square-mm", "40"], "--square-mm"),
        (["-o", "board.svg", "--square-mm", "0"], "--square-mm"),
    ],
)
def test_command_refuses_bad_arguments_naming_the_option(tmp_path, capsys, monkeypatch, extra, key):
    monkeypatch.chdir(tmp_path)
    assert cli_main(["camera", "board", *extra]) == 2
    err = capsys.readouterr().err
    assert key in err
    if extra[-1] == "40":
        assert "25.5 mm" in err
    assert list(tmp_path.iterdir()) == []


# --- OpenCV finds the printed board -------------------------------------------------------------


def _rasterise(page: drawing.Page, px_per_mm: float, cv2, *, header: bool) -> np.ndarray:
    """The page's squares on white paper, ``px_per_mm``; a pixel covers [k, k+1) page px.
    With ``header`` also the scale bar and the text (in OpenCV's font, stretched to the width
    Helvetica has), which a real print has beside the board."""
    h, w = round(page.height_mm * px_per_mm), round(page.width_mm * px_per_mm)
    image = np.full((h, w, 3), 255, np.uint8)
    for sq in _squares(page):
        if sq.fill == drawing.BLACK:
            x0, y0 = round(sq.x * px_per_mm), round(sq.y * px_per_mm)
            x1, y1 = round((sq.x + sq.w) * px_per_mm), round((sq.y + sq.h) * px_per_mm)
            cv2.rectangle(image, (x0, y0), (x1 - 1, y1 - 1), (0, 0, 0), thickness=-1)
    for item in page.items if header else ():
        if isinstance(item, drawing.Line):
            ends = [(round(x * px_per_mm), round(y * px_per_mm)) for x, y in
                    ((item.x1, item.y1), (item.x2, item.y2))]  # fmt: skip
            cv2.line(image, *ends, (0, 0, 0), max(1, round(item.stroke_mm * px_per_mm)))
        elif isinstance(item, drawing.Text):
            box = drawing.item_bounds(item)
            (tw, _), _ = cv2.getTextSize(item.text, cv2.FONT_HERSHEY_SIMPLEX, 1.0, 1)
            scale = (box.x1 - box.x0) * px_per_mm / tw
            origin = (round(box.x0 * px_per_mm), round(item.y * px_per_mm))
            cv2.putText(image, item.text, origin, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 1)
    return image


@pytest.mark.parametrize("header", [False, True], ids=["squares", "whole-page"])
@pytest.mark.parametrize("board", [DEFAULT, BoardSpec(5, 8, 25.0), BoardSpec(7, 4, 20.0)])
def test_opencv_finds_the_printed_board_at_its_true_spacing(board, header):
    cv2 = pytest.importorskip("cv2")
    from handeyed.vision.lens_calibration import find_board

    px_per_mm = 4.0
    page = _page(board)
    corners = find_board(_rasterise(page, px_per_mm, cv2, header=header), board)
    assert corners is not None, "OpenCV did not find the board"
    grid = corners.reshape(board.rows, board.cols, 2)  # OpenCV's order: row by row
    pitch = board.square_mm * px_per_mm
    along_rows = np.linalg.norm(np.diff(grid, axis=1), axis=2)
    along_cols = np.linalg.norm(np.diff(grid, axis=0), axis=2)
    assert np.abs(along_rows - pitch).max() < 1.0
    assert np.abs(along_cols - pitch).max() < 1.0
    # and the corners are the inner corners of the squares laid out (pixel centres at k + 0.5)
    squares = _squares(page)
    x0, y0 = min(s.x for s in squares), min(s.y for s in squares)
    s = board.square_mm
    expected = np.array(
        [((x0 + (i + 1) * s) * px_per_mm - 0.5, (y0 + (j + 1) * s) * px_per_mm - 0.5)
         for j in range(board.rows) for i in range(board.cols)]
    )  # fmt: skip
    found = corners.reshape(-1, 2)
    gaps = np.linalg.norm(found[:, None] - expected[None], axis=2)
    assert gaps.min(1).max() < 1.0 and gaps.min(0).max() < 1.0
