"""Marker corners by aligning the marker's known image to the photo (ECC, a homography).

An edge fit (:func:`~puppetcap.capture.detect.refine_corners_by_edges_batch`, the AprilTag
library's own) locates a marker's outer border where the intensity rises fastest. On a real
camera that point is biased: the lens blurs linear light, the camera then applies its tone
curve (gamma), and the steepest rise of a blurred, gamma-encoded step lies on its dark side,
so the black square is found shrunk by a fraction of the blur (0.3-0.7 px per corner for a
webcam's 1 px blur; measured on the virtual webcam, :mod:`puppetcap.sim.webcam`).

Here the marker's own pattern, known from its dictionary and id, is aligned to the image
instead: :func:`cv2.findTransformECC` with a full homography, starting from the detected
corners, maximises the correlation between the rendered marker (its black border, code
cells and a white margin of :data:`MARGIN_CELLS` cells, drawn at about the marker's own
pixels per cell, :data:`CELL_PX_RANGE`) and the image. All of the code's
cell edges take part, dark-to-light and light-to-dark alike, so the tone-curve bias of the
two polarities cancels and many more pixels average the noise. The corners are where the
homography maps the template's corners. On the virtual webcam this gives corners within
0.25 px of the truth (edge fit: 0.75 px) and halves the rotation error of the pose
(``benchmarks/bench_detect.py``).

Markers smaller than :data:`MIN_CELL_PX` pixels per cell (the square root of the quad's
area over the cells across) are left as given: there ECC's smoothing blurs the cells into
each other (on the NASA photos' 10-20 px tags it moves corners by up to 1.6 px from the
AprilTag library's).

A fit is kept only if ECC converges with a correlation of at least
:data:`MIN_CORRELATION` and moves no corner by more than :data:`MAX_SHIFT_FRACTION` of the
marker's side (at least 1.5 px); otherwise the given corners stay.

Conventions: :mod:`puppetcap.capture` (ArUco corner order, pixel centres at integers).
"""

from __future__ import annotations

import functools
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from puppetcap.capture.detect import as_gray
from puppetcap.capture.dictionaries import get_dictionary

FloatArray = NDArray[np.float64]

#: Template pixels per marker cell: about the marker's own in the image, within these.
CELL_PX_RANGE = (4, 32)
#: White margin around the black square in the template, in cells (the printed quiet zone).
MARGIN_CELLS = 0.5
#: Gaussian window (pixels) ECC smooths both images with.
GAUSS_WINDOW = 5
#: A fit whose correlation with the template is below this is not kept.
MIN_CORRELATION = 0.6
#: A fit that moves a corner by more than this fraction of the marker side is not kept.
MAX_SHIFT_FRACTION = 0.12
#: Markers with fewer pixels per cell than this are not aligned.
MIN_CELL_PX = 3.0
_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-6)


@functools.cache
def _template(
    dictionary_name: str, marker_id: int, cell_px: int
) -> tuple[NDArray[np.float32], FloatArray]:
    """Draw the marker's template image; also its black square's corners in it (ArUco order)."""
    dictionary = get_dictionary(dictionary_name)
    cells = dictionary.markerSize + 2
    square = cells * cell_px
    fine = cv2.aruco.generateImageMarker(dictionary, marker_id, square * 4, borderBits=1)
    marker = cv2.resize(fine, (square, square), interpolation=cv2.INTER_AREA)
    margin = round(MARGIN_CELLS * cell_px)
    image = np.full((square + 2 * margin, square + 2 * margin), 255.0, np.float32)
    image[margin : margin + square, margin : margin + square] = marker
    low, high = margin - 0.5, margin + square - 0.5
    corners = np.array([[low, low], [high, low], [high, high], [low, high]])
    return image, corners


def refine_corners_by_template(
    image: NDArray[Any], corners: FloatArray, dictionary_name: str, marker_id: int
) -> tuple[FloatArray, float | None]:
    """One marker's corners from the homography that best aligns its pattern to ``image``.

    Parameters
    ----------
    image : ndarray, shape (height, width) or (height, width, 3), uint8
    corners : ndarray, shape (4, 2), pixels, ArUco order
        Starting corners (within about a pixel).
    dictionary_name : str
    marker_id : int

    Returns
    -------
    corners : ndarray, shape (4, 2), pixels
        The aligned corners, or the given ones if the fit was not kept.
    correlation : float or None
        ECC's correlation coefficient of a kept fit, None otherwise (also for markers below
        :data:`MIN_CELL_PX`).
    """
    start = np.asarray(corners, np.float64).reshape(4, 2)
    if not np.isfinite(start).all():
        return start, None
    cells = get_dictionary(dictionary_name).markerSize + 2
    x, y = start[:, 0], start[:, 1]
    area = 0.5 * abs(float(x @ np.roll(y, -1) - y @ np.roll(x, -1)))
    cell_px = np.sqrt(area) / cells
    if cell_px < MIN_CELL_PX:
        return start, None
    low, high = CELL_PX_RANGE
    template, square = _template(
        dictionary_name, marker_id, int(np.clip(round(cell_px), low, high))
    )
    gray = np.asarray(as_gray(image), np.float32)
    warp = cv2.getPerspectiveTransform(square.astype(np.float32), start.astype(np.float32))
    try:
        # OpenCV's type stubs lack the form with no mask (None) and a Gaussian window
        correlation, warp = cv2.findTransformECC(  # type: ignore[call-overload]
            template,
            gray,
            warp.astype(np.float32),
            cv2.MOTION_HOMOGRAPHY,
            _CRITERIA,
            None,
            GAUSS_WINDOW,
        )
    except cv2.error:
        return start, None
    fitted = cv2.perspectiveTransform(square[None], warp.astype(np.float64))[0]
    side = float(np.linalg.norm(start - np.roll(start, -1, axis=0), axis=1).min())
    shift = float(np.linalg.norm(fitted - start, axis=1).max())
    if (
        not np.isfinite(fitted).all()
        or correlation < MIN_CORRELATION
        or shift > max(1.5, MAX_SHIFT_FRACTION * side)
    ):
        return start, None
    return fitted, float(correlation)
