"""Square-marker detection with sub-pixel corners refined by fitting the marker's edges.

Candidates and ids come from OpenCV's ``cv2.aruco.ArucoDetector`` (contour pipeline, tuned
for small markers). Its corners are then refined by fitting a straight line to each of the
four black-to-white edges, located to sub-pixel accuracy along the edge normal, and
intersecting neighbouring lines (:func:`refine_corners_by_edges_batch`, two passes). This
gives the same corners as the AprilTag library's edge fit (well under a pixel on real
photos) while keeping the contour pipeline's recall.

The edge fit is one numba-compiled kernel for all markers of an image (bilinear sampling,
profile smoothing and peak search, robust line fits and intersections, no per-edge
Python). It gives the corners of the NumPy formulation it replaced (one ``cv2.remap``,
SciPy smoothing and ``np.linalg`` per edge, kept in ``tests/test_corner_refine.py`` as the
reference) within 1e-6 px on the shared photos, many times faster (figures in
``docs/measurements.md``). The kernel is compiled on first use and cached on disk
(``cache=True``).

Image coordinates: OpenCV's (pixel centres at integers). Corner order: ArUco's, the
marker image's top-left, top-right, bottom-right, bottom-left. See :mod:`puppetcap.capture`.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import cv2
import numba
import numpy as np
from numpy.typing import NDArray

from puppetcap.capture.dictionaries import get_dictionary
from puppetcap.capture.errors import CaptureError

FloatArray = NDArray[np.float64]

_PROFILE_STEP = 0.25
_PROFILE_KERNEL = np.exp(-0.5 * (np.arange(-4, 5) * _PROFILE_STEP / 0.6) ** 2)
_PROFILE_KERNEL /= _PROFILE_KERNEL.sum()
#: Most samples along one edge, and across it (a reach of at most 4 px in 0.25 px steps).
_MAX_ALONG = 40
_MAX_ACROSS = 33
#: Corners farther than this from the origin (pixels) are left as given.
_MAX_COORDINATE = 1e7


@dataclass(frozen=True, eq=False)
class MarkerDetection:
    """One marker seen in one image.

    Attributes
    ----------
    marker_id : int
        Index of the marker in its dictionary.
    corners : ndarray, shape (4, 2), pixels
        Corners in ArUco order (the marker image's top-left, top-right, bottom-right,
        bottom-left), at the outer edge of the black border.
    """

    marker_id: int
    corners: FloatArray

    @functools.cached_property
    def centre(self) -> FloatArray:
        """Mean of the corners, shape (2,), pixels."""
        return self.corners.mean(axis=0)

    @functools.cached_property
    def side_px(self) -> float:
        """Mean side length in pixels."""
        return float(
            np.linalg.norm(self.corners - np.roll(self.corners, -1, axis=0), axis=1).mean()
        )


def as_gray(image: NDArray[Any]) -> NDArray[Any]:
    """Return a single-channel 8-bit view of ``image`` (BGR or grey), shape (height, width)."""
    if image.ndim == 2:
        return image
    if image.ndim == 3 and image.shape[2] == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if image.ndim == 3 and image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2GRAY)
    raise CaptureError(f"expected a grey or BGR image, got an array of shape {image.shape}")


def detector_parameters() -> cv2.aruco.DetectorParameters:
    """OpenCV detector parameters tuned for small markers (>= about 12 px a side).

    Corner refinement is left to :func:`refine_corners_by_edges_batch`.
    """
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE
    params.minMarkerPerimeterRate = 0.01
    params.adaptiveThreshWinSizeMin = 3
    params.adaptiveThreshWinSizeMax = 53
    params.adaptiveThreshWinSizeStep = 10
    params.perspectiveRemovePixelPerCell = 8
    return params


def tracking_parameters() -> cv2.aruco.DetectorParameters:
    """OpenCV's default parameters (three threshold windows) without corner refinement.

    For frames where markers are at least about 20 px a side (the virtual studio, a
    webcam at arm's length); the tracker refines corners itself (by default with
    :func:`refine_corners_by_edges_batch`). The bits are read from an 8 px-per-cell
    unwarp (OpenCV: 4): on webcam frames of a moving puppet (blur, JPEG) it reads about
    twice as many markers at no extra time (``docs/puppet.md``).
    """
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE
    params.perspectiveRemovePixelPerCell = 8
    return params


@numba.njit(cache=True, error_model="numpy")
def _median(values: FloatArray, n: int, work: FloatArray) -> float:  # pragma: no cover
    """``np.median(values[:n])`` by insertion sort into ``work`` (n is at most 40)."""
    for i in range(n):
        value = values[i]
        j = i
        while j > 0 and work[j - 1] > value:
            work[j] = work[j - 1]
            j -= 1
        work[j] = value
    half = n // 2
    return work[half] if n % 2 else 0.5 * (work[half - 1] + work[half])


@numba.njit(cache=True, error_model="numpy")
def _bilinear(
    gray: NDArray[Any], x0: int, y0: int, width: int, height: int, x: float, y: float
) -> float:  # pragma: no cover
    """Sample the patch bilinearly at patch coordinates ``(x, y)``.

    Coordinates are rounded to float32, as OpenCV's maps are; the patch is
    ``gray[y0 : y0 + height, x0 : x0 + width]``, border-replicated.
    """
    x = float(np.float32(x))
    y = float(np.float32(y))
    ix = int(np.floor(x))
    iy = int(np.floor(y))
    fx = x - ix
    fy = y - iy
    xa = min(max(ix, 0), width - 1) + x0
    xb = min(max(ix + 1, 0), width - 1) + x0
    ya = min(max(iy, 0), height - 1) + y0
    yb = min(max(iy + 1, 0), height - 1) + y0
    top = (1.0 - fx) * gray[ya, xa] + fx * gray[ya, xb]
    bottom = (1.0 - fx) * gray[yb, xa] + fx * gray[yb, xb]
    return (1.0 - fy) * top + fy * bottom


@numba.njit(cache=True, error_model="numpy")
def _fit_edge_line(
    gray: NDArray[Any],
    patch: NDArray[np.int64],
    start: FloatArray,
    end: FloatArray,
    outward: FloatArray,
    reach: float,
    scratch: FloatArray,
    line: FloatArray,
) -> bool:  # pragma: no cover
    """Fit the dark-to-light edge between two corners (patch coordinates).

    ``patch`` is (x0, y0, width, height) of the patch in ``gray``; ``scratch`` is
    (4, _MAX_ALONG, _MAX_ACROSS) work space. On success writes the line's point and unit
    normal into ``line`` (4,) and returns True.
    """
    x0, y0, width, height = patch[0], patch[1], patch[2], patch[3]
    dx, dy = end[0] - start[0], end[1] - start[1]
    length = np.sqrt(dx * dx + dy * dy)
    n_along = int(min(max(length / 1.5, 6.0), float(_MAX_ALONG)))
    # np.arange(-reach, reach + 1e-9, step) and np.linspace(0.15, 0.85, n_along), exactly
    n_across = int(np.ceil(((reach + 1e-9) - (-reach)) / _PROFILE_STEP))
    offsets = np.empty(n_across)
    delta = (-reach + _PROFILE_STEP) - (-reach)
    for k in range(n_across):
        offsets[k] = -reach + k * delta
    offsets[0] = -reach
    along_step = (0.85 - 0.15) / (n_along - 1)
    profile, smooth, slope = scratch[0], scratch[1], scratch[2]
    base = np.empty((n_along, 2))
    for j in range(n_along):
        t = j * along_step + 0.15 if j < n_along - 1 else 0.85
        base[j, 0] = start[0] + t * dx
        base[j, 1] = start[1] + t * dy
        for k in range(n_across):
            profile[j, k] = _bilinear(
                gray,
                x0,
                y0,
                width,
                height,
                base[j, 0] + offsets[k] * outward[0],
                base[j, 1] + offsets[k] * outward[1],
            )
    half = len(_PROFILE_KERNEL) // 2
    for j in range(n_along):
        for k in range(n_across):
            total = 0.0
            for t in range(len(_PROFILE_KERNEL)):
                total += _PROFILE_KERNEL[t] * profile[j, min(max(k + t - half, 0), n_across - 1)]
            smooth[j, k] = total
        slope[j, 0] = smooth[j, 1] - smooth[j, 0]
        for k in range(1, n_across - 1):
            slope[j, k] = (smooth[j, k + 1] - smooth[j, k - 1]) / 2.0
        slope[j, n_across - 1] = smooth[j, n_across - 1] - smooth[j, n_across - 2]
    prior = np.empty(n_across)
    for k in range(n_across):
        prior[k] = np.exp(-0.5 * (offsets[k] / (0.6 * reach)) ** 2)
    strength = np.empty(n_along)
    edge_offset = np.empty(n_along)
    for j in range(n_along):
        best = 1
        for k in range(2, n_across - 1):
            if slope[j, k] * prior[k] > slope[j, best] * prior[best]:
                best = k
        a, b, c = slope[j, best - 1], slope[j, best], slope[j, best + 1]
        denom = a - 2.0 * b + c
        shift = 0.5 * (a - c) / denom if abs(denom) > 1e-12 else 0.0
        strength[j] = b
        edge_offset[j] = offsets[best] + min(max(shift, -1.0), 1.0) * _PROFILE_STEP
    work = np.empty(n_along)
    threshold = 0.25 * max(_median(strength, n_along, work), 1e-6)
    points = scratch[3, :, :2]
    weights = scratch[3, :, 2]
    n_points = 0
    for j in range(n_along):
        if strength[j] > threshold:
            points[n_points, 0] = base[j, 0] + edge_offset[j] * outward[0]
            points[n_points, 1] = base[j, 1] + edge_offset[j] * outward[1]
            weights[n_points] = strength[j]
            n_points += 1
    if n_points < 4:
        return False
    residual = np.empty(n_along)
    for _ in range(2):
        total = cx = cy = 0.0
        for j in range(n_points):
            total += weights[j]
            cx += weights[j] * points[j, 0]
            cy += weights[j] * points[j, 1]
        cx /= total
        cy /= total
        sxx = sxy = syy = 0.0
        for j in range(n_points):
            ex, ey = points[j, 0] - cx, points[j, 1] - cy
            sxx += weights[j] * ex * ex
            sxy += weights[j] * ex * ey
            syy += weights[j] * ey * ey
        # unit eigenvector of the smaller eigenvalue of [[sxx, sxy], [sxy, syy]]
        small = 0.5 * (sxx + syy) - np.sqrt((0.5 * (sxx - syy)) ** 2 + sxy * sxy)
        ax, ay = sxy, small - sxx
        bx, by = small - syy, sxy
        if ax * ax + ay * ay >= bx * bx + by * by:
            nx, ny = ax, ay
        else:
            nx, ny = bx, by
        norm = np.sqrt(nx * nx + ny * ny)
        if norm > 0.0:
            nx, ny = nx / norm, ny / norm
        elif sxx <= syy:
            nx, ny = 1.0, 0.0
        else:
            nx, ny = 0.0, 1.0
        for j in range(n_points):
            residual[j] = abs((points[j, 0] - cx) * nx + (points[j, 1] - cy) * ny)
        limit = max(3.0 * _median(residual, n_points, work), 0.3)
        kept = 0
        for j in range(n_points):
            if residual[j] <= limit:
                kept += 1
        if kept < 4 or kept == n_points:
            break
        kept = 0
        for j in range(n_points):
            if residual[j] <= limit:
                points[kept, 0], points[kept, 1] = points[j, 0], points[j, 1]
                weights[kept] = weights[j]
                kept += 1
        n_points = kept
    line[0], line[1], line[2], line[3] = cx, cy, nx, ny
    return True


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _refine_by_edges_kernel(
    gray: NDArray[Any], corners: FloatArray
) -> FloatArray:  # pragma: no cover
    """:func:`refine_corners_by_edges_batch` on C-contiguous ``gray`` and ``corners``."""
    height, width = gray.shape
    out = corners.copy()
    scratch = np.empty((4, _MAX_ALONG, _MAX_ACROSS))
    lines = np.empty((4, 4))
    fitted = np.zeros(4, dtype=np.bool_)
    patch = np.empty(4, dtype=np.int64)
    outward = np.empty(2)
    for m in range(corners.shape[0]):
        quad = corners[m]
        side = np.inf
        min_x = min_y = np.inf
        max_x = max_y = -np.inf
        usable = True
        for i in range(4):
            j = (i + 1) % 4
            side = min(
                side, np.sqrt((quad[j, 0] - quad[i, 0]) ** 2 + (quad[j, 1] - quad[i, 1]) ** 2)
            )
            x, y = quad[i, 0], quad[i, 1]
            usable = usable and abs(x) <= _MAX_COORDINATE and abs(y) <= _MAX_COORDINATE
            min_x, max_x = min(min_x, x), max(max_x, x)
            min_y, max_y = min(min_y, y), max(max_y, y)
        if not usable:
            continue
        # the patch gray[y0 : y1 + 1, x0 : x1 + 1] (Python slicing) around the corners
        low_x = max(int(np.floor(min_x - 8.0)), 0)
        low_y = max(int(np.floor(min_y - 8.0)), 0)
        stop_x = int(np.ceil(max_x + 8.0)) + 1
        stop_y = int(np.ceil(max_y + 8.0)) + 1
        stop_x = min(max(stop_x + width if stop_x < 0 else stop_x, 0), width)
        stop_y = min(max(stop_y + height if stop_y < 0 else stop_y, 0), height)
        patch[0], patch[1] = low_x, low_y
        patch[2], patch[3] = stop_x - min(low_x, width), stop_y - min(low_y, height)
        if patch[2] <= 0 or patch[3] <= 0:
            continue
        refined = np.empty((4, 2))
        centroid_x = centroid_y = 0.0
        for i in range(4):
            refined[i, 0], refined[i, 1] = quad[i, 0] - low_x, quad[i, 1] - low_y
            centroid_x += refined[i, 0]
            centroid_y += refined[i, 1]
        centroid_x /= 4.0
        centroid_y /= 4.0
        for reach in (min(max(0.12 * side, 1.5), 4.0), 1.25):
            for i in range(4):
                start, end = refined[i], refined[(i + 1) % 4]
                dx, dy = end[0] - start[0], end[1] - start[1]
                length = max(np.sqrt(dx * dx + dy * dy), 1e-9)
                outward[0], outward[1] = dy / length, -dx / length
                mid_x = 0.5 * (start[0] + end[0]) - centroid_x
                mid_y = 0.5 * (start[1] + end[1]) - centroid_y
                if outward[0] * mid_x + outward[1] * mid_y < 0:
                    outward[0], outward[1] = -outward[0], -outward[1]
                fitted[i] = _fit_edge_line(
                    gray, patch, start, end, outward, reach, scratch, lines[i]
                )
            new = refined.copy()
            for i in range(4):
                h = (i - 1) % 4
                if not (fitted[h] and fitted[i]):
                    continue
                a0, a1, b0, b1 = lines[h, 2], lines[h, 3], lines[i, 2], lines[i, 3]
                det = a0 * b1 - a1 * b0
                if abs(det) < 1e-3:
                    continue
                ra = a0 * lines[h, 0] + a1 * lines[h, 1]
                rb = b0 * lines[i, 0] + b1 * lines[i, 1]
                px, py = (ra * b1 - a1 * rb) / det, (a0 * rb - ra * b0) / det
                if np.sqrt((px - refined[i, 0]) ** 2 + (py - refined[i, 1]) ** 2) < 0.5 * side:
                    new[i, 0], new[i, 1] = px, py
            refined = new
        for i in range(4):
            out[m, i, 0], out[m, i, 1] = refined[i, 0] + low_x, refined[i, 1] + low_y
    return out


def refine_corners_by_edges_batch(gray: NDArray[Any], corners: FloatArray) -> FloatArray:
    """Refine markers' corners by line fits to their four outer edges (compiled, batched).

    For each marker, in a patch reaching 8 px beyond its corners (border replicated): for
    each edge, intensity profiles along the outward normal at points spread over the
    middle 70 % of the edge (0.25 px steps, reach ``clip(0.12 * side, 1.5, 4)`` px),
    smoothed (Gaussian, sigma 0.6 px), differentiated; the steepest dark-to-light rise
    per profile (parabolic peak, weighted towards the current edge) gives an edge point;
    a weighted total-least-squares line through the strong points, refit once without
    outliers; neighbouring lines are intersected. A second pass with a 1.25 px reach
    starts from the first pass's corners. A corner keeps its previous value where either
    edge could not be fit (fewer than 4 strong points), the lines are nearly parallel, or
    the intersection is more than half the shortest side away.

    Parameters
    ----------
    gray : ndarray, shape (height, width), uint8
        Other dtypes are read as float32.
    corners : ndarray, shape (n, 4, 2), pixels
        Approximate corners (within about 2 px), in order around each marker.

    Returns
    -------
    ndarray, shape (n, 4, 2), pixels
        Refined corners in the same order; a marker's input corners where its patch is
        empty (outside the image) or its corners are not finite.
    """
    gray = np.asarray(gray)
    if gray.ndim != 2:
        raise CaptureError(f"expected a grey image, got an array of shape {gray.shape}")
    quads = np.asarray(corners, dtype=np.float64)
    if quads.ndim != 3 or quads.shape[1:] != (4, 2):
        raise CaptureError(f"expected corners of shape (n, 4, 2), got {quads.shape}")
    if gray.dtype != np.uint8:
        gray = gray.astype(np.float32)
    return _refine_by_edges_kernel(np.ascontiguousarray(gray), np.ascontiguousarray(quads))


def refine_corners_by_edges(gray: NDArray[Any], corners: FloatArray) -> FloatArray:
    """Refine one marker's corners by line fits to its four outer edges.

    :func:`refine_corners_by_edges_batch` for a single marker.

    Parameters
    ----------
    gray : ndarray, shape (height, width), uint8
    corners : ndarray, shape (4, 2), pixels
        Approximate corners (within about 2 px), in order around the marker.

    Returns
    -------
    ndarray, shape (4, 2), pixels
        Refined corners in the same order; the input corners where an edge could not be fit.
    """
    quad = np.asarray(corners, dtype=np.float64)
    if quad.shape != (4, 2):
        raise CaptureError(f"expected corners of shape (4, 2), got {quad.shape}")
    return refine_corners_by_edges_batch(gray, quad[None])[0]


def code_distance(
    gray: NDArray[Any], corners: FloatArray, dictionary_name: str, marker_id: int
) -> int:
    """Bit errors between the image inside ``corners`` and marker ``marker_id``'s code.

    The marker is resampled to its cell grid (border + code), each cell's centre is read
    and thresholded (Otsu over the cell means). The count is the number of border cells
    that are not black plus the number of code cells that differ from the dictionary
    (rotation as given by the corner order). A real marker seen clearly gives 0 or 1;
    this is a stricter test than the detector's error-correcting decode.

    Parameters
    ----------
    gray : ndarray, shape (height, width), uint8
    corners : ndarray, shape (4, 2), pixels, ArUco order
    dictionary_name : str
    marker_id : int

    Returns
    -------
    int
    """
    dictionary = get_dictionary(dictionary_name)
    bits = dictionary.markerSize
    cells = bits + 2
    cell_px = 8
    size = cells * cell_px
    target = np.array([[0, 0], [size, 0], [size, size], [0, size]], dtype=np.float32) - 0.5
    homography = cv2.getPerspectiveTransform(np.asarray(corners, dtype=np.float32), target)
    warped = cv2.warpPerspective(gray, homography, (size, size), flags=cv2.INTER_LINEAR)
    margin = cell_px // 4
    blocks = warped.reshape(cells, cell_px, cells, cell_px)[:, margin:-margin, :, margin:-margin]
    means = blocks.mean(axis=(1, 3)).astype(np.float32)
    threshold, _ = cv2.threshold(
        means.reshape(-1, 1).clip(0, 255).astype(np.uint8), 0, 255, cv2.THRESH_OTSU
    )
    white = means > threshold
    border = np.ones_like(white)
    border[1:-1, 1:-1] = False
    expected = cv2.aruco.Dictionary.getBitsFromByteList(
        dictionary.bytesList[marker_id : marker_id + 1], bits
    ).astype(bool)
    return int(white[border].sum() + (white[1:-1, 1:-1] != expected).sum())


def _apriltag_parameters() -> cv2.aruco.DetectorParameters:
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_APRILTAG
    params.minMarkerPerimeterRate = 0.01
    params.perspectiveRemovePixelPerCell = 8
    return params


def _refine_by_apriltag_fit(
    detector: cv2.aruco.ArucoDetector, gray: NDArray[Any], corners: FloatArray, marker_id: int
) -> FloatArray | None:
    """Corners from OpenCV's AprilTag quad fit run on a crop around a known marker.

    The AprilTag code reports corners with pixel *corners* at integer coordinates; they
    are shifted by -0.5 px to OpenCV's pixel-centre convention. Returns None when the
    fit does not find the same marker at the same place.
    """
    side = float(np.linalg.norm(corners - np.roll(corners, -1, axis=0), axis=1).mean())
    margin = max(10.0, 0.5 * side)
    x0, y0 = np.maximum(np.floor(corners.min(axis=0) - margin), 0).astype(int)
    x1, y1 = np.ceil(corners.max(axis=0) + margin).astype(int)
    crop = gray[y0 : y1 + 1, x0 : x1 + 1]
    for scale in (1, 2):
        scaled = (
            crop
            if scale == 1
            else cv2.resize(crop, None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC)
        )
        quads, ids, _ = detector.detectMarkers(scaled)
        if ids is None:
            continue
        for quad_id, quad in zip(ids.ravel(), quads, strict=True):
            points = quad.reshape(4, 2).astype(np.float64) / scale - 0.5 + np.array([x0, y0])
            if int(quad_id) == marker_id and np.abs(points - corners).max() < max(3.0, 0.15 * side):
                return points
    return None


def _upsampled_to_original(corners: FloatArray, factor: int) -> FloatArray:
    """Map pixel-centre coordinates in an image resized by ``factor`` back to the original."""
    return (corners + 0.5) / factor - 0.5


class MarkerDetector:
    """Find markers of one dictionary in images.

    Parameters
    ----------
    dictionary_name : str
        OpenCV name, e.g. ``"apriltag_36h11"`` or ``"4x4_50"``.
    refine : {"apriltag", "edges", "none"}
        Corner refinement: ``"apriltag"`` runs OpenCV's AprilTag quad fit on a crop
        around each marker and falls back to :func:`refine_corners_by_edges_batch`; ``"edges"``
        is the edge fit alone (faster; used by tracking); ``"none"`` keeps OpenCV's
        contour corners.
    parameters : cv2.aruco.DetectorParameters, optional
        OpenCV parameters (default :func:`detector_parameters`; tracking uses
        :func:`tracking_parameters` with ``refine="none"`` and refines the corners
        itself).
    upsample : int
        Detect on the image enlarged this many times (cubic), which finds markers down to
        about 12 px a side in small photos; corners are mapped back and refined at the
        original resolution.
    """

    def __init__(
        self,
        dictionary_name: str,
        *,
        refine: str = "apriltag",
        upsample: int = 1,
        parameters: cv2.aruco.DetectorParameters | None = None,
    ) -> None:
        if refine not in ("apriltag", "edges", "none"):
            raise CaptureError(
                f"corner refinement must be apriltag, edges or none, got {refine!r}", token=refine
            )
        if upsample < 1:
            raise CaptureError(f"upsample must be >= 1, got {upsample}", token=str(upsample))
        self.dictionary_name = dictionary_name
        self.refine = refine
        self.upsample = int(upsample)
        dictionary = get_dictionary(dictionary_name)
        self._detector = cv2.aruco.ArucoDetector(
            dictionary, parameters if parameters is not None else detector_parameters()
        )
        self._apriltag = cv2.aruco.ArucoDetector(dictionary, _apriltag_parameters())

    def detect(
        self, image: NDArray[Any], *, offset: tuple[int, int] = (0, 0)
    ) -> list[MarkerDetection]:
        """Markers found in ``image``.

        Parameters
        ----------
        image : ndarray, shape (height, width) or (height, width, 3), uint8
            Grey or BGR.
        offset : (int, int), pixels
            Added to every corner (x, y): pass a crop's top-left to get full-image corners.

        Returns
        -------
        list of MarkerDetection
            Sorted by marker id, then by x.
        """
        gray = as_gray(image)
        search = gray
        if self.upsample > 1:
            search = cv2.resize(
                gray, None, fx=self.upsample, fy=self.upsample, interpolation=cv2.INTER_CUBIC
            )
        corners, ids, _ = self._detector.detectMarkers(search)
        if ids is None:
            return []
        marker_ids = ids.ravel().astype(int)
        points = _upsampled_to_original(
            np.asarray(corners, np.float64).reshape(-1, 4, 2), self.upsample
        )
        by_edges = np.full(len(points), self.refine != "none")
        if self.refine == "apriltag":
            for k, marker_id in enumerate(marker_ids):
                fitted = _refine_by_apriltag_fit(self._apriltag, gray, points[k], int(marker_id))
                if fitted is not None:
                    points[k] = fitted
                    by_edges[k] = False
        if by_edges.any():
            points[by_edges] = refine_corners_by_edges_batch(gray, points[by_edges])
        points += np.asarray(offset, float)
        found = [MarkerDetection(int(i), p.copy()) for i, p in zip(marker_ids, points, strict=True)]
        found.sort(key=lambda d: (d.marker_id, float(d.corners[:, 0].mean())))
        return found
