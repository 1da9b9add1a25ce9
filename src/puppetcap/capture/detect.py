"""Square-marker detection with sub-pixel corners refined by fitting the marker's edges.

Candidates and ids come from OpenCV's ``cv2.aruco.ArucoDetector`` (contour pipeline, tuned
for small markers). Its corners are then refined by fitting a straight line to each of the
four black-to-white edges, located to sub-pixel accuracy along the edge normal, and
intersecting neighbouring lines. This gives the same corners as the AprilTag library's
edge fit (well under a pixel on real photos) while keeping the contour pipeline's recall.

Image coordinates: OpenCV's (pixel centres at integers). Corner order: ArUco's, the
marker image's top-left, top-right, bottom-right, bottom-left. See :mod:`puppetcap.capture`.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import convolve1d

from puppetcap.capture.dictionaries import get_dictionary
from puppetcap.capture.errors import CaptureError

FloatArray = NDArray[np.float64]

_PROFILE_STEP = 0.25
_PROFILE_KERNEL = np.exp(-0.5 * (np.arange(-4, 5) * _PROFILE_STEP / 0.6) ** 2)
_PROFILE_KERNEL /= _PROFILE_KERNEL.sum()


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
    """A single-channel 8-bit view of ``image`` (BGR or grey), shape (height, width)."""
    if image.ndim == 2:
        return image
    if image.ndim == 3 and image.shape[2] == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if image.ndim == 3 and image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2GRAY)
    raise CaptureError(f"expected a grey or BGR image, got an array of shape {image.shape}")


def detector_parameters() -> cv2.aruco.DetectorParameters:
    """OpenCV detector parameters tuned for small markers (>= about 12 px a side).

    Corner refinement is left to :func:`refine_corners_by_edges`.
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
    webcam at arm's length); the tracker refines corners itself with ``cornerSubPix``.
    """
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE
    return params


def _sample(gray: NDArray[Any], points: FloatArray) -> FloatArray:
    """Bilinear samples of ``gray`` at ``points`` (..., 2) pixels, border replicated."""
    flat = points.reshape(-1, 2).astype(np.float32)
    values = cv2.remap(
        gray,
        flat[:, 0].reshape(1, -1),
        flat[:, 1].reshape(1, -1),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    )
    return values.reshape(points.shape[:-1]).astype(np.float64)


def _fit_edge_line(
    gray: NDArray[Any], start: FloatArray, end: FloatArray, outward: FloatArray, reach: float
) -> tuple[FloatArray, FloatArray] | None:
    """A line (point, unit normal) through the dark-to-light edge between two corners."""
    length = float(np.linalg.norm(end - start))
    n_along = int(np.clip(length / 1.5, 6, 40))
    along = np.linspace(0.15, 0.85, n_along)
    offsets = np.arange(-reach, reach + 1e-9, _PROFILE_STEP)
    base = start[None, :] + along[:, None] * (end - start)[None, :]
    grid = base[:, None, :] + offsets[None, :, None] * outward[None, None, :]
    profile = _sample(gray, grid)
    smooth = convolve1d(profile, _PROFILE_KERNEL, axis=1, mode="nearest")
    slope = np.gradient(smooth, axis=1)
    prior = np.exp(-0.5 * (offsets / (0.6 * reach)) ** 2)
    best = np.argmax((slope * prior[None, :])[:, 1:-1], axis=1) + 1
    rows = np.arange(n_along)
    y0, y1, y2 = slope[rows, best - 1], slope[rows, best], slope[rows, best + 1]
    denom = y0 - 2 * y1 + y2
    shift = np.where(np.abs(denom) > 1e-12, 0.5 * (y0 - y2) / np.where(denom == 0, 1, denom), 0)
    strength = y1
    keep = strength > 0.25 * max(float(np.median(strength)), 1e-6)
    if keep.sum() < 4:
        return None
    edge_offset = offsets[best] + np.clip(shift, -1, 1) * _PROFILE_STEP
    points = base + edge_offset[:, None] * outward[None, :]
    points, weights = points[keep], strength[keep]
    for _ in range(2):
        centre = (weights[:, None] * points).sum(0) / weights.sum()
        d = points - centre
        cov = (weights[:, None, None] * d[:, :, None] * d[:, None, :]).sum(0)
        _, vectors = np.linalg.eigh(cov)
        normal = vectors[:, 0]
        residual = np.abs(d @ normal)
        inliers = residual <= max(3.0 * float(np.median(residual)), 0.3)
        if inliers.sum() < 4 or inliers.all():
            break
        points, weights = points[inliers], weights[inliers]
    return centre, normal


def refine_corners_by_edges(gray: NDArray[Any], corners: FloatArray) -> FloatArray:
    """Refine a marker's corners by line fits to its four outer edges.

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
    corners = np.asarray(corners, dtype=np.float64)
    side = float(np.linalg.norm(corners - np.roll(corners, -1, axis=0), axis=1).min())
    x0, y0 = np.floor(corners.min(axis=0) - 8).astype(int)
    x1, y1 = np.ceil(corners.max(axis=0) + 8).astype(int)
    x0, y0 = max(x0, 0), max(y0, 0)
    patch = gray[y0 : y1 + 1, x0 : x1 + 1].astype(np.float32)
    if patch.size == 0:
        return corners
    local = corners - np.array([x0, y0], dtype=np.float64)
    centroid = local.mean(axis=0)
    refined = local
    for reach in (float(np.clip(0.12 * side, 1.5, 4.0)), 1.25):
        lines = []
        for i in range(4):
            start, end = refined[i], refined[(i + 1) % 4]
            direction = (end - start) / max(float(np.linalg.norm(end - start)), 1e-9)
            outward = np.array([direction[1], -direction[0]])
            if np.dot(outward, 0.5 * (start + end) - centroid) < 0:
                outward = -outward
            lines.append(_fit_edge_line(patch, start, end, outward, reach))
        new = refined.copy()
        for i in range(4):
            a, b = lines[(i - 1) % 4], lines[i]
            if a is None or b is None:
                continue
            normals = np.stack([a[1], b[1]])
            if abs(np.linalg.det(normals)) < 1e-3:
                continue
            point = np.linalg.solve(normals, np.array([a[1] @ a[0], b[1] @ b[0]]))
            if np.linalg.norm(point - refined[i]) < 0.5 * side:
                new[i] = point
        refined = new
    return refined + np.array([x0, y0], dtype=np.float64)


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
        around each marker and falls back to :func:`refine_corners_by_edges`; ``"edges"``
        is the edge fit alone (faster; used by tracking); ``"none"`` keeps OpenCV's
        contour corners.
    parameters : cv2.aruco.DetectorParameters, optional
        OpenCV parameters (default :func:`detector_parameters`; tracking uses
        :func:`tracking_parameters` with ``refine="none"``, keeping OpenCV's sub-pixel
        corners).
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
        found = []
        if ids is not None:
            for marker_id, quad in zip(ids.ravel(), corners, strict=True):
                points = _upsampled_to_original(
                    quad.reshape(4, 2).astype(np.float64), self.upsample
                )
                refined = None
                if self.refine == "apriltag":
                    refined = _refine_by_apriltag_fit(self._apriltag, gray, points, int(marker_id))
                if refined is None and self.refine != "none":
                    refined = refine_corners_by_edges(gray, points)
                if refined is not None:
                    points = refined
                found.append(MarkerDetection(int(marker_id), points + np.asarray(offset, float)))
        found.sort(key=lambda d: (d.marker_id, float(d.corners[:, 0].mean())))
        return found
