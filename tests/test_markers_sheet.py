"""The printable marker sheet (``handeyed markers``): true sizes, the pipeline's colours, a valid
SVG and PDF, the placement diagram, and the command."""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from collections import Counter

import numpy as np
import pytest

from handeyed import hand
from handeyed.cli import main as cli_main
from handeyed.vision import drawing, layout, sheet

SVG = "{http://www.w3.org/2000/svg}"
PT_PER_MM = 72.0 / 25.4


def _pages(hand_length_mm: float = 185.0, side: str = "right") -> list[ET.Element]:
    root = ET.fromstring(sheet.sheet_svg(hand_length_mm, side))
    return [g for g in root if g.tag == SVG + "g" and g.get("class") == "page"]


def _circles(page: ET.Element, kind: str) -> list[ET.Element]:
    return [c for c in page.iter(SVG + "circle") if c.get("class") == kind]


def _rgb(hex_colour: str) -> tuple[int, int, int]:
    return int(hex_colour[1:3], 16), int(hex_colour[3:5], 16), int(hex_colour[5:7], 16)


def _bgr_to_rgb(bgr: tuple[int, int, int]) -> tuple[int, int, int]:
    return bgr[2], bgr[1], bgr[0]


def _page_offset(page: ET.Element) -> float:
    m = re.fullmatch(r"translate\(0 ([\d.]+)\)", page.get("transform", ""))
    assert m, page.get("transform")
    return float(m.group(1))


# --- SVG: size, discs, colours ----------------------------------------------------------------


def test_svg_is_a4_pages_at_one_unit_per_millimetre():
    root = ET.fromstring(sheet.sheet_svg())
    assert root.get("width") == "210mm"
    assert root.get("height") == "594mm"
    assert root.get("viewBox") == "0 0 210 594"
    assert [_page_offset(p) for p in _pages()] == [0.0, 297.0]


@pytest.mark.parametrize("hand_length", [150.0, 230.0])
def test_each_colour_has_its_markers_plus_spares_at_the_true_radius(hand_length):
    discs = _circles(_pages(hand_length)[0], "disc")
    per_colour = Counter(d.get("data-colour") for d in discs)
    needed = Counter(layout.MARKERS.values())
    assert set(per_colour) == set(needed) == set(layout.COLOURS)
    for colour, n in needed.items():
        spares = per_colour[colour] - n
        assert spares >= max(2, math.ceil(0.25 * n)), colour
    assert sum(needed.values()) == 26  # the hand's 24 and the cuff's 2
    radius = layout.MARKER_RADIUS * hand_length
    for d in discs:
        assert float(d.get("r")) == pytest.approx(radius, abs=1e-3)
    assert sheet.disc_diameter_mm(hand_length) == pytest.approx(2 * radius)
    # each disc has its cut ring, just outside it
    rings = _circles(_pages(hand_length)[0], "cut")
    assert len(rings) == len(discs)
    for d, ring in zip(discs, rings, strict=True):
        assert (ring.get("cx"), ring.get("cy")) == (d.get("cx"), d.get("cy"))
        assert radius < float(ring.get("r")) < radius + 1.0


def test_disc_groups_follow_the_colour_legend_top_to_bottom():
    discs = _circles(_pages()[0], "disc")
    first_y = {}
    for d in discs:
        first_y.setdefault(d.get("data-colour"), float(d.get("cy")))
    assert list(first_y) == list(sheet.COLOUR_ROLES)
    assert sorted(first_y.values()) == list(first_y.values())
    assert set(sheet.COLOUR_ROLES) == set(layout.MARKERS.values())


def test_fills_are_the_pipeline_colours_converted_from_bgr_to_rgb():
    pages = _pages()
    coloured = _circles(pages[0], "disc") + _circles(pages[1], "swatch")
    for c in coloured:
        assert _rgb(c.get("fill")) == _bgr_to_rgb(layout.COLOURS[c.get("data-colour")])
    for m in _circles(pages[1], "marker"):
        colour = layout.MARKERS[m.get("data-marker")]
        assert _rgb(m.get("fill")) == _bgr_to_rgb(layout.COLOURS[colour])
    red = next(c for c in coloured if c.get("data-colour") == "red")
    r, g, b = _rgb(red.get("fill"))
    assert r > 200 and g < 60 and b < 60  # red really is red on paper


