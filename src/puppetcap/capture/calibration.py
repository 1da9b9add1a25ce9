"""Camera calibration from views of the ChArUco board (:func:`sheets.charuco_board`).

Each view's ChArUco corners are found with ``cv2.aruco.CharucoDetector``; views with
fewer than :data:`MIN_CORNERS_PER_VIEW` corners are skipped. The result is refused, with a
reason, when there are fewer than :data:`MIN_VIEWS` usable views, when no view tilts the
board by at least :data:`MIN_TILT_DEG` (face-on views cannot separate focal length from
distance), or when the RMS reprojection error exceeds :data:`MAX_RMS_PX`.

Two cameras (:func:`calibrate_stereo`): each camera is calibrated from its own views as
above, then their relative pose from the views taken at the same moment (the i-th image
of each folder) in which both see the board: ``cv2.stereoCalibrate`` on the corners both
found, starting from each camera's own intrinsics and refining them with the relative
pose (the common views tie both lenses down better than either camera's views alone).
OpenCV's ``R``, ``T`` map camera-0 coordinates into camera 1 (``camera1_from_camera0``,
metres); :func:`puppetcap.capture.camera.save_stereo` writes
them beside both cameras' intrinsics.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, replace
from typing import Any, cast

import cv2
import numpy as np
from numpy.typing import NDArray

from puppetcap.capture.camera import CameraModel
from puppetcap.capture.detect import as_gray
from puppetcap.capture.errors import CalibrationRefusedError, CaptureError
from puppetcap.capture.sheets import charuco_board

MIN_VIEWS = 8
MIN_CORNERS_PER_VIEW = 8
MIN_TILT_DEG = 20.0
MAX_RMS_PX = 1.0


@dataclass(frozen=True, eq=False)
class CharucoView:
    """The ChArUco corners found in one image.

    Attributes
    ----------
    corner_ids : ndarray, shape (n,), int
        Ids of the board's inner corners found.
    image_points : ndarray, shape (n, 2), float32, pixels
        Where they are in the image.
    object_points : ndarray, shape (n, 3), float32, metres
        Where they are on the board (z = 0).
    size : tuple of int
        (width, height) of the image, pixels.
    """

    corner_ids: NDArray[np.int32]
    image_points: NDArray[np.float32]
    object_points: NDArray[np.float32]
    size: tuple[int, int]


@dataclass(frozen=True, eq=False)
class CalibrationResult:
    """A calibration and how it was obtained.

    Attributes
    ----------
    camera : CameraModel
    rms_px : float
        RMS reprojection error, pixels.
    views_used : int
    views_total : int
    max_tilt_deg : float
        Largest angle between the board's normal and the camera's axis over the views.
    view_errors_px : tuple of float
        RMS reprojection error of each view used, pixels (in the order given).
    """

    camera: CameraModel
    rms_px: float
    views_used: int
    views_total: int
    max_tilt_deg: float
    view_errors_px: tuple[float, ...] = ()


def detect_charuco(image: NDArray[Any]) -> CharucoView | None:
    """Find the ChArUco board's corners in one image.

    Parameters
    ----------
    image : ndarray, shape (height, width[, 3]), uint8

    Returns
    -------
    CharucoView or None
        None when fewer than :data:`MIN_CORNERS_PER_VIEW` corners are found.
    """
    board = charuco_board()
    gray = as_gray(image)
    corners, ids, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(gray)
    if ids is None or len(ids) < MIN_CORNERS_PER_VIEW:
        return None
    obj, img = cast(Any, board).matchImagePoints(corners, ids)
    return CharucoView(
        np.asarray(ids, np.int32).ravel(),
        np.asarray(img, np.float32).reshape(-1, 2),
        np.asarray(obj, np.float32).reshape(-1, 3),
        (gray.shape[1], gray.shape[0]),
    )


def calibrate_from_views(views: list[CharucoView], total: int | None = None) -> CalibrationResult:
    """Calibrate from the corners of several views of the ChArUco board.

    Parameters
    ----------
    views : list of CharucoView
        All from images of the same size.
    total : int, optional
        How many images were looked at (for the message; default ``len(views)``).

    Returns
    -------
    CalibrationResult

    Raises
    ------
    CalibrationRefusedError
        Too few views, too little tilt, or a high reprojection error.
    CaptureError
        Views of different sizes.
    """
    total = len(views) if total is None else total
    if len(views) < MIN_VIEWS:
        raise CalibrationRefusedError(
            f"too few views: {len(views)} of {total} show the ChArUco board with at least "
            f"{MIN_CORNERS_PER_VIEW} corners; need {MIN_VIEWS} "
            "(move and tilt the board between views)"
        )
    size = views[0].size
    for view in views:
        if view.size != size:
            raise CaptureError(
                f"all views must have the same size; got {view.size[0]}x{view.size[1]} "
                f"after {size[0]}x{size[1]}"
            )
    object_points = [v.object_points.reshape(-1, 1, 3) for v in views]
    image_points = [v.image_points.reshape(-1, 1, 2) for v in views]
    rms, matrix, dist, rvecs, _, _, _, per_view = cast(Any, cv2).calibrateCameraExtended(
        object_points, image_points, size, None, None
    )
    tilts = [float(np.degrees(np.arccos(abs(cv2.Rodrigues(r)[0][2, 2])))) for r in rvecs]
    max_tilt = max(tilts)
    if max_tilt < MIN_TILT_DEG:
        raise CalibrationRefusedError(
            f"too little tilt: the board faces the camera within {max_tilt:.0f} degrees in "
            f"every view; tilt it by {MIN_TILT_DEG:.0f}-45 degrees in several views so the "
            "focal length can be measured"
        )
    if rms > MAX_RMS_PX:
        raise CalibrationRefusedError(
            f"reprojection error {rms:.2f} px is above {MAX_RMS_PX:.1f} px: blurred or "
            "bent board, or mixed cameras; retake sharper views of a flat board"
        )
    camera = CameraModel(matrix, dist.ravel(), size[0], size[1], reprojection_error=float(rms))
    errors = tuple(float(e) for e in np.asarray(per_view).ravel())
    return CalibrationResult(camera, float(rms), len(views), total, max_tilt, errors)


def calibrate_from_images(images: Iterable[NDArray[Any]]) -> CalibrationResult:
    """Calibrate from images of the ChArUco board.

    Parameters
    ----------
    images : iterable of ndarray, shape (height, width[, 3]), uint8
        All the same size.

    Returns
    -------
    CalibrationResult

    Raises
    ------
    CalibrationRefusedError
        Too few usable views, too little tilt, or a high reprojection error.
    """
    views: list[CharucoView] = []
    size: tuple[int, int] | None = None
    total = 0
    for image in images:
        total += 1
        shape = (image.shape[1], image.shape[0])
        if size is None:
            size = shape
        elif size != shape:
            raise CaptureError(
                f"all views must have the same size; got {shape[0]}x{shape[1]} "
                f"after {size[0]}x{size[1]}"
            )
        view = detect_charuco(image)
        if view is not None:
            views.append(view)
    return calibrate_from_views(views, total)


def provisional_view_errors(views: list[CharucoView]) -> tuple[float, ...] | None:
    """Each view's RMS reprojection error under a calibration from all views, pixels.

    For showing views as they are captured, before :func:`calibrate_from_views` checks the
    result: no thresholds, None while there are fewer than three views (the focal length
    and the principal point are not yet determined) or when OpenCV cannot solve.

    Parameters
    ----------
    views : list of CharucoView
        All from images of the same size.
    """
    if len(views) < 3 or len({v.size for v in views}) != 1:
        return None
    object_points = [v.object_points.reshape(-1, 1, 3) for v in views]
    image_points = [v.image_points.reshape(-1, 1, 2) for v in views]
    try:
        result = cast(Any, cv2).calibrateCameraExtended(
            object_points, image_points, views[0].size, None, None
        )
    except cv2.error:
        return None
    return tuple(float(e) for e in np.asarray(result[7]).ravel())


#: A stereo calibration is refused above this RMS reprojection error (pixels).
MAX_STEREO_RMS_PX = 1.5
#: ... or with fewer views in which both cameras see the board.
MIN_STEREO_PAIRS = 4


@dataclass(frozen=True, eq=False)
class StereoResult:
    """Two cameras and their relative pose.

    Attributes
    ----------
    first, second : CalibrationResult
        Each camera's own calibration.
    camera1_from_camera0 : ndarray, shape (4, 4), metres
        OpenCV's ``R``, ``T``.
    rms_px : float
        RMS reprojection error of the stereo fit, pixels.
    pairs_used : int
        Views in which both cameras saw the board.
    """

    first: CalibrationResult
    second: CalibrationResult
    camera1_from_camera0: NDArray[np.float64]
    rms_px: float
    pairs_used: int


def _board_points(
    detector: cv2.aruco.CharucoDetector, image: NDArray[Any]
) -> tuple[NDArray[Any], NDArray[Any]] | None:
    corners, ids, _, _ = detector.detectBoard(as_gray(image))
    if ids is None or len(ids) < MIN_CORNERS_PER_VIEW:
        return None
    return corners.reshape(-1, 2), ids.ravel()


def calibrate_stereo(
    images_a: Iterable[NDArray[Any]], images_b: Iterable[NDArray[Any]]
) -> StereoResult:
    """Calibrate two cameras and their relative pose from views taken at the same moments.

    Parameters
    ----------
    images_a, images_b : iterable of ndarray, uint8
        The i-th image of each was taken at the same moment (same count).

    Returns
    -------
    StereoResult

    Raises
    ------
    CalibrationRefusedError
        Either camera's calibration refused, too few common views, or a high error.
    CaptureError
        If the two sequences differ in length.
    """
    first_images, second_images = list(images_a), list(images_b)
    if len(first_images) != len(second_images):
        raise CaptureError(
            f"the two cameras' views must pair up: {len(first_images)} and "
            f"{len(second_images)} images"
        )
    first = calibrate_from_images(first_images)
    second = calibrate_from_images(second_images)
    board = charuco_board()
    detector = cv2.aruco.CharucoDetector(board)
    object_points, points_a, points_b = [], [], []
    for image_a, image_b in zip(first_images, second_images, strict=True):
        seen_a, seen_b = _board_points(detector, image_a), _board_points(detector, image_b)
        if seen_a is None or seen_b is None:
            continue
        common, rows_a, rows_b = np.intersect1d(seen_a[1], seen_b[1], return_indices=True)
        if len(common) < MIN_CORNERS_PER_VIEW:
            continue
        chessboard = np.asarray(cast(Any, board).getChessboardCorners(), np.float32)
        object_points.append(chessboard[common].reshape(-1, 1, 3))
        points_a.append(seen_a[0][rows_a].astype(np.float32).reshape(-1, 1, 2))
        points_b.append(seen_b[0][rows_b].astype(np.float32).reshape(-1, 1, 2))
    if len(object_points) < MIN_STEREO_PAIRS:
        raise CalibrationRefusedError(
            f"too few common views: both cameras see the board in {len(object_points)} of "
            f"{len(first_images)} moments; need {MIN_STEREO_PAIRS}"
        )
    a, b = first.camera, second.camera
    rms, matrix_a, dist_a, matrix_b, dist_b, rotation, translation, _, _ = cv2.stereoCalibrate(
        object_points,
        points_a,
        points_b,
        a.camera_matrix,
        a.distortion,
        b.camera_matrix,
        b.distortion,
        (a.width, a.height),
        flags=cv2.CALIB_USE_INTRINSIC_GUESS,
    )
    if rms > MAX_STEREO_RMS_PX:
        raise CalibrationRefusedError(
            f"stereo reprojection error {rms:.2f} px is above {MAX_STEREO_RMS_PX:.1f} px: "
            "were the views really taken at the same moments?"
        )
    pose = np.eye(4)
    pose[:3, :3] = rotation
    pose[:3, 3] = np.asarray(translation, np.float64).ravel()
    refined = [
        replace(
            result,
            camera=replace(
                result.camera,
                camera_matrix=np.asarray(matrix, np.float64),
                distortion=np.asarray(dist, np.float64).ravel(),
            ),
        )
        for result, matrix, dist in ((first, matrix_a, dist_a), (second, matrix_b, dist_b))
    ]
    return StereoResult(refined[0], refined[1], pose, float(rms), len(object_points))
