"""Rotation conversions, vectorised over any leading batch shape.

Conventions (the package-wide ones, see :mod:`puppetcap`):

- Angles in radians.
- Matrices act on column vectors: ``v_a = a_from_b @ v_b``.
- Quaternions are Hamilton, scalar first ``(w, x, y, z)``, unit length; ``q`` and ``-q``
  are the same rotation. Functions that return quaternions return ``w >= 0``.
- An Euler order string ``"ABC"`` (each of X, Y, Z, all three distinct) means
  ``R = R_A(angles[..., 0]) @ R_B(angles[..., 1]) @ R_C(angles[..., 2])``: intrinsic
  rotations, leftmost applied first in the parent frame; this is the BVH channel order.

All functions accept arrays of shape ``(..., 4)`` / ``(..., 3, 3)`` / ``(..., 3)`` and
broadcast over the leading dimensions.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from puppetcap.skeleton.errors import SkeletonError

FloatArray = NDArray[np.float64]

_AXIS_INDEX = {"X": 0, "Y": 1, "Z": 2}

#: Below this value of ``cos(middle angle)`` an Euler decomposition is treated as gimbal lock.
GIMBAL_EPS = 1e-9

#: How far from orthonormal (``R R^T`` from the identity, per entry) a matrix read from a
#: file may be and still count as a rotation (files keep 6 or 7 digits).
ROTATION_ATOL = 1e-4


def _as_float(a: ArrayLike) -> FloatArray:
    return np.asarray(a, dtype=np.float64)


def check_euler_order(order: str) -> tuple[int, int, int]:
    """Validate an Euler order string and return its axis indices.

    Parameters
    ----------
    order : str
        Three distinct letters from ``XYZ`` (case-insensitive), e.g. ``"ZXY"``.

    Returns
    -------
    tuple of int
        Axis indices (0 = X, 1 = Y, 2 = Z).

    Raises
    ------
    ValueError
        If ``order`` is not a permutation of ``XYZ``.
    """
    up = order.upper()
    if len(up) != 3 or sorted(up) != ["X", "Y", "Z"]:
        raise SkeletonError(f"Euler order must be a permutation of XYZ, got {order!r}")
    return _AXIS_INDEX[up[0]], _AXIS_INDEX[up[1]], _AXIS_INDEX[up[2]]


def matrix_from_axis_angle(axis: ArrayLike, angle: ArrayLike) -> FloatArray:
    """Rotation matrices from axes and angles (Rodrigues).

    Parameters
    ----------
    axis : array_like, shape (..., 3)
        Rotation axes (normalised here; a zero axis gives the identity).
    angle : array_like, shape (...), radians

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    return matrix_from_quaternion(quaternion_from_axis_angle(axis, angle))


def matrix_about_axis(axis_index: int, angle: ArrayLike) -> FloatArray:
    """Elementary rotation about the X (0), Y (1) or Z (2) axis.

    Parameters
    ----------
    axis_index : int
    angle : array_like, shape (...), radians

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    a = _as_float(angle)
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(a.shape + (3, 3))
    i = axis_index
    j, k = (i + 1) % 3, (i + 2) % 3
    out[..., i, i] = 1.0
    out[..., j, j] = c
    out[..., k, k] = c
    out[..., j, k] = -s
    out[..., k, j] = s
    return out


def matrix_from_euler(angles: ArrayLike, order: str) -> FloatArray:
    """Rotation matrices from Euler angles.

    Parameters
    ----------
    angles : array_like, shape (..., 3), radians
        Angles in the order of ``order``.
    order : str
        E.g. ``"ZXY"``: ``R = Rz(angles[..., 0]) @ Rx(angles[..., 1]) @ Ry(angles[..., 2])``.

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    ax = check_euler_order(order)
    a = _as_float(angles)
    r0 = matrix_about_axis(ax[0], a[..., 0])
    r1 = matrix_about_axis(ax[1], a[..., 1])
    r2 = matrix_about_axis(ax[2], a[..., 2])
    out: FloatArray = r0 @ r1 @ r2
    return out