@pytest.mark.parametrize("hand_length", [120.0, 185.0, 260.0])
@pytest.mark.parametrize("side", ["right", "left"])
def test_everything_is_drawn_inside_the_page_margins(hand_length, side):
    printable = drawing.Box(10.0, 10.0, 200.0, 287.0)
    for page in sheet.sheet_pages(hand_length, side):
        for item in page.items:
            assert drawing.item_bounds(item).inside(printable), item
    # and the SVG says the same of its circles (in page coordinates: each page is a shifted <g>)
    for page in _pages(hand_length, side):
        for c in page.iter(SVG + "circle"):
            x, y, r = float(c.get("cx")), float(c.get("cy")), float(c.get("r"))
            assert x - r >= 10.0 and x + r <= 200.0
            assert y - r >= 10.0 and y + r <= 287.0


def test_the_sheet_states_its_hand_length_and_the_scale_check():
    texts = " ".join(t.text or "" for t in _pages(172.0)[0].iter(SVG + "text"))
    assert "172 mm" in texts
    assert "100 %" in texts and "no fit-to-page" in texts and "50 mm" in texts
    bar = next(line for line in _pages()[0].iter(SVG + "line") if line.get("class") == "scale")
    assert float(bar.get("x2")) - float(bar.get("x1")) == pytest.approx(50.0)


# --- the placement diagram ----------------------------------------------------------------------


def _diagram(hand_length_mm: float = 185.0, side: str = "right") -> ET.Element:
    return _pages(hand_length_mm, side)[1]


def _marker_centres(page: ET.Element) -> dict[str, tuple[float, float]]:
    return {
        m.get("data-marker"): (float(m.get("cx")), float(m.get("cy")))
        for m in _circles(page, "marker")
    }


def _labels(page: ET.Element) -> dict[str, ET.Element]:
    return {t.text: t for t in page.iter(SVG + "text") if t.get("class") == "label"}


def test_every_marker_is_drawn_at_true_size_and_labelled_with_its_name():
    page = _diagram(200.0)
    markers = _circles(page, "marker")
    assert [m.get("data-marker") for m in markers] == list(layout.HAND_MARKERS)
    for m in markers:
        assert float(m.get("r")) == pytest.approx(layout.MARKER_RADIUS * 200.0, abs=1e-3)
    labels = _labels(page)
    assert set(labels) == set(layout.HAND_MARKERS)
    assert all(t.get("data-marker") == name for name, t in labels.items())


@pytest.mark.parametrize("hand_length", [150.0, 230.0])
def test_page_one_says_where_the_cuff_markers_go_for_the_hand_length(hand_length):
    """The diagram stops at the wrist (a large hand's cuff would leave A4): page 1 places the
    cuff's two green markers in millimetres behind the wrist crease."""
    texts = " ".join(t.text or "" for t in _pages(hand_length)[0].iter(SVG + "text"))
    near, far = (round(at * hand_length) for at in layout.CUFF_MARKER_AT)
    assert f"{near} mm and {far} mm" in texts and "behind the wrist crease" in texts
    assert "toward the thumb" in texts
    assert not set(_marker_centres(_diagram(hand_length))) & set(layout.CUFF_MARKERS)


@pytest.mark.parametrize("hand_length", [140.0, 210.0])
def test_diagram_is_the_flat_hand_from_the_back_at_true_scale(hand_length):
    centres = _marker_centres(_diagram(hand_length))
    geo = layout.hand_geometry(np.zeros(len(hand.JOINT_NAMES)), hand_length=hand_length)
    true_xy = dict(zip(layout.MARKER_NAMES, geo.marker_pos[:, :2], strict=True))
    names = list(layout.HAND_MARKERS)
    for a, b in zip(names, names[1:], strict=False):
        drawn = math.dist(centres[a], centres[b])
        assert drawn == pytest.approx(float(np.linalg.norm(true_xy[a] - true_xy[b])), abs=1e-2)
    # fingers up, and a right hand seen from the back has its thumb on the left
    assert centres["middle_nail"][1] < centres["middle_meta"][1]
    assert centres["thumb_nail"][0] < centres["index_pip"][0] < centres["pinky_pip"][0]


def test_left_hand_diagram_is_the_mirror_image_of_the_right():
    right, left = _diagram(185.0, "right"), _diagram(185.0, "left")
    r_centres, l_centres = _marker_centres(right), _marker_centres(left)
    for name, (x, y) in r_centres.items():
        assert l_centres[name] == pytest.approx((210.0 - x, y), abs=1e-6)
    swap = {"start": "end", "end": "start", "middle": "middle"}
    r_labels, l_labels = _labels(right), _labels(left)
    for name, t in r_labels.items():
        m = l_labels[name]
        assert float(m.get("x")) == pytest.approx(210.0 - float(t.get("x")), abs=1e-6)
        assert float(m.get("y")) == pytest.approx(float(t.get("y")), abs=1e-6)
        assert m.get("text-anchor") == swap[t.get("text-anchor")]

    def outline_points(page: ET.Element) -> dict[str, np.ndarray]:
        out = {}
        for p in page.iter(SVG + "path"):
            if p.get("class") == "outline":
                nums = [float(v) for v in re.findall(r"-?[\d.]+", p.get("d"))]
                out[p.get("data-part")] = np.array(nums).reshape(-1, 2)
        return out

    l_outlines, r_outlines = outline_points(left), outline_points(right)
    parts = set(layout.hand_geometry(np.zeros(len(hand.JOINT_NAMES))).cap_part) - {"cuff"}
    assert set(l_outlines) == set(r_outlines) == parts  # every link and the carpus
    for part, pts in r_outlines.items():
        mirrored = pts * [-1.0, 1.0] + [210.0, 0.0]
        # the same points (a mirrored outline runs the other way round, from another start)
        gaps = np.linalg.norm(l_outlines[part][:, None] - mirrored[None], axis=2)
        assert gaps.min(1).max() < 2e-3 and gaps.min(0).max() < 2e-3, part


