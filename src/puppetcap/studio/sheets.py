"""The marker-sheet step: a rig at a chosen marker size, its sheet as PDF and previews.

The sheet is :func:`puppetcap.capture.sheets.marker_pages` (true scale, a 100 mm scale
bar); the preview is its first page as PNG; where each marker goes on the puppet is the
virtual studio's render of the puppet at rest with its markers
(:class:`puppetcap.sim.studio.Studio`), and the marker frames in the rig's rest pose,
which the page draws in its 3D view. A size changes every marker in proportion so the
largest is ``size_mm``; the rig keeps its name (the motion database is per rig name).
Lengths in metres in rigs, millimetres at the boundary.
"""

from __future__ import annotations

import dataclasses
import io
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from puppetcap.rig.model import Rig
from puppetcap.studio.errors import StudioError

#: Marker sizes offered (largest marker), millimetres.
MIN_SIZE_MM = 15.0
MAX_SIZE_MM = 120.0
#: Paper sizes accepted.
PAPERS = ("a4", "letter")


def rig_at_size(rig: Rig, size_mm: float | None) -> Rig:
    """Return the rig with every marker scaled so the largest is ``size_mm`` (None: as it is).

    Raises
    ------
    StudioError
        A size outside :data:`MIN_SIZE_MM`-:data:`MAX_SIZE_MM`.
    """
    if size_mm is None:
        return rig
    if not MIN_SIZE_MM <= size_mm <= MAX_SIZE_MM:
        raise StudioError(
            f"size_mm: expected {MIN_SIZE_MM:.0f} to {MAX_SIZE_MM:.0f} mm, got {size_mm:g}",
            token="size_mm",
        )
    largest = max(seg.marker_size for seg in rig.segments)
    scale = size_mm / 1000.0 / largest
    segments = tuple(
        dataclasses.replace(seg, marker_size=seg.marker_size * scale) for seg in rig.segments
    )
    return dataclasses.replace(rig, segments=segments)


def sheet_pdf(rig: Rig, paper: str) -> bytes:
    """Return the rig's marker sheet as PDF bytes (true scale)."""
    from puppetcap.capture.sheets import marker_pages, save_pdf

    _check_paper(paper)
    with tempfile.TemporaryDirectory(prefix="puppetcap-sheet-") as folder:
        path = Path(folder) / "markers.pdf"
        save_pdf(marker_pages(rig, paper), path)
        return path.read_bytes()


def charuco_pdf(paper: str) -> bytes:
    """Return the ChArUco calibration board as PDF bytes (true scale)."""
    from puppetcap.capture.sheets import charuco_page, save_pdf

    _check_paper(paper)
    with tempfile.TemporaryDirectory(prefix="puppetcap-board-") as folder:
        path = Path(folder) / "charuco.pdf"
        save_pdf([charuco_page(paper)[0]], path)
        return path.read_bytes()


def _check_paper(paper: str) -> None:
    if paper not in PAPERS:
        raise StudioError(f"paper: expected a4 or letter, got {paper!r}", token="paper")


def sheet_preview_png(rig: Rig, paper: str, dpi: float = 60.0) -> bytes:
    """Return the sheet's first page as PNG bytes (``dpi`` dots per inch)."""
    import matplotlib.pyplot as plt

    from puppetcap.capture.sheets import marker_pages

    _check_paper(paper)
    figures = marker_pages(rig, paper)
    buffer = io.BytesIO()
    figures[0].savefig(buffer, format="png", dpi=dpi, facecolor="white")
    for fig in figures:
        plt.close(fig)
    return buffer.getvalue()


def placement_png(rig: Rig, size: tuple[int, int] = (480, 480)) -> bytes:
    """Return the puppet at rest with its markers, filmed by the virtual studio, as PNG bytes."""
    import cv2

    from puppetcap.sim.studio import Studio as VirtualStudio
    from puppetcap.sim.studio import StudioSettings

    stage = VirtualStudio.from_joint_angles(
        rig,
        np.zeros((1, rig.n_segments, 3)),
        30.0,
        StudioSettings(width=size[0], height=size[1]),
        stills=True,
    )
    image = next(stage.frames())[0]
    ok, png = cv2.imencode(".png", image)
    if not ok:
        raise StudioError("could not encode the placement picture")
    return png.tobytes()


def marker_placements(rig: Rig) -> dict[str, Any]:
    """Return the puppet at rest: each segment's bone and each marker's place on it.

    Returns
    -------
    dict
        ``segments``: name, ``start`` and ``end`` (metres, the rig's world frame, y up);
        ``markers``: id, segment, size (mm) and ``world_from_marker`` (4x4, row-major).
    """
    from puppetcap.rig.kinematics import rest_pose, segment_points

    world_from_segment = rest_pose(rig)
    starts, ends = segment_points(rig, world_from_segment)
    segments = [
        {
            "name": seg.name,
            "start": np.round(starts[s], 5).tolist(),
            "end": np.round(ends[s], 5).tolist(),
        }
        for s, seg in enumerate(rig.segments)
    ]
    markers = []
    for s, seg in enumerate(rig.segments):
        world_from_marker = world_from_segment[s] @ seg.segment_from_marker
        markers.append(
            {
                "marker_id": seg.marker_id,
                "segment": seg.name,
                "size_mm": round(seg.marker_size * 1000.0, 2),
                "world_from_marker": np.round(world_from_marker, 5).tolist(),
            }
        )
    return {"rig": rig.name, "segments": segments, "markers": markers}
