"""One marker's pose from one image: both IPPE solutions refined, chosen, ambiguity stated.

A square's four corners fit two poses (:mod:`puppetcap.capture.ippe`), mirror images about
the line of sight. IPPE's closed form solves them from the homography's Jacobian at the
marker centre, which is exact for exact corners but not the least-squares pose of noisy
ones; each is refined here by Levenberg-Marquardt on the corner reprojection error
(``cv2.solvePnPRefineLM``, with the camera's distortion), the maximum-likelihood pose
under Gaussian corner noise, and the two are compared again.

Seen nearly face-on, small or noisy, both refined solutions can reproject within the
corner noise: the image cannot tell them apart. With corner noise of ``sigma`` pixels per
coordinate, the log-likelihood ratio of the better solution over the worse is
``8 * (e_worse^2 - e_best^2) / (2 * sigma^2)`` (``e`` the RMS errors over the 8
coordinates); below :data:`AMBIGUITY_LOG_RATIO` the pose is reported ``ambiguous``, with
both candidates, and a caller that knows more (the rig's other markers, the joint's
limits, the previous frames: :mod:`puppetcap.capture.tracking`) should choose.
:data:`DETECT_CORNER_SIGMA_PX` is the corner noise of real webcam images (the virtual
studio's clean renders give about 0.1 px; real cameras' blur, noise and compression
several times that).

Conventions: :mod:`puppetcap.capture` (marker frame, ArUco corner order, pixel centres at
integers); metres; radians.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from puppetcap.capture.camera import CameraModel
from puppetcap.capture.ippe import (
    MarkerPose,
    marker_object_points,
    marker_pose_candidates,
    rotation_angle,
)

FloatArray = NDArray[np.float64]

#: Corner noise of real webcam images, pixels, 1 sigma per coordinate.
DETECT_CORNER_SIGMA_PX = 0.5
#: Below this log-likelihood ratio (natural log; 3.0 = 20 to 1) the better solution is not
#: decisively better: the pose is ambiguous.
AMBIGUITY_LOG_RATIO = 3.0
#: Refined solutions closer than this (radians) have met in one minimum.
_SAME_RAD = np.radians(1.0)
_LM_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 1e-10)


@dataclass(frozen=True, eq=False)
class MarkerPoseEstimate:
    """A marker's pose from one image.

    Attributes
    ----------
    pose : MarkerPose
        The chosen solution (lower reprojection error).
    candidates : list of MarkerPose
        Both solutions, lower reprojection error first (``candidates[0] is pose``).
    ambiguous : bool
        True when the two solutions' errors do not decide between them at the corner noise
        (:data:`AMBIGUITY_LOG_RATIO`).
    log_ratio : float
        Log-likelihood ratio of the chosen solution over the other.
    """

    pose: MarkerPose
    candidates: list[MarkerPose]
    ambiguous: bool
    log_ratio: float


def _rms_error(
    corners: FloatArray, camera: CameraModel, size: float, rvec: NDArray[Any], tvec: NDArray[Any]
) -> float:
    pixels, _ = cv2.projectPoints(
        marker_object_points(size), rvec, tvec, camera.camera_matrix, camera.distortion
    )
    return float(np.sqrt(((pixels.reshape(4, 2) - corners) ** 2).sum() / 8.0))


def refine_marker_pose(
    corners: FloatArray, camera: CameraModel, size: float, camera_from_marker: FloatArray
) -> MarkerPose:
    """Refine ``camera_from_marker`` to the least-squares reprojection pose (Levenberg-Marquardt).

    Parameters
    ----------
    corners : ndarray, shape (4, 2), pixels, ArUco order
    camera : CameraModel
    size : float, metres
    camera_from_marker : ndarray, shape (4, 4), metres
        Starting pose (one IPPE solution).

    Returns
    -------
    MarkerPose
        The refined pose and its RMS reprojection error, or the start if refinement made
        the error worse.
    """
    corners = np.asarray(corners, np.float64).reshape(4, 2)
    rvec = cv2.Rodrigues(np.asarray(camera_from_marker[:3, :3], np.float64))[0]
    tvec = np.asarray(camera_from_marker[:3, 3], np.float64).reshape(3, 1).copy()
    start = _rms_error(corners, camera, size, rvec, tvec)
    rvec_new, tvec_new = cv2.solvePnPRefineLM(
        marker_object_points(size),
        corners.reshape(4, 1, 2),
        camera.camera_matrix,
        camera.distortion,
        rvec.copy(),
        tvec.copy(),
        criteria=_LM_CRITERIA,
    )
    error = _rms_error(corners, camera, size, rvec_new, tvec_new)
    if not np.isfinite(error) or error > start or float(tvec_new[2, 0]) <= 0:
        return MarkerPose(np.asarray(camera_from_marker, np.float64).copy(), start)
    pose = np.eye(4)
    pose[:3, :3] = cv2.Rodrigues(rvec_new)[0]
    pose[:3, 3] = tvec_new.ravel()
    return MarkerPose(pose, error)


def estimate_marker_pose(
    corners: FloatArray,
    camera: CameraModel,
    size: float,
    *,
    corner_sigma_px: float = DETECT_CORNER_SIGMA_PX,
    refine: bool = True,
) -> MarkerPoseEstimate:
    """Both poses of one marker, refined, the better chosen, and whether that is ambiguous.

    Parameters
    ----------
    corners : ndarray, shape (4, 2), pixels, ArUco order
    camera : CameraModel
    size : float, metres
        Side of the black square.
    corner_sigma_px : float, pixels
        Corner noise (1 sigma per coordinate) that the ambiguity is judged against.
    refine : bool
        Refine both IPPE solutions by Levenberg-Marquardt (:func:`refine_marker_pose`).

    Returns
    -------
    MarkerPoseEstimate
    """
    candidates = marker_pose_candidates(corners, camera, size)
    if refine:
        refined = [
            refine_marker_pose(corners, camera, size, c.camera_from_marker) for c in candidates
        ]
        # both may descend into the same minimum: then the other IPPE solution stays
        same = (
            rotation_angle(
                refined[0].camera_from_marker[:3, :3], refined[1].camera_from_marker[:3, :3]
            )
            < _SAME_RAD
        )
        candidates = [refined[0], candidates[1]] if same else refined
    candidates.sort(key=lambda c: c.reprojection_error)
    best, other = candidates[0].reprojection_error, candidates[1].reprojection_error
    log_ratio = 8.0 * (other**2 - best**2) / (2.0 * corner_sigma_px**2)
    return MarkerPoseEstimate(candidates[0], candidates, log_ratio < AMBIGUITY_LOG_RATIO, log_ratio)
