"""Printable sheets at true scale: a rig's markers, and the ChArUco calibration board.

Pages are laid out in millimetres (origin at the page's bottom-left, y up) on a
matplotlib figure whose size in inches is the paper's, saved as PDF: printed at 100 %
("actual size"), a marker's black square measures exactly its rig size. Each marker sits
in a white quiet zone inside dashed cut lines, labelled with its id, segment and size; a
100 mm scale bar lets the user check that the printer did not rescale the page.

A segment with several markers (a multi-face rig) is printed as a **net**: the four faces
of its box (:func:`puppetcap.rig.geometry.segment_box`) round the axis none of its markers
faces along (the longest such axis), side by side at true size, fold lines (dash-dot)
between faces and a cut line (dashed) round the band; each marker sits at its rig place on
its face, turned as on the puppet (:func:`segment_net`). Glue the band round the block.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.backends.backend_pdf import PdfPages
from matplotlib.figure import Figure

from puppetcap.capture.dictionaries import get_dictionary
from puppetcap.capture.errors import CaptureError
from puppetcap.io_utils import atomic_path
from puppetcap.rig.geometry import segment_box
from puppetcap.rig.model import Rig

MM_PER_INCH = 25.4
#: Paper sizes (width, height) in millimetres.
PAPER_MM = {"a4": (210.0, 297.0), "letter": (215.9, 279.4)}
PAGE_MARGIN_MM = 12.0
QUIET_ZONE = 0.25
LABEL_MM = 6.0
SCALE_BAR_MM = 100.0

#: The ChArUco board ``calibrate-camera`` expects (5 x 7 squares of 30 mm, 22 mm markers).
CHARUCO_SQUARES = (5, 7)
CHARUCO_SQUARE_M = 0.030
CHARUCO_MARKER_M = 0.022
CHARUCO_DICTIONARY = "5x5_100"


@dataclass(frozen=True)
class Placement:
    """Where one marker is printed.

    Attributes
    ----------
    page : int
    marker_id : int
    label : str
    x_mm, y_mm : float
        Bottom-left corner of the black square, from the page's bottom-left.
    size_mm : float
        Side of the black square.
    """

    page: int
    marker_id: int
    label: str
    x_mm: float
    y_mm: float
    size_mm: float


def charuco_board() -> cv2.aruco.CharucoBoard:
    """Return the calibration board (see the module constants)."""
    return cv2.aruco.CharucoBoard(
        CHARUCO_SQUARES, CHARUCO_SQUARE_M, CHARUCO_MARKER_M, get_dictionary(CHARUCO_DICTIONARY)
    )


def paper_size(name: str) -> tuple[float, float]:
    """(width, height) in mm of ``"a4"`` or ``"letter"``."""
    try:
        return PAPER_MM[name.lower()]
    except KeyError:
        raise CaptureError(f"--paper: expected a4 or letter, got {name!r}", token=name) from None


@dataclass(frozen=True)
class NetMarker:
    """A marker on a segment's net.

    Attributes
    ----------
    marker_id : int
    size_mm : float
    cx_mm, cy_mm : float
        Centre of the black square from the net's bottom-left corner.
    quarter_turns : int
        Counter-clockwise quarter turns of the printed marker image.
    """

    marker_id: int
    size_mm: float
    cx_mm: float
    cy_mm: float
    quarter_turns: int


@dataclass(frozen=True)
class SegmentNet:
    """The band of a segment's box faces carrying its markers (module docstring).

    Attributes
    ----------
    segment : str
    face_widths_mm : tuple of float
        The four faces, left to right (the primary marker's face first).
    height_mm : float
    markers : tuple of NetMarker
    """

    segment: str
    face_widths_mm: tuple[float, ...]
    height_mm: float
    markers: tuple[NetMarker, ...]

    @property
    def width_mm(self) -> float:
        """Width of the whole band."""
        return float(sum(self.face_widths_mm))


def segment_net(rig: Rig, s: int) -> SegmentNet:
    """Lay the faces of segment ``s``'s box round its band axis flat, with its markers.

    Raises
    ------
    CaptureError
        If its markers face along all three axes (no band carries them all).
    """
    seg = rig.segments[s]
    centre, half = segment_box(rig, s)
    normals = [m.segment_from_marker[:3, 2] for m in seg.markers]
    used = {int(np.argmax(np.abs(n))) for n in normals}
    free = [a for a in range(3) if a not in used]
    if not free:
        raise CaptureError(
            f"segment {seg.name}: its markers face along all three axes; no band carries them"
        )
    wrap = max(free, key=lambda a: half[a])
    w = np.eye(3)[wrap]
    first = np.eye(3)[int(np.argmax(np.abs(normals[0])))] * np.sign(
        normals[0][int(np.argmax(np.abs(normals[0])))]
    )
    faces = [first, np.cross(w, first), -first, -np.cross(w, first)]
    widths = [2000.0 * float(np.abs(np.cross(w, n)) @ half) for n in faces]
    lefts = np.concatenate([[0.0], np.cumsum(widths)[:-1]])
    height = 2000.0 * float(half[wrap])
    markers = []
    for m in seg.markers:
        normal = m.segment_from_marker[:3, 2]
        k = int(np.argmax([n @ normal for n in faces]))
        right = np.cross(w, faces[k])
        offset = m.segment_from_marker[:3, 3] - centre
        cx = lefts[k] + 0.5 * widths[k] + 1000.0 * float(offset @ right)
        cy = 0.5 * height + 1000.0 * float(offset @ w)
        x_axis = m.segment_from_marker[:3, 0]
        turns = round(float(np.degrees(np.arctan2(x_axis @ w, x_axis @ right))) / 90.0) % 4
        markers.append(NetMarker(m.marker_id, m.size * 1000.0, cx, cy, turns))
    return SegmentNet(seg.name, tuple(widths), height, tuple(markers))


@dataclass(frozen=True)
class NetPlacement:
    """Where one segment's net is printed: page and bottom-left corner (mm)."""

    page: int
    net: SegmentNet
    x_mm: float
    y_mm: float


def _multi(rig: Rig) -> list[int]:
    return [s for s, seg in enumerate(rig.segments) if seg.extra_markers]


def layout_nets(rig: Rig, paper: str = "a4", first_page: int = 0) -> list[NetPlacement]:
    """Place the nets of the rig's multi-marker segments in rows from ``first_page`` on."""
    width, height = paper_size(paper)
    top = height - PAGE_MARGIN_MM - 18.0
    out: list[NetPlacement] = []
    page, x, y_top, row_height = first_page, PAGE_MARGIN_MM, top, 0.0
    for s in _multi(rig):
        net = segment_net(rig, s)
        tile_w, tile_h = net.width_mm + 4.0, net.height_mm + LABEL_MM + 4.0
        if tile_w > width - 2 * PAGE_MARGIN_MM or tile_h > top - PAGE_MARGIN_MM:
            raise CaptureError(f"the net of segment {net.segment} does not fit on {paper} paper")
        if x + tile_w > width - PAGE_MARGIN_MM:
            x, y_top, row_height = PAGE_MARGIN_MM, y_top - row_height, 0.0
        if y_top - tile_h < PAGE_MARGIN_MM:
            page, x, y_top, row_height = page + 1, PAGE_MARGIN_MM, top, 0.0
        out.append(NetPlacement(page, net, x + 2.0, y_top - 2.0 - net.height_mm))
        x += tile_w
        row_height = max(row_height, tile_h)
    return out


def layout_markers(rig: Rig, paper: str = "a4") -> list[Placement]:
    """Place the rig's single markers in rows, largest first, on as many pages as needed.

    Segments with several markers are printed as nets instead (:func:`layout_nets`).
    """
    width, height = paper_size(paper)
    nets = set(_multi(rig))
    items = sorted(
        (
            (seg.marker_size * 1000.0, seg.marker_id, seg.name)
            for s, seg in enumerate(rig.segments)
            if s not in nets
        ),
        key=lambda t: (-t[0], t[1]),
    )
    top = height - PAGE_MARGIN_MM - SCALE_BAR_MM * 0 - 18.0
    placements: list[Placement] = []
    page, x, y_top, row_height = 0, PAGE_MARGIN_MM, top, 0.0
    for size, marker_id, name in items:
        tile_w = size * (1 + 2 * QUIET_ZONE)
        tile_h = tile_w + LABEL_MM
        if tile_w > width - 2 * PAGE_MARGIN_MM or tile_h > top - PAGE_MARGIN_MM:
            raise CaptureError(f"marker {marker_id} ({size:.0f} mm) does not fit on {paper} paper")
        if x + tile_w > width - PAGE_MARGIN_MM:
            x, y_top, row_height = PAGE_MARGIN_MM, y_top - row_height, 0.0
        if y_top - tile_h < PAGE_MARGIN_MM:
            page, x, y_top, row_height = page + 1, PAGE_MARGIN_MM, top, 0.0
        quiet = size * QUIET_ZONE
        placements.append(
            Placement(
                page,
                marker_id,
                f"id {marker_id} · {name} · {size:.0f} mm",
                x + quiet,
                y_top - quiet - size,
                size,
            )
        )
        x += tile_w
        row_height = max(row_height, tile_h)
    return placements


def _page_figure(paper: str) -> tuple[Figure, plt.Axes]:
    width, height = paper_size(paper)
    fig = plt.figure(figsize=(width / MM_PER_INCH, height / MM_PER_INCH))
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(0, width)
    ax.set_ylim(0, height)
    ax.set_axis_off()
    return fig, ax


def _scale_bar(ax: plt.Axes, paper: str, title: str) -> None:
    _width, height = paper_size(paper)
    x0, y0 = PAGE_MARGIN_MM, height - PAGE_MARGIN_MM - 4.0
    ax.plot([x0, x0 + SCALE_BAR_MM], [y0, y0], color="black", linewidth=0.8)
    for k in range(11):
        tick = 2.0 if k % 5 else 3.5
        ax.plot([x0 + 10 * k, x0 + 10 * k], [y0, y0 + tick], color="black", linewidth=0.5)
    ax.text(
        x0 + SCALE_BAR_MM + 3,
        y0,
        "100 mm: check with a ruler; print at 100 % (actual size)",
        fontsize=6,
        va="center",
    )
    ax.text(x0, y0 + 7, title, fontsize=8, va="bottom")


def _draw_net(ax: plt.Axes, dictionary: cv2.aruco.Dictionary, place: NetPlacement) -> None:
    net, x0, y0 = place.net, place.x_mm, place.y_mm
    right, top = x0 + net.width_mm, y0 + net.height_mm
    ax.plot(
        [x0, right, right, x0, x0],
        [y0, y0, top, top, y0],
        color="0.35",
        linewidth=0.5,
        linestyle=(0, (3, 2)),
    )
    edge = x0
    for face_width in net.face_widths_mm[:-1]:
        edge += face_width
        ax.plot([edge, edge], [y0, top], color="0.45", linewidth=0.4, linestyle="-.")
    for m in net.markers:
        cells = dictionary.markerSize + 2
        image = cv2.aruco.generateImageMarker(dictionary, m.marker_id, cells * 20, borderBits=1)
        image = np.rot90(image, m.quarter_turns)
        half = 0.5 * m.size_mm
        cx, cy = x0 + m.cx_mm, y0 + m.cy_mm
        ax.imshow(
            image,
            cmap="gray",
            vmin=0,
            vmax=255,
            interpolation="none",
            extent=(cx - half, cx + half, cy - half, cy + half),
        )
    ids = ", ".join(str(m.marker_id) for m in net.markers)
    ax.text(
        0.5 * (x0 + right),
        y0 - 0.55 * LABEL_MM,
        f"{net.segment} · ids {ids} · cut on dashes, fold on dash-dots, wrap round the block",
        fontsize=5,
        ha="center",
        va="center",
    )


def marker_pages(rig: Rig, paper: str = "a4") -> list[Figure]:
    """Figures (one per page) of the rig's marker sheet (single markers, then nets)."""
    dictionary = get_dictionary(rig.marker_dictionary)
    placements = layout_markers(rig, paper)
    single_pages = max((p.page for p in placements), default=-1) + 1
    nets = layout_nets(rig, paper, single_pages)
    n_pages = max([p.page for p in nets], default=single_pages - 1) + 1
    figures = []
    for page in range(n_pages):
        fig, ax = _page_figure(paper)
        _scale_bar(
            ax,
            paper,
            f"puppetcap markers: rig {rig.name}, dictionary "
            f"{rig.marker_dictionary}, page {page + 1}/{n_pages}",
        )
        for net in (q for q in nets if q.page == page):
            _draw_net(ax, dictionary, net)
        for p in (q for q in placements if q.page == page):
            cells = dictionary.markerSize + 2
            image = cv2.aruco.generateImageMarker(dictionary, p.marker_id, cells * 20, borderBits=1)
            ax.imshow(
                image,
                cmap="gray",
                vmin=0,
                vmax=255,
                interpolation="none",
                extent=(p.x_mm, p.x_mm + p.size_mm, p.y_mm, p.y_mm + p.size_mm),
            )
            quiet = p.size_mm * QUIET_ZONE
            left, bottom = p.x_mm - quiet, p.y_mm - quiet - LABEL_MM
            right, top = p.x_mm + p.size_mm + quiet, p.y_mm + p.size_mm + quiet
            ax.plot(
                [left, right, right, left, left],
                [bottom, bottom, top, top, bottom],
                color="0.55",
                linewidth=0.4,
                linestyle=(0, (3, 2)),
            )
            ax.text(
                0.5 * (left + right),
                bottom + 0.45 * LABEL_MM,
                p.label,
                fontsize=5,
                ha="center",
                va="center",
            )
        figures.append(fig)
    return figures


def charuco_page(paper: str = "a4") -> tuple[Figure, tuple[float, float, float, float]]:
    """Return the ChArUco board page and the board's (x, y, width, height) in mm on it."""
    board = charuco_board()
    width, height = paper_size(paper)
    board_w = CHARUCO_SQUARES[0] * CHARUCO_SQUARE_M * 1000
    board_h = CHARUCO_SQUARES[1] * CHARUCO_SQUARE_M * 1000
    fig, ax = _page_figure(paper)
    _scale_bar(
        ax,
        paper,
        f"puppetcap ChArUco board: {CHARUCO_SQUARES[0]}x{CHARUCO_SQUARES[1]} "
        f"squares of {CHARUCO_SQUARE_M * 1000:.0f} mm, markers "
        f"{CHARUCO_MARKER_M * 1000:.0f} mm, {CHARUCO_DICTIONARY}; glue it flat",
    )
    px_per_square = 100
    image = board.generateImage(
        (CHARUCO_SQUARES[0] * px_per_square, CHARUCO_SQUARES[1] * px_per_square), marginSize=0
    )
    x0 = 0.5 * (width - board_w)
    y0 = 0.5 * (height - 20 - board_h)
    ax.imshow(
        image,
        cmap="gray",
        vmin=0,
        vmax=255,
        interpolation="none",
        extent=(x0, x0 + board_w, y0, y0 + board_h),
    )
    return fig, (x0, y0, board_w, board_h)


def save_pdf(figures: list[Figure], path: str | Path) -> None:
    """Write figures as pages of one PDF (atomically) and close them."""
    # one PDF image per marker at its exact size: no compositing into one bitmap, and
    # interpolation "none" so the backend places the image unresampled by a transform
    with (
        matplotlib.rc_context({"image.composite_image": False}),
        atomic_path(Path(path)) as tmp,
        PdfPages(tmp) as pdf,
    ):
        for fig in figures:
            pdf.savefig(fig)
    for fig in figures:
        plt.close(fig)
