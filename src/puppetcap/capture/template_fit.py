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


#: :func:`follow_marker_by_template`: a fit whose correlation is below this is not kept
#: (on the virtual studio's blurred markers, fits above 0.9 lie within 1.5 px of the truth
#: in 85 % of cases, those between 0.8 and 0.9 in 27 %).
FOLLOW_MIN_CORRELATION = 0.9
#: :func:`follow_marker_by_template`: markers with fewer pixels per cell than this are not
#: followed.
FOLLOW_MIN_CELL_PX = 2.0
#: :func:`follow_marker_by_template`: a fitted side shorter or longer than this factor of
#: the predicted one is not kept.
FOLLOW_SIDE_RATIO = 1.4
#: :func:`follow_marker_by_template`: a fitted quad whose shortest side is below this
#: fraction of its longest is not kept: a marker turned that far from the camera (about
#: 60 degrees) gives a pose too uncertain to follow on (the detector still reads it when
#: it is sharp).
FOLLOW_MIN_ASPECT = 0.5
#: :func:`follow_marker_by_template`: where the smeared pattern's best translation scores
#: below this normalised cross-correlation, ECC is not run (on the run clip of
#: ``docs/multiview.md`` every kept fit scored 0.46 or more, 98 % of them 0.58 or more;
#: a quarter of the fits not kept scored below 0.4).
FOLLOW_MIN_NCC = 0.4
_FOLLOW_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 1e-5)


def follow_marker_by_template(
    gray: NDArray[np.uint8],
    predicted: FloatArray,
    dictionary_name: str,
    marker_id: int,
    *,
    reach_px: float,
    smear_px: FloatArray | None = None,
    min_correlation: float = FOLLOW_MIN_CORRELATION,
) -> tuple[FloatArray | None, float]:
    """Find a tracked marker the detector missed by aligning its pattern near a prediction.

    A marker that moves fast is smeared by the exposure: its black border and cells bleed
    into each other and the detector can no longer read it, yet the smear still
    correlates with the marker's own pattern smeared the same way. The pattern (with its
    white margin) is drawn where the prediction puts it, averaged along ``smear_px`` (the
    marker's motion in the image while the shutter is open), and found in a crop of the
    image around the prediction (``reach_px`` beyond it): first the best translation by
    normalised cross-correlation (:func:`cv2.matchTemplate`), then ECC
    (:func:`cv2.findTransformECC`) by an affine map and a full homography. The corners
    are where the homography maps the pattern's, i.e. the marker in the middle of the
    exposure. ECC is not run where the best translation's normalised cross-correlation is
    below :data:`FOLLOW_MIN_NCC`. The fit is kept if ECC's correlation reaches
    ``min_correlation``, the quad keeps the prediction's orientation and is convex, its
    shortest side is at least :data:`FOLLOW_MIN_ASPECT` of its longest, its sides are
    within :data:`FOLLOW_SIDE_RATIO` of the predicted ones and its centre within
    ``reach_px`` of the predicted centre.

    Parameters
    ----------
    gray : ndarray, shape (height, width), uint8
    predicted : ndarray, shape (4, 2), pixels, ArUco order
        Where the marker is expected (e.g. last frame's corners moved by their velocity).
    dictionary_name : str
    marker_id : int
    reach_px : float, pixels
        How far from the prediction the marker may be.
    smear_px : ndarray, shape (2,), pixels, optional
        The marker's image motion during the exposure; None or under a pixel: no smear.
    min_correlation : float

    Returns
    -------
    corners : ndarray, shape (4, 2), pixels, or None
        The aligned corners; None if the fit was not kept.
    correlation : float
        ECC's correlation coefficient (0 when ECC did not converge).
    """
    start = np.asarray(predicted, np.float64).reshape(4, 2)
    if not np.isfinite(start).all():
        return None, 0.0
    cells = get_dictionary(dictionary_name).markerSize + 2
    sides = np.linalg.norm(start - np.roll(start, -1, axis=0), axis=1)
    cell_px = float(sides.mean()) / cells
    if cell_px < FOLLOW_MIN_CELL_PX:
        return None, 0.0
    low_px, high_px = CELL_PX_RANGE
    template, square = _template(
        dictionary_name, marker_id, int(np.clip(round(cell_px), low_px, high_px))
    )
    height, width = gray.shape
    grow = float(reach_px) + 0.5 * float(sides.max())
    low = np.maximum(np.floor(start.min(axis=0) - grow).astype(int), 0)
    high = np.minimum(np.ceil(start.max(axis=0) + grow).astype(int) + 1, [width, height])
    if np.any(high - low < 2 * GAUSS_WINDOW):
        return None, 0.0
    crop = np.asarray(gray[low[1] : high[1], low[0] : high[0]], np.float32)
    pattern = square.astype(np.float32)
    predicted_map = cv2.getPerspectiveTransform(pattern, (start - low).astype(np.float32))
    if smear_px is not None and float(np.linalg.norm(smear_px)) >= 1.0:
        template = _smeared(template, predicted_map, np.asarray(smear_px, np.float64))
    found = _best_translation(template, crop, predicted_map)
    if found is None or found[1] < FOLLOW_MIN_NCC:
        return None, 0.0
    shift = found[0]
    local = (start - low + shift).astype(np.float32)
    homography = cv2.getPerspectiveTransform(pattern, local)
    first = cv2.getAffineTransform(pattern[:3], local[:3]).astype(np.float32)
    try:
        # OpenCV's type stubs lack the form with no mask (None) and a Gaussian window
        _, affine = cv2.findTransformECC(  # type: ignore[call-overload]
            template, crop, first, cv2.MOTION_AFFINE, _FOLLOW_CRITERIA, None, GAUSS_WINDOW
        )
        # the affine stage's correction, applied to the predicted perspective
        correction = _homogeneous(affine) @ np.linalg.inv(_homogeneous(first))
        correlation, homography = cv2.findTransformECC(  # type: ignore[call-overload]
            template,
            crop,
            (correction @ homography).astype(np.float32),
            cv2.MOTION_HOMOGRAPHY,
            _FOLLOW_CRITERIA,
            None,
            GAUSS_WINDOW,
        )
    except (cv2.error, np.linalg.LinAlgError):
        return None, 0.0
    fitted = cv2.perspectiveTransform(square[None], homography.astype(np.float64))[0] + low
    if not np.isfinite(fitted).all() or correlation < min_correlation:
        return None, float(correlation)
    if not _plausible(fitted, start, reach_px):
        return None, float(correlation)
    return fitted, float(correlation)


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """Return the z of the cross product of 2D vectors, row by row."""
    return np.asarray(a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0])