@pytest.mark.parametrize("hand_length", [120.0, 185.0, 260.0])
@pytest.mark.parametrize("side", ["right", "left"])
def test_labels_cover_neither_markers_nor_each_other(hand_length, side):
    items = sheet.sheet_pages(hand_length, side)[1].items
    labels = [drawing.item_bounds(i) for i in items if getattr(i, "kind", "") == "label"]
    markers = [i for i in items if isinstance(i, drawing.Circle) and i.kind == "marker"]
    assert len(labels) == len(markers) == 24
    for k, box in enumerate(labels):
        assert not any(box.hits_circle(m.cx, m.cy, m.r) for m in markers)
        assert not any(box.overlaps(other) for other in labels[k + 1 :])


def test_out_of_range_hand_lengths_and_unknown_hands_are_refused():
    with pytest.raises(ValueError, match="hand length"):
        sheet.sheet_pages(100.0)
    with pytest.raises(ValueError, match="hand must be"):
        sheet.sheet_pages(185.0, "both")


# --- the colours are the ones the pipeline detects ----------------------------------------------


@pytest.mark.parametrize("light", [1.0, 0.55])  # as printed under good light, and in shade
def test_the_sheet_colours_are_found_by_the_pipelines_colour_filter(light):
    cv2 = pytest.importorskip("cv2")
    from handeyed.vision.markers import find_markers
    from handeyed.vision.views import VIEWS, camera_for

    hand_length = 185.0
    # the disc's radius in pixels as the back-view camera sees it
    cam = camera_for("back", hand_length=hand_length)
    r_px = cam.fx * layout.MARKER_RADIUS * hand_length / (VIEWS["back"].distance * hand_length)
    assert 5.0 < r_px < 10.0
    discs = _circles(_pages(hand_length)[0], "disc")
    fills = {d.get("data-colour"): _rgb(d.get("fill")) for d in discs}
    img = np.full((480, 640, 3), 128, np.uint8)
    spots = {}
    for k, (colour, (r, g, b)) in enumerate(sorted(fills.items())):
        x, y = 100 + 140 * k, 240
        bgr = tuple(int(v * light) for v in (b, g, r))
        cv2.circle(img, (x, y), round(r_px), bgr, -1, cv2.LINE_AA)
        spots[colour] = (x, y)
    found, rejected = find_markers(img)
    assert not rejected
    assert sorted(m.colour for m in found) == sorted(fills)
    for m in found:
        assert math.dist((m.x_px, m.y_px), spots[m.colour]) < 0.5


# --- PDF ----------------------------------------------------------------------------------------


def _objects(pdf: bytes) -> dict[int, int]:
    """Object number → byte offset, from the cross-reference table startxref points at."""
    start = int(re.search(rb"startxref\n(\d+)\n%%EOF\s*$", pdf).group(1))
    assert pdf[start:].startswith(b"xref\n")
    lines = pdf[start:].split(b"\n")
    first, count = (int(v) for v in lines[1].split())
    entries = lines[2 : 2 + count]
    assert entries[0] == b"0000000000 65535 f "
    out = {}
    for number, entry in enumerate(entries[1:], start=first + 1):
        offset, gen, kind = entry.split()
        assert len(entry) == 19 and gen == b"00000" and kind == b"n"  # + "\n": 20 bytes
        out[number] = int(offset)
    return out