def euler_from_matrix(matrix: ArrayLike, order: str) -> FloatArray:
    """Euler angles from rotation matrices; inverse of :func:`matrix_from_euler`.

    The middle angle lies in ``[-pi/2, pi/2]``, the others in ``(-pi, pi]``. At gimbal lock
    (``cos(middle) < GIMBAL_EPS``) the last angle is set to 0 and the first one carries the
    whole remaining rotation, so the returned angles still reproduce the matrix.

    Parameters
    ----------
    matrix : array_like, shape (..., 3, 3)
    order : str

    Returns
    -------
    ndarray, shape (..., 3), radians
    """
    i, j, k = check_euler_order(order)
    m = _as_float(matrix)
    # +1 for cyclic orders (XYZ, YZX, ZXY), -1 for the others.
    sign = 1.0 if (j - i) % 3 == 1 else -1.0
    sin_mid = np.clip(sign * m[..., i, k], -1.0, 1.0)
    mid = np.arcsin(sin_mid)
    cos_mid = np.sqrt(np.maximum(0.0, 1.0 - sin_mid * sin_mid))
    first = np.arctan2(-sign * m[..., j, k], m[..., k, k])
    last = np.arctan2(-sign * m[..., i, j], m[..., i, i])
    locked = cos_mid < GIMBAL_EPS
    if np.any(locked):
        first_locked = np.arctan2(sign * m[..., k, j], m[..., j, j])
        first = np.where(locked, first_locked, first)
        last = np.where(locked, 0.0, last)
    return np.stack([first, mid, last], axis=-1)


def quaternion_from_matrix(matrix: ArrayLike) -> FloatArray:
    """Return unit quaternions ``(w, x, y, z)`` with ``w >= 0`` from rotation matrices.

    Uses the numerically stable branch choice of Shepperd's method.

    Parameters
    ----------
    matrix : array_like, shape (..., 3, 3)

    Returns
    -------
    ndarray, shape (..., 4)
    """
    m = _as_float(matrix)
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    trace = m00 + m11 + m22
    # Four candidate quaternions, each exact where its leading component is largest.
    cand = np.stack(
        [
            np.stack(
                [
                    1.0 + trace,
                    m[..., 2, 1] - m[..., 1, 2],
                    m[..., 0, 2] - m[..., 2, 0],
                    m[..., 1, 0] - m[..., 0, 1],
                ],
                axis=-1,
            ),
            np.stack(
                [
                    m[..., 2, 1] - m[..., 1, 2],
                    1.0 + m00 - m11 - m22,
                    m[..., 0, 1] + m[..., 1, 0],
                    m[..., 0, 2] + m[..., 2, 0],
                ],
                axis=-1,
            ),
            np.stack(
                [
                    m[..., 0, 2] - m[..., 2, 0],
                    m[..., 0, 1] + m[..., 1, 0],
                    1.0 - m00 + m11 - m22,
                    m[..., 1, 2] + m[..., 2, 1],
                ],
                axis=-1,
            ),
            np.stack(
                [
                    m[..., 1, 0] - m[..., 0, 1],
                    m[..., 0, 2] + m[..., 2, 0],
                    m[..., 1, 2] + m[..., 2, 1],
                    1.0 - m00 - m11 + m22,
                ],
                axis=-1,
            ),
        ],
        axis=-2,
    )
    choice = np.argmax(np.stack([trace, m00, m11, m22], axis=-1), axis=-1)
    q = np.take_along_axis(cand, choice[..., None, None], axis=-2)[..., 0, :]
    return quaternion_normalize(q)


def matrix_from_quaternion(quaternion: ArrayLike) -> FloatArray:
    """Rotation matrices from quaternions ``(w, x, y, z)`` (normalised here).

    Parameters
    ----------
    quaternion : array_like, shape (..., 4)

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    q = quaternion_normalize(quaternion)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty(q.shape[:-1] + (3, 3))
    out[..., 0, 0] = 1 - 2 * (y * y + z * z)
    out[..., 0, 1] = 2 * (x * y - w * z)
    out[..., 0, 2] = 2 * (x * z + w * y)
    out[..., 1, 0] = 2 * (x * y + w * z)
    out[..., 1, 1] = 1 - 2 * (x * x + z * z)
    out[..., 1, 2] = 2 * (y * z - w * x)
    out[..., 2, 0] = 2 * (x * z - w * y)
    out[..., 2, 1] = 2 * (y * z + w * x)
    out[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return out


def quaternion_normalize(quaternion: ArrayLike) -> FloatArray:
    """Scale quaternions to unit length and flip them to ``w >= 0``.

    Parameters
    ----------
    quaternion : array_like, shape (..., 4)

    Returns
    -------
    ndarray, shape (..., 4)
    """
    q = _as_float(quaternion)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    q = q / np.where(norm > 0, norm, 1.0)
    return np.where(q[..., :1] < 0, -q, q)


def quaternion_multiply(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Hamilton product ``a * b`` (the rotation ``b`` followed by ``a``).

    Parameters
    ----------
    a, b : array_like, shape (..., 4)

    Returns
    -------
    ndarray, shape (..., 4)
        Not re-normalised, not sign-flipped.
    """
    p, q = _as_float(a), _as_float(b)
    pw, px, py, pz = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    qw, qx, qy, qz = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def quaternion_conjugate(quaternion: ArrayLike) -> FloatArray:
    """Return the inverse rotation of unit quaternions, shape (..., 4)."""
    q = _as_float(quaternion).copy()
    q[..., 1:] *= -1.0
    return q