def _plausible(fitted: FloatArray, start: FloatArray, reach_px: float) -> bool:
    """Return whether a followed quad may be kept.

    It must be convex, turn like the prediction, not be seen too obliquely
    (:data:`FOLLOW_MIN_ASPECT`) and be near the prediction in size and place.
    """
    edges = np.roll(fitted, -1, axis=0) - fitted
    start_edges = np.roll(start, -1, axis=0) - start
    turns = np.sign(_cross(edges, np.roll(edges, -1, axis=0)))
    orientation = np.sign(_cross(start_edges[0], start_edges[1]))
    sides = np.linalg.norm(edges, axis=1)
    ratio = sides / np.maximum(np.linalg.norm(start_edges, axis=1), 1e-9)
    shift = float(np.linalg.norm(fitted.mean(axis=0) - start.mean(axis=0)))
    return bool(
        np.all(turns == orientation)
        and sides.min() >= FOLLOW_MIN_ASPECT * sides.max()
        and ratio.min() >= 1.0 / FOLLOW_SIDE_RATIO
        and ratio.max() <= FOLLOW_SIDE_RATIO
        and shift <= reach_px
    )


def _best_translation(
    template: NDArray[np.float32], crop: NDArray[np.float32], template_to_crop: NDArray[Any]
) -> tuple[FloatArray, float] | None:
    """Return the shift (pixels) that best matches the template drawn by ``template_to_crop``.

    Normalised cross-correlation of the drawn template's bounding box over ``crop``; also
    its score there. None if the drawn template does not fit inside the crop.
    """
    h, w = template.shape
    outline = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], np.float64)
    drawn = cv2.perspectiveTransform(outline[None], np.asarray(template_to_crop, np.float64))[0]
    low = np.floor(drawn.min(axis=0)).astype(int)
    high = np.ceil(drawn.max(axis=0)).astype(int) + 1
    size = high - low
    if np.any(size < 4) or np.any(size >= crop.shape[::-1]):
        return None
    to_patch = np.array([[1.0, 0.0, -low[0]], [0.0, 1.0, -low[1]], [0.0, 0.0, 1.0]])
    patch = cv2.warpPerspective(
        template,
        to_patch @ np.asarray(template_to_crop, np.float64),
        (int(size[0]), int(size[1])),
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    )
    scores = cv2.matchTemplate(crop, patch, cv2.TM_CCOEFF_NORMED)
    _, score, _, best = cv2.minMaxLoc(scores)
    return np.array(best, np.float64) - low, float(score)


def _homogeneous(affine: NDArray[Any]) -> FloatArray:
    """Return a 2x3 affine map as a 3x3 matrix."""
    return np.vstack([np.asarray(affine, np.float64), [0.0, 0.0, 1.0]])


def _smeared(
    template: NDArray[np.float32], template_to_image: NDArray[Any], smear_px: FloatArray
) -> NDArray[np.float32]:
    """Return the template as the camera sees it moving by ``smear_px`` while exposed.

    The image motion is taken into the template's frame by the local linear part of
    ``template_to_image`` at the template's centre, and the template is averaged along it
    (a box blur, as a shutter open at constant speed gives).
    """
    h = np.asarray(template_to_image, np.float64)
    height, width = template.shape
    centre = np.array([(width - 1) / 2.0, (height - 1) / 2.0])
    points = np.array([centre, centre + [1.0, 0.0], centre + [0.0, 1.0]])
    mapped = cv2.perspectiveTransform(points[None], h)[0]
    jacobian = np.stack([mapped[1] - mapped[0], mapped[2] - mapped[0]], axis=1)
    try:
        motion = np.linalg.solve(jacobian, smear_px)
    except np.linalg.LinAlgError:
        return template
    length = float(np.linalg.norm(motion))
    steps = max(2, int(np.ceil(length)) + 1)
    out = np.zeros_like(template)
    for f in np.linspace(-0.5, 0.5, steps):
        shift = np.array([[1.0, 0.0, f * motion[0]], [0.0, 1.0, f * motion[1]]], np.float32)
        out += np.asarray(
            cv2.warpAffine(
                template,
                shift,
                (width, height),
                flags=cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_REPLICATE,
            ),
            np.float32,
        )
    return np.asarray(out / steps, np.float32)
