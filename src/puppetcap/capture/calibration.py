"""Camera calibration from views of the ChArUco board (:func:`sheets.charuco_board`).

Each view's ChArUco corners are found with ``cv2.aruco.CharucoDetector``; views with
fewer than :data:`MIN_CORNERS_PER_VIEW` corners are skipped. The result is refused, with a
reason, when there are fewer than :data:`MIN_VIEWS` usable views, when no view tilts the
board by at least :data:`MIN_TILT_DEG` (face-on views cannot separate focal length from
distance), or when the RMS reprojection error exceeds :data:`MAX_RMS_PX`.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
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
    """

    camera: CameraModel
    rms_px: float
    views_used: int
    views_total: int
    max_tilt_deg: float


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
    board = charuco_board()
    detector = cv2.aruco.CharucoDetector(board)
    object_points, image_points = [], []
    size: tuple[int, int] | None = None
    total = 0
    for image in images:
        gray = as_gray(image)
        total += 1
        if size is None:
            size = (gray.shape[1], gray.shape[0])
        elif size != (gray.shape[1], gray.shape[0]):
            raise CaptureError(
                f"all views must have the same size; got {gray.shape[1]}x{gray.shape[0]} "
                f"after {size[0]}x{size[1]}"
            )
        corners, ids, _, _ = detector.detectBoard(gray)
        if ids is None or len(ids) < MIN_CORNERS_PER_VIEW:
            continue
        obj, img = cast(Any, board).matchImagePoints(corners, ids)
        object_points.append(obj.astype(np.float32))
        image_points.append(img.astype(np.float32))
    used = len(object_points)
    if size is None or used < MIN_VIEWS:
        raise CalibrationRefusedError(
            f"too few views: {used} of {total} show the ChArUco board with at least "
            f"{MIN_CORNERS_PER_VIEW} corners; need {MIN_VIEWS} "
            "(move and tilt the board between views)"
        )
    rms, matrix, dist, rvecs, _ = cv2.calibrateCamera(object_points, image_points, size, None, None)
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
    return CalibrationResult(camera, float(rms), used, total, max_tilt)
