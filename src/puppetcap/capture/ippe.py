"""Square-marker pose from four corners, and the two-fold IPPE ambiguity.

A planar square seen nearly face-on, small or noisy, fits two poses almost equally well:
OpenCV's ``SOLVEPNP_IPPE_SQUARE`` returns both (mirror images about the line of sight).
:func:`marker_pose_candidates_batch` gives both for many markers at once (OpenCV's
closed form, vectorised; the tracker uses it), :func:`marker_pose_candidates` for one;
:func:`choose_marker_pose` picks one using, when the errors do not decide, a reference
orientation: the marker's pose in the previous frame, or the orientation the rig predicts
from a neighbouring segment. Marker frame: see :mod:`puppetcap.capture`.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numba
import numpy as np
from numpy.typing import NDArray

from puppetcap.capture.camera import CameraModel

FloatArray = NDArray[np.float64]

#: If the worse solution's reprojection error is this many times the better one's (and
#: above :data:`DECISIVE_ERROR_PX`), the errors alone decide.
DECISIVE_RATIO = 3.0
DECISIVE_ERROR_PX = 1.0


def marker_object_points(size: float) -> FloatArray:
    """Return the marker's corners in its own frame, shape (4, 3), metres, ArUco order."""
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


_jit = numba.njit(cache=True, nogil=True)

#: The unit square's corners in the marker frame (ArUco order), shape (4, 2).
_UNIT_SQUARE = np.array([[-1.0, 1.0], [1.0, 1.0], [1.0, -1.0], [-1.0, -1.0]])