def quaternion_apply(quaternion: ArrayLike, vector: ArrayLike) -> FloatArray:
    """Rotate vectors by unit quaternions.

    Parameters
    ----------
    quaternion : array_like, shape (..., 4)
    vector : array_like, shape (..., 3)

    Returns
    -------
    ndarray, shape (..., 3)
    """
    q = _as_float(quaternion)
    v = _as_float(vector)
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    out: FloatArray = v + w * t + np.cross(u, t)
    return out


def quaternion_from_axis_angle(axis: ArrayLike, angle: ArrayLike) -> FloatArray:
    """Return unit quaternions from axes (normalised here) and angles in radians, shape (..., 4)."""
    ax = _as_float(axis)
    a = _as_float(angle)
    norm = np.linalg.norm(ax, axis=-1, keepdims=True)
    unit = ax / np.where(norm > 0, norm, 1.0)
    half = 0.5 * a[..., None]
    q = np.concatenate([np.cos(half), np.sin(half) * unit], axis=-1)
    return quaternion_normalize(q)


def axis_angle_from_quaternion(quaternion: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Axes (unit, shape (..., 3)) and angles (radians in [0, pi], shape (...))."""
    q = quaternion_normalize(quaternion)
    sin_half = np.linalg.norm(q[..., 1:], axis=-1)
    angle = 2.0 * np.arctan2(sin_half, q[..., 0])
    axis = np.where(
        sin_half[..., None] > 1e-12,
        q[..., 1:] / np.where(sin_half > 1e-12, sin_half, 1.0)[..., None],
        np.array([1.0, 0.0, 0.0]),
    )
    return axis, angle


def quaternion_from_euler(angles: ArrayLike, order: str) -> FloatArray:
    """Quaternions from Euler angles (radians) in ``order``, shape (..., 4)."""
    ax = check_euler_order(order)
    a = _as_float(angles)
    q = np.zeros(a.shape[:-1] + (4,))
    q[..., 0] = 1.0
    for n in range(3):
        half = 0.5 * a[..., n]
        e = np.zeros(a.shape[:-1] + (4,))
        e[..., 0] = np.cos(half)
        e[..., 1 + ax[n]] = np.sin(half)
        q = quaternion_multiply(q, e)
    return quaternion_normalize(q)


def euler_from_quaternion(quaternion: ArrayLike, order: str) -> FloatArray:
    """Euler angles (radians) in ``order`` from quaternions, shape (..., 3)."""
    return euler_from_matrix(matrix_from_quaternion(quaternion), order)


def quaternion_angle(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Geodesic angle between rotations ``a`` and ``b`` (radians in [0, pi]).

    Parameters
    ----------
    a, b : array_like, shape (..., 4)

    Returns
    -------
    ndarray, shape (...)
    """
    qa = quaternion_normalize(a)
    qb = quaternion_normalize(b)
    dot = np.abs(np.sum(qa * qb, axis=-1))
    return 2.0 * np.arccos(np.clip(dot, -1.0, 1.0))


def matrix_angle(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Geodesic angle between rotation matrices (radians in [0, pi]), shape (...)."""
    ma, mb = _as_float(a), _as_float(b)
    rel = np.swapaxes(ma, -1, -2) @ mb
    cos = 0.5 * (np.trace(rel, axis1=-2, axis2=-1) - 1.0)
    return np.arccos(np.clip(cos, -1.0, 1.0))


def quaternion_slerp(a: ArrayLike, b: ArrayLike, t: ArrayLike) -> FloatArray:
    """Spherical linear interpolation along the shorter arc.

    Parameters
    ----------
    a, b : array_like, shape (..., 4)
        Unit quaternions at ``t = 0`` and ``t = 1``.
    t : array_like, shape (...)
        Interpolation parameter, usually in [0, 1].

    Returns
    -------
    ndarray, shape (..., 4)
    """
    qa = quaternion_normalize(a)
    qb = quaternion_normalize(b)
    tt = _as_float(t)[..., None]
    dot = np.sum(qa * qb, axis=-1, keepdims=True)
    qb = np.where(dot < 0, -qb, qb)
    dot = np.abs(dot)
    close = dot > 1.0 - 1e-10
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_theta = np.where(close, 1.0, np.sin(theta))
    wa = np.where(close, 1.0 - tt, np.sin((1.0 - tt) * theta) / sin_theta)
    wb = np.where(close, tt, np.sin(tt * theta) / sin_theta)
    return quaternion_normalize(wa * qa + wb * qb)


def random_quaternions(n: int, rng: np.random.Generator) -> FloatArray:
    """Uniformly distributed random unit quaternions, shape (n, 4)."""
    q = rng.normal(size=(n, 4))
    return quaternion_normalize(q)


def quaternions_from_euler_fast(angles: FloatArray, order: str) -> FloatArray:
    """Compute :func:`quaternion_from_euler` in closed form (for many angles at once).

    For ``R = R_a(alpha) @ R_b(beta) @ R_c(gamma)`` with ``e_a x e_b = s e_c`` (``s = +1``
    for the cyclic orders XYZ, YZX, ZXY, else -1) and half-angle cosines/sines
    ``ca, sa, ...``, the product of the three axis quaternions is::

        w   = ca cb cc - s sa sb sc        a = sa cb cc + s ca sb sc
        b   = ca sb cc - s sa cb sc        c = ca cb sc + s sa sb cc

    which is several times faster than three general quaternion products.

    Parameters
    ----------
    angles : ndarray, shape (..., 3), radians
        In the order of ``order``.
    order : str
        A permutation of ``"XYZ"``.

    Returns
    -------
    ndarray, shape (..., 4)
        Unit quaternions ``(w, x, y, z)`` with ``w >= 0``.
    """
    a, b, c = check_euler_order(order)
    sign = 1.0 if (b - a) % 3 == 1 else -1.0
    half = 0.5 * angles
    cos, sin = np.cos(half), np.sin(half)
    ca, cb, cc = cos[..., 0], cos[..., 1], cos[..., 2]
    sa, sb, sc = sin[..., 0], sin[..., 1], sin[..., 2]
    cb_cc, sb_sc, sb_cc, cb_sc = cb * cc, sb * sc, sb * cc, cb * sc
    out = np.empty(angles.shape[:-1] + (4,))
    out[..., 0] = ca * cb_cc - sign * sa * sb_sc
    out[..., 1 + a] = sa * cb_cc + sign * ca * sb_sc
    out[..., 1 + b] = ca * sb_cc - sign * sa * cb_sc
    out[..., 1 + c] = ca * cb_sc + sign * sa * sb_cc
    flip = out[..., 0] < 0
    out[flip] *= -1.0
    return out


def check_rotation_matrix(matrix: ArrayLike, atol: float = ROTATION_ATOL) -> FloatArray | None:
    """Return the rotation nearest ``matrix`` if it is one, else None.

    A rotation here is a finite 3x3 matrix with ``R R^T`` within ``atol`` of the identity
    (per entry) and a positive determinant (so not a reflection). The one check for every
    rotation read from a file (rig files, track files); each caller raises its own error
    naming the field.

    Parameters
    ----------
    matrix : array_like, shape (3, 3)
    atol : float
        Tolerance on ``R R^T - I``.

    Returns
    -------
    ndarray, shape (3, 3), or None
        The nearest rotation (SVD projection ``U V^T``), or None if ``matrix`` is not
        one.
    """
    mat = np.asarray(matrix, dtype=np.float64)
    if mat.shape != (3, 3) or not np.all(np.isfinite(mat)):
        return None
    if not np.allclose(mat @ mat.T, np.eye(3), atol=atol) or np.linalg.det(mat) <= 0:
        return None
    u, _, vt = np.linalg.svd(mat)
    nearest: FloatArray = u @ vt
    return nearest
