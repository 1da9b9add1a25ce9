"""Printable sheets at true scale: a rig's markers, and the ChArUco calibration board.

Pages are laid out in millimetres (origin at the page's bottom-left, y up) on a
matplotlib figure whose size in inches is the paper's, saved as PDF: printed at 100 %
("actual size"), a marker's black square measures exactly its rig size. Each marker sits
in a white quiet zone inside dashed cut lines, labelled with its id, segment and size; a
100 mm scale bar lets the user check that the printer did not rescale the page.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.backends.backend_pdf import PdfPages
from matplotlib.figure import Figure

from puppetcap.capture.dictionaries import get_dictionary
from puppetcap.capture.errors import CaptureError
from puppetcap.io_utils import atomic_path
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


def layout_markers(rig: Rig, paper: str = "a4") -> list[Placement]:
    """Place the rig's markers in rows, largest first, on as many pages as needed."""
    width, height = paper_size(paper)
    items = sorted(
        ((seg.marker_size * 1000.0, seg.marker_id, seg.name) for seg in rig.segments),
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


def marker_pages(rig: Rig, paper: str = "a4") -> list[Figure]:
    """Figures (one per page) of the rig's marker sheet."""
    dictionary = get_dictionary(rig.marker_dictionary)
    placements = layout_markers(rig, paper)
    n_pages = max(p.page for p in placements) + 1
    figures = []
    for page in range(n_pages):
        fig, ax = _page_figure(paper)
        _scale_bar(
            ax,
            paper,
            f"puppetcap markers: rig {rig.name}, dictionary "
            f"{rig.marker_dictionary}, page {page + 1}/{n_pages}",
        )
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