@pytest.mark.parametrize("side", ["right", "left"])
def test_pdf_is_well_formed_with_exact_xref_offsets_and_stream_lengths(side):
    pdf = sheet.sheet_pdf(185.0, side)
    assert pdf.startswith(b"%PDF-")
    assert pdf.rstrip().endswith(b"%%EOF")
    objects = _objects(pdf)
    size = int(re.search(rb"/Size (\d+)", pdf).group(1))
    assert sorted(objects) == list(range(1, size))
    for number, offset in objects.items():
        assert pdf[offset:].startswith(b"%d 0 obj\n" % number), number
    streams = list(re.finditer(rb"<< /Length (\d+) >>\nstream\n", pdf))
    assert len(streams) == 2  # one content stream per page
    for m in streams:
        end = m.end() + int(m.group(1))
        assert pdf[end:].startswith(b"\nendstream"), "declared /Length is not the stream's"
    assert pdf.count(b"/Type /Page ") == 2
    assert pdf.count(b"/MediaBox [0 0 595.276 841.890]") == 2  # A4 in points
    assert b"/BaseFont /Helvetica" in pdf


def _pdf_lines(pdf: bytes) -> list[tuple[float, float, float, float]]:
    num = rb"(-?[\d.]+)"
    pattern = rb" ".join([num, num, rb"m", num, num, rb"l S"])
    return [tuple(float(v) for v in m.groups()) for m in re.finditer(pattern, pdf)]


def test_pdf_is_at_true_scale_its_bar_is_50_mm_long():
    pdf = sheet.sheet_pdf(185.0)
    lengths = [math.dist(a[:2], a[2:]) for a in _pdf_lines(pdf)]
    assert any(length == pytest.approx(50.0 * PT_PER_MM, abs=0.01) for length in lengths)
    # the discs' colours are set in RGB: red's fill operator has a high first component
    r, g, b = _bgr_to_rgb(layout.COLOURS["red"])
    assert f"{r / 255:.4f} {g / 255:.4f} {b / 255:.4f} rg".encode() in pdf


def test_pdf_draws_each_disc_as_four_bezier_arcs_of_the_true_radius():
    pdf = sheet.sheet_pdf(200.0)
    red = _bgr_to_rgb(layout.COLOURS["red"])
    fill = f"{red[0] / 255:.4f} {red[1] / 255:.4f} {red[2] / 255:.4f} rg\n".encode()
    start = pdf.index(fill) + len(fill)
    path = pdf[start : pdf.index(b"\nh\n", start)].split(b"\n")
    assert path[0].endswith(b" m") and len(path) == 5 and all(p.endswith(b" c") for p in path[1:])
    x0, y0 = (float(v) for v in path[0].split()[:2])
    ends = [tuple(float(v) for v in p.split()[4:6]) for p in path[1:]]
    cx, cy = ends[1][0] + (x0 - ends[1][0]) / 2, y0
    radius_pt = layout.MARKER_RADIUS * 200.0 * PT_PER_MM
    for x, y in [(x0, y0), *ends]:
        assert math.hypot(x - cx, y - cy) == pytest.approx(radius_pt, abs=0.01)


# --- the command --------------------------------------------------------------------------------


def test_command_writes_an_svg_sheet(tmp_path, capsys):
    out = tmp_path / "s.svg"
    assert cli_main(["markers", "-o", str(out)]) == 0
    root = ET.parse(out).getroot()
    assert root.get("width") == "210mm"
    printed = capsys.readouterr().out
    assert str(out) in printed and "7.0 mm" in printed
    assert "print at 100 % (check the 50 mm bar)" in printed
    assert len(printed.strip().splitlines()) == 1


def test_command_writes_a_pdf_sheet_for_a_left_hand(tmp_path, capsys):
    out = tmp_path / "sheet.pdf"
    assert cli_main(["markers", "-o", str(out), "--hand-length", "200", "--hand", "left"]) == 0
    data = out.read_bytes()
    assert data == sheet.sheet_pdf(200.0, "left")
    assert "7.6 mm" in capsys.readouterr().out
    assert [p.name for p in tmp_path.iterdir()] == ["sheet.pdf"]  # no temporary left behind


def test_command_refuses_an_unknown_format_naming_the_suffix(tmp_path, capsys):
    assert cli_main(["markers", "-o", str(tmp_path / "s.png")]) == 2
    err = capsys.readouterr().err
    assert "'.png'" in err and ".pdf" in err and ".svg" in err
    assert not (tmp_path / "s.png").exists()


@pytest.mark.parametrize("length", ["50", "300"])
def test_command_refuses_a_hand_length_out_of_range(tmp_path, capsys, length):
    assert cli_main(["markers", "-o", str(tmp_path / "s.svg"), "--hand-length", length]) == 2
    err = capsys.readouterr().err
    assert "--hand-length" in err and "120..260" in err
    assert not (tmp_path / "s.svg").exists()


def test_command_help_explains_how_to_measure_the_hand(capsys):
    with pytest.raises(SystemExit):
        cli_main(["markers", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "wrist crease" in text and "middle finger" in text
    lo, hi = sheet.HAND_LENGTH_RANGE_MM
    assert f"{lo:g}..{hi:g} mm" in text
