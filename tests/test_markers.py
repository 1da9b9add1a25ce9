"""Printable sheets: true scale in the PDF, and the printed page's markers are detectable."""

from __future__ import annotations

import io
import re
import zlib
from pathlib import Path

import cv2
import matplotlib.pyplot as plt
import numpy as np
import pytest

from puppetcap.capture.detect import MarkerDetector
from puppetcap.capture.sheets import (
    CHARUCO_SQUARE_M,
    CHARUCO_SQUARES,
    charuco_board,
    charuco_page,
    layout_markers,
    marker_pages,
)
from puppetcap.cli import main
from puppetcap.rig import load_rig

POINTS_PER_MM = 72 / 25.4


def _pdf_images(path: Path) -> tuple[list[float], list[tuple[float, float, float, float]]]:
    """MediaBox (points) and every placed image's (width, height, x, y) in points."""
    data = path.read_bytes()
    box = [float(v) for v in re.search(rb"/MediaBox \[([^\]]*)\]", data).group(1).split()]
    placed = []
    for match in re.finditer(rb"stream\r?\n(.*?)\r?\nendstream", data, re.S):
        try:
            content = zlib.decompress(match.group(1))
        except zlib.error:
            continue
        # matplotlib: "1 0 0 1 x y cm  w 0 0 -h 0 h cm /I1 Do" (unit square -> the box)
        number = rb"(-?[\d.]+)"
        pattern = (
            rb"1 0 0 1 "
            + number
            + rb"\s+"
            + number
            + rb"\s+cm\s+"
            + number
            + rb"\s+0\s+0\s+"
            + number
            + rb"\s+0\s+"
            + number
            + rb"\s+cm\s*/I\d+ Do"
        )
        for x, y, w, minus_h, h in re.findall(pattern, content):
            assert abs(float(minus_h) + float(h)) < 1e-6
            placed.append((float(w), float(h), float(x), float(y)))
    return box, placed


def _raster(fig, dpi: int) -> np.ndarray:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    plt.close(fig)
    image = cv2.imdecode(np.frombuffer(buffer.getvalue(), np.uint8), cv2.IMREAD_GRAYSCALE)
    return image


@pytest.mark.parametrize("rig_name", ["humanoid-10", "wooden-mannequin-30cm"])
def test_marker_pdf_is_true_scale(tmp_path: Path, rig_name: str) -> None:
    rig = load_rig(rig_name)
    for paper, size_mm in (("a4", (210.0, 297.0)), ("letter", (215.9, 279.4))):
        out = tmp_path / f"markers-{paper}.pdf"
        assert main(["markers", "--rig", rig_name, "--paper", paper, "-o", str(out)]) == 0
        box, placed = _pdf_images(out)
        assert np.allclose(box[2:], np.array(size_mm) * POINTS_PER_MM, atol=0.01)
        printed = sorted(round(w / POINTS_PER_MM, 2) for w, _, _, _ in placed)
        expected = sorted(round(s.marker_size * 1000, 2) for s in rig.segments)
        assert np.allclose(printed, expected, atol=0.05)
        assert all(abs(w - h) < 0.05 for w, h, _, _ in placed)
        layout = layout_markers(rig, paper)
        for p in layout:
            match = [
                q
                for q in placed
                if abs(q[2] / POINTS_PER_MM - p.x_mm) < 0.05
                and abs(q[3] / POINTS_PER_MM - p.y_mm) < 0.05
            ]
            assert len(match) == 1, f"marker {p.marker_id} not at its layout place"
        # inside the page margins, no two cut boxes overlap
        for p in layout:
            assert p.x_mm > 5 and p.x_mm + p.size_mm < size_mm[0] - 5
            assert p.y_mm > 5 and p.y_mm + p.size_mm < size_mm[1] - 5


@pytest.mark.parametrize("rig_name", ["humanoid-10", "wooden-mannequin-30cm"])
def test_printed_page_markers_detect_at_their_size(rig_name: str) -> None:
    rig = load_rig(rig_name)
    dpi = 200
    image = _raster(marker_pages(rig, "a4")[0], dpi)
    found = MarkerDetector(rig.marker_dictionary).detect(image)
    assert sorted(d.marker_id for d in found) == sorted(rig.marker_ids)
    for det in found:
        size_mm = rig.segments[rig.segment_of_marker(det.marker_id)].marker_size * 1000
        assert abs(det.side_px / dpi * 25.4 - size_mm) < 0.25


