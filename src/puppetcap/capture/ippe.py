"""Square-marker pose from four corners, and the two-fold IPPE ambiguity.

A planar square seen nearly face-on, small or noisy, fits two poses almost equally well:
OpenCV's ``SOLVEPNP_IPPE_SQUARE`` returns both (mirror images about the line of sight).
:func:`marker_pose_candidates` gives both with their reprojection errors;
:func:`choose_marker_pose` picks one using, when the errors do not decide, a reference
orientation: the marker's pose in the previous frame, or the orientation the rig predicts
from a neighbouring segment. Marker frame: see :mod:`puppetcap.capture`.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from puppetcap.capture.camera import CameraModel

FloatArray = NDArray[np.float64]

#: If the worse solution's reprojection error is this many times the better one's (and
#: above :data:`DECISIVE_ERROR_PX`), the errors alone decide.
DECISIVE_RATIO = 3.0
DECISIVE_ERROR_PX = 1.0


def marker_object_points(size: float) -> FloatArray:
    """The marker's corners in its own frame, shape (4, 3), metres, ArUco order."""
    h = size / 2.0
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


@dataclass(frozen=True, eq=False)
class MarkerPose:
    """One pose hypothesis for a marker.

    Attributes
    ----------
    camera_from_marker : ndarray, shape (4, 4), metres
    reprojection_error : float, pixels
        RMS reprojection error over the corner coordinates, as OpenCV's
        ``solvePnPGeneric`` reports it.
    """

    camera_from_marker: FloatArray
    reprojection_error: float


def _transform(rvec: NDArray, tvec: NDArray) -> FloatArray:
    out = np.eye(4)
    out[:3, :3] = cv2.Rodrigues(np.asarray(rvec, np.float64).reshape(3))[0]
    out[:3, 3] = np.asarray(tvec, np.float64).reshape(3)
    return out


def marker_pose_candidates(
    corners: FloatArray, camera: CameraModel, size: float
) -> list[MarkerPose]:
    """Both IPPE poses of a square marker, best reprojection error first.

    Parameters
    ----------
    corners : ndarray, shape (4, 2), pixels, ArUco order
    camera : CameraModel
    size : float, metres
        Side of the marker's black square.

    Returns
    -------
    list of MarkerPose
        One or two hypotheses.
    """
    obj = marker_object_points(size)
    img = np.asarray(corners, np.float64).reshape(4, 1, 2)
    count, rvecs, tvecs, errors = cv2.solvePnPGeneric(
        obj, img, camera.camera_matrix, camera.distortion, flags=cv2.SOLVEPNP_IPPE_SQUARE
    )
    poses = [
        MarkerPose(_transform(rvec, tvec), float(error))
        for rvec, tvec, error in zip(
            rvecs[:count], tvecs[:count], np.ravel(errors)[:count], strict=True
        )
    ]
    poses.sort(key=lambda p: p.reprojection_error)
    return poses


def rotation_angle(a: FloatArray, b: FloatArray) -> float:
    """Angle of the rotation taking ``a`` to ``b`` (3x3 each), radians."""
    cos = (np.trace(a.T @ b) - 1.0) / 2.0
    return float(np.arccos(np.clip(cos, -1.0, 1.0)))


def is_ambiguous(candidates: list[MarkerPose]) -> bool:
    """True when the reprojection errors do not clearly prefer one of two hypotheses."""
    if len(candidates) < 2:
        return False
    best, other = candidates[0].reprojection_error, candidates[1].reprojection_error
    return not (other > DECISIVE_ERROR_PX and other > DECISIVE_RATIO * max(best, 1e-9))


def choose_marker_pose(
    candidates: list[MarkerPose], reference_rotation: FloatArray | None = None
) -> MarkerPose:
    """Pick one hypothesis.

    Parameters
    ----------
    candidates : list of MarkerPose
        From :func:`marker_pose_candidates`, best error first.
    reference_rotation : ndarray, shape (3, 3), optional
        Expected ``camera_from_marker`` rotation (previous frame, or predicted from the
        rig and a neighbouring marker).

    Returns
    -------
    MarkerPose
        The lowest-error one when the errors decide or no reference is given; otherwise
        the one closest in rotation to ``reference_rotation``.
    """
    if reference_rotation is None or not is_ambiguous(candidates):
        return candidates[0]
    return min(
        candidates[:2],
        key=lambda p: rotation_angle(p.camera_from_marker[:3, :3], reference_rotation),
    )