@_jit
def _square_homography(points: FloatArray, half: float) -> FloatArray:
    """Homography from model (x, y) (metres, marker centre at 0) to normalised image."""
    system = np.zeros((8, 8))
    rhs = np.zeros(8)
    for i in range(4):
        x, y = _UNIT_SQUARE[i, 0] * half, _UNIT_SQUARE[i, 1] * half
        u, v = points[i, 0], points[i, 1]
        system[i, 0], system[i, 1], system[i, 2] = x, y, 1.0
        system[i, 6], system[i, 7] = -u * x, -u * y
        system[4 + i, 3], system[4 + i, 4], system[4 + i, 5] = x, y, 1.0
        system[4 + i, 6], system[4 + i, 7] = -v * x, -v * y
        rhs[i], rhs[4 + i] = u, v
    h = np.linalg.solve(system, rhs)
    out = np.ones((3, 3))
    for k in range(8):
        out[k // 3, k % 3] = h[k]
    return out


@_jit
def _ippe_rotations(h: FloatArray, out: FloatArray) -> None:
    """Return the two IPPE rotations (Collins & Bartoli 2014) of a plane seen through ``h``.

    ``h`` (3x3) maps the plane's model coordinates (origin at the marker centre) to
    normalised image coordinates, ``h[2, 2] == 1``; ``out`` (2, 3, 3) receives the two
    ``camera_from_marker`` rotations.
    """
    p, q = h[0, 2], h[1, 2]
    j00, j01 = h[0, 0] - p * h[2, 0], h[0, 1] - p * h[2, 1]
    j10, j11 = h[1, 0] - q * h[2, 0], h[1, 1] - q * h[2, 1]
    # rv: the rotation taking the optical axis onto the ray through the marker centre
    norm = np.sqrt(p * p + q * q + 1.0)
    cos = 1.0 / norm
    sin = np.sqrt(max(1.0 - cos * cos, 0.0))
    rv = np.eye(3)
    planar = np.sqrt(p * p + q * q)
    if planar > 1e-12:
        kx, ky = -q / planar, p / planar
        skew = np.array([[0.0, 0.0, ky], [0.0, 0.0, -kx], [-ky, kx, 0.0]])
        rv = rv + sin * skew + (1.0 - cos) * (skew @ skew)
    b00, b01 = rv[0, 0] - p * rv[2, 0], rv[0, 1] - p * rv[2, 1]
    b10, b11 = rv[1, 0] - q * rv[2, 0], rv[1, 1] - q * rv[2, 1]
    det = b00 * b11 - b01 * b10
    i00, i01, i10, i11 = b11 / det, -b01 / det, -b10 / det, b00 / det
    a00, a01 = i00 * j00 + i01 * j10, i00 * j01 + i01 * j11
    a10, a11 = i10 * j00 + i11 * j10, i10 * j01 + i11 * j11
    s00, s01, s11 = a00 * a00 + a01 * a01, a00 * a10 + a01 * a11, a10 * a10 + a11 * a11
    gamma = np.sqrt(0.5 * (s00 + s11 + np.sqrt((s00 - s11) ** 2 + 4.0 * s01 * s01)))
    r00, r01, r10, r11 = a00 / gamma, a01 / gamma, a10 / gamma, a11 / gamma
    c0 = np.sqrt(max(1.0 - r00 * r00 - r10 * r10, 0.0))
    c1 = np.sqrt(max(1.0 - r01 * r01 - r11 * r11, 0.0))
    if r00 * r01 + r10 * r11 > 0.0:
        c1 = -c1
    for k in range(2):
        sign = 1.0 if k == 0 else -1.0
        local = np.empty((3, 3))
        local[0, 0], local[1, 0], local[2, 0] = r00, r10, sign * c0
        local[0, 1], local[1, 1], local[2, 1] = r01, r11, sign * c1
        local[0, 2] = local[1, 0] * local[2, 1] - local[2, 0] * local[1, 1]
        local[1, 2] = local[2, 0] * local[0, 1] - local[0, 0] * local[2, 1]
        local[2, 2] = local[0, 0] * local[1, 1] - local[1, 0] * local[0, 1]
        out[k] = rv @ local


@_jit
def _ippe_kernel(normalised: FloatArray, half: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Both IPPE poses of ``n`` squares: rotations (n, 2, 3, 3), translations (n, 2, 3).

    ``normalised`` (n, 4, 2): undistorted corners; ``half`` (n,): half sides, metres.
    Translations minimise the image-plane residuals (linear least squares) given each
    rotation.
    """
    n = normalised.shape[0]
    rotations = np.empty((n, 2, 3, 3))
    translations = np.empty((n, 2, 3))
    for m in range(n):
        _ippe_rotations(_square_homography(normalised[m], half[m]), rotations[m])
        for k in range(2):
            # normal equations of the rows (1, 0, -u) and (0, 1, -v) per corner
            su = sv = suu = svv = 0.0
            ru = rv_ = rw = 0.0
            for i in range(4):
                x, y = _UNIT_SQUARE[i, 0] * half[m], _UNIT_SQUARE[i, 1] * half[m]
                u, v = normalised[m, i, 0], normalised[m, i, 1]
                r = rotations[m, k]
                px = r[0, 0] * x + r[0, 1] * y
                py = r[1, 0] * x + r[1, 1] * y
                pz = r[2, 0] * x + r[2, 1] * y
                eu, ev = -(px - u * pz), -(py - v * pz)
                su += u
                sv += v
                suu += u * u
                svv += v * v
                ru += eu
                rv_ += ev
                rw += -u * eu - v * ev
            normal = np.array([[4.0, 0.0, -su], [0.0, 4.0, -sv], [-su, -sv, suu + svv]])
            translations[m, k] = np.linalg.solve(normal, np.array([ru, rv_, rw]))
    return rotations, translations


def marker_pose_candidates_batch(
    corners: FloatArray, camera: CameraModel, sizes: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Both IPPE poses of many square markers at once, best reprojection error first.

    The closed form of Collins & Bartoli (2014) that OpenCV's ``SOLVEPNP_IPPE_SQUARE``
    implements, vectorised over markers: corners undistorted in one call, square
    homographies, the two rotations from the homography's Jacobian at the marker centre,
    least-squares translations, then one ``cv2.projectPoints`` call for every
    hypothesis' reprojection error (with the camera's full distortion model).

    Parameters
    ----------
    corners : ndarray, shape (n, 4, 2), pixels, ArUco order
    camera : CameraModel
    sizes : ndarray, shape (n,), metres
        Side of each marker's black square.

    Returns
    -------
    camera_from_marker : ndarray, shape (n, 2, 4, 4), metres
        The two hypotheses per marker, lower reprojection error first.
    reprojection_error : ndarray, shape (n, 2), pixels
        RMS over the corner coordinates (as ``cv2.solvePnPGeneric`` reports it).
    """
    corners = np.asarray(corners, np.float64).reshape(-1, 4, 2)
    n = len(corners)
    if n == 0:
        return np.zeros((0, 2, 4, 4)), np.zeros((0, 2))
    half = 0.5 * np.asarray(sizes, np.float64).reshape(n)
    normalised = cv2.undistortPoints(
        corners.reshape(-1, 1, 2), camera.camera_matrix, camera.distortion
    ).reshape(n, 4, 2)
    rotations, translations = _ippe_kernel(normalised.astype(np.float64), half)
    model = marker_object_points(1.0)[None] * (2.0 * half)[:, None, None]
    in_camera = np.einsum("nkij,npj->nkpi", rotations, model) + translations[:, :, None, :]
    pixels, _ = cv2.projectPoints(
        in_camera.reshape(-1, 1, 3),
        np.zeros(3),
        np.zeros(3),
        camera.camera_matrix,
        camera.distortion,
    )
    residual = pixels.reshape(n, 2, 4, 2) - corners[:, None]
    errors = np.sqrt((residual**2).sum(axis=(2, 3)) / 8.0)
    order = np.argsort(errors, axis=1, kind="stable")
    rows = np.arange(n)[:, None]
    poses = np.zeros((n, 2, 4, 4))
    poses[..., :3, :3] = rotations[rows, order]
    poses[..., :3, 3] = translations[rows, order]
    poses[..., 3, 3] = 1.0
    return poses, errors[rows, order]


def marker_pose_candidates(
    corners: FloatArray, camera: CameraModel, size: float
) -> list[MarkerPose]:
    """Both IPPE poses of one square marker, best reprojection error first.

    Parameters
    ----------
    corners : ndarray, shape (4, 2), pixels, ArUco order
    camera : CameraModel
    size : float, metres
        Side of the marker's black square.

    Returns
    -------
    list of MarkerPose
        The two hypotheses (:func:`marker_pose_candidates_batch` for one marker).
    """
    poses, errors = marker_pose_candidates_batch(
        np.asarray(corners, np.float64)[None], camera, np.array([size])
    )
    return [MarkerPose(poses[0, k], float(errors[0, k])) for k in range(2)]


def rotation_angle(a: FloatArray, b: FloatArray) -> float:
    """Angle of the rotation taking ``a`` to ``b`` (3x3 each), radians."""
    cos = (np.trace(a.T @ b) - 1.0) / 2.0
    return float(np.arccos(np.clip(cos, -1.0, 1.0)))


def is_ambiguous(candidates: list[MarkerPose]) -> bool:
    """Return True when the reprojection errors do not clearly prefer one of two hypotheses."""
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