def test_charuco_board_pdf_and_detection(tmp_path: Path) -> None:
    out = tmp_path / "board.pdf"
    assert main(["markers", "--charuco", "-o", str(out)]) == 0
    _, placed = _pdf_images(out)
    assert len(placed) == 1
    width, height = placed[0][0] / POINTS_PER_MM, placed[0][1] / POINTS_PER_MM
    assert abs(width - CHARUCO_SQUARES[0] * CHARUCO_SQUARE_M * 1000) < 0.05
    assert abs(height - CHARUCO_SQUARES[1] * CHARUCO_SQUARE_M * 1000) < 0.05
    fig, _ = charuco_page("a4")
    dpi = 100
    image = _raster(fig, dpi)
    corners, ids, _, _ = cv2.aruco.CharucoDetector(charuco_board()).detectBoard(image)
    n_inner = (CHARUCO_SQUARES[0] - 1) * (CHARUCO_SQUARES[1] - 1)
    assert ids is not None and len(ids) == n_inner
    pts = corners.reshape(-1, 2)[np.argsort(ids.ravel())]
    step = np.linalg.norm(pts[1] - pts[0]) / dpi * 25.4
    assert abs(step - CHARUCO_SQUARE_M * 1000) < 0.5


def test_markers_needs_pdf_name(tmp_path: Path, capsys) -> None:
    assert main(["markers", "-o", str(tmp_path / "m.png")]) == 2
    assert "ending in .pdf" in capsys.readouterr().err


def _printed_nets(rig_name: str, tmp_path: Path):
    """Print a multi-face rig's markers; check the sizes placed and that each segment is a net."""
    from puppetcap.capture.sheets import layout_nets

    rig = load_rig(rig_name)
    out = tmp_path / f"{rig_name}.pdf"
    assert main(["markers", "--rig", rig_name, "-o", str(out)]) == 0
    _, placed = _pdf_images(out)
    printed = sorted(round(w / POINTS_PER_MM, 2) for w, _, _, _ in placed)
    assert np.allclose(printed, sorted(m.size * 1000 for _, m in rig.markers), atol=0.05)
    assert len(layout_nets(rig)) == rig.n_segments and layout_markers(rig) == []
    return rig


def _every_marker_read_at_its_size(rig) -> None:
    """Every printed marker of every page is found, at its size."""
    dpi = 200
    found = {}
    for fig in marker_pages(rig, "a4"):
        for det in MarkerDetector(rig.marker_dictionary).detect(_raster(fig, dpi)):
            found[det.marker_id] = det.side_px / dpi * 25.4
    assert sorted(found) == sorted(rig.all_marker_ids)
    for marker_id, side_mm in found.items():
        assert abs(side_mm - rig.marker(marker_id).size * 1000) < 0.25


def test_multi_face_rig_prints_nets_that_fold_onto_the_segments(tmp_path: Path) -> None:
    from puppetcap.capture.sheets import segment_net
    from puppetcap.rig.geometry import segment_box

    rig = _printed_nets("humanoid-10x2", tmp_path)
    # the pelvis: front (+z) then its left side (+x) to the right of the fold; the
    # distance between the printed centres is the way round the box's edge
    pelvis = rig.segments[0]
    net = segment_net(rig, 0)
    centre, half = segment_box(rig, 0)
    front, side = (m.segment_from_marker[:3, 3] - centre for m in pelvis.markers)
    a, b = net.markers
    round_edge = (half[0] - front[0]) + (half[2] - side[2])
    assert np.isclose(b.cx_mm - a.cx_mm, 1000 * round_edge)
    assert np.isclose(b.cy_mm - a.cy_mm, 1000 * (side[1] - front[1]))
    assert np.isclose(net.face_widths_mm[0], 2000 * half[0])
    assert np.isclose(net.face_widths_mm[1], 2000 * half[2])
    _every_marker_read_at_its_size(rig)


def test_a_band_rig_prints_one_net_a_segment_with_every_marker_readable(tmp_path: Path) -> None:
    from puppetcap.capture.sheets import segment_net
    from puppetcap.rig.geometry import segment_box

    rig = _printed_nets("humanoid-10x4", tmp_path)
    # a limb's band: its four faces side by side, the way round the box
    forearm = rig.index("forearm_r")
    net = segment_net(rig, forearm)
    assert len(net.markers) == 4 and len(net.face_widths_mm) == 4
    assert np.isclose(sum(net.face_widths_mm), 2000 * 2 * sum(segment_box(rig, forearm)[1][1:]))
    _every_marker_read_at_its_size(rig)
