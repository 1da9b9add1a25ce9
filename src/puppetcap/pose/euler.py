"""Euler YXZ joint angles, and how they relate to the paper's Eq. 1-6.

Our convention (package-wide, :mod:`puppetcap.skeleton.rotations`): column vectors,
``parent_from_child = camera_from_parent^-1 @ camera_from_child``, and the Euler order
``"YXZ"`` means ``R = Ry(a) @ Rx(b) @ Rz(c)``, stored as ``(a, b, c)`` = (y, x, z). Written
out (``c* = cos``, ``s* = sin``)::

    R = [[ cy cz + sy sx sz,  -cy sz + sy sx cz,  sy cx],
         [ cx sz,              cx cz,             -sx   ],
         [-sy cz + cy sx sz,   sy sz + cy sx cz,   cy cx]]

so ``x = asin(-R[1, 2])``, ``y = atan2(R[0, 2], R[2, 2])``, ``z = atan2(R[1, 0], R[1, 1])``
(0-based indices), with ``x`` in ``[-pi/2, pi/2]``. The singular case is ``cos x = 0``:
then only ``y - z`` (or ``y + z``) is defined; we set ``z = 0`` and put the whole rotation
into ``y = atan2(-R[2, 0], R[0, 0])``, which still reproduces ``R`` exactly.

Where the printed formulas differ (each point is checked in ``tests/test_euler_yxz.py``):

1. **Multiplication order of Eq. 1.** The paper writes ``X_i = M_i M_parent(i)^-1``. That is
   the row-vector form (ARToolKit/OpenGL matrices, ``v' = v M``): with row matrices
   ``M_row = M_col^T`` it equals ``(M_parent^-1 M_i)_col^T``, i.e. our
   ``parent_from_child`` transposed. In column-vector form ``M_i M_parent^-1`` is a
   different rotation (the child's rotation seen in the camera frame, not the parent's).
2. **Indices.** ``(X)_rc`` is 1-based and refers to the row-vector matrix ``X = R^T``, so
   the paper's ``(X)_21`` is our ``R[0, 1]``.
3. **Which decomposition Eq. 2-4 invert.** Although the text says "YXZ", Eq. 2 takes the
   *middle* angle from ``(X)_21``; the three equations are exact for
   ``X = Ry(-y) Rz(z) Rx(-x)``, i.e. ``R = X^T = Rx(x) Rz(-z) Ry(y)``: an X-Z-Y order with the
   middle angle ``z`` and a clockwise-positive ``z``. So the paper's singular case
   ``cos(theta_z) = 0`` (Eq. 5-6) is the middle-angle singularity of that order, which in
   our YXZ order is ``cos x = 0``.
4. **Eq. 4** prints ``theta_y = asin((X)_31) / cos(theta_z)``; the exact form is
   ``asin((X)_31 / cos(theta_z))``, and the case split on the sign of ``(X)_11`` is the
   quadrant choice that ``atan2((X)_31, (X)_11)`` makes. The printed form is only right
   when ``theta_z = 0`` (or both angles are small), and as printed both branches lie in
   ``[-pi/2, pi/2]``, so it cannot return ``|theta_y| > 90 deg``.
5. **Eq. 3** uses the one-argument ``atan``, which loses the quadrant when
   ``|theta_x| > 90 deg``; ``atan2`` does not.
6. **Eq. 6** (``cos(theta_z) = 0``, ``theta_y = 0``): in the convention that makes Eq. 2-4
   exact, ``(X)_32 = -sin(theta_x)`` there, so the printed ``atan((X)_32 / (X)_33)`` returns
   ``-theta_x``; the consistent form is ``atan2(-(X)_32, (X)_33)``.

We therefore do not use the printed equations; :func:`paper_euler_from_matrix` implements
them literally, for the comparison tests only.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from puppetcap.skeleton.model import FloatArray
from puppetcap.skeleton.rotations import euler_from_matrix, matrix_about_axis, matrix_from_euler

ORDER = "YXZ"


def euler_yxz_from_matrix(matrix: ArrayLike) -> FloatArray:
    """Euler YXZ angles ``(y, x, z)`` with ``R = Ry(y) @ Rx(x) @ Rz(z)``.

    Parameters
    ----------
    matrix : array_like, shape (..., 3, 3)

    Returns
    -------
    ndarray, shape (..., 3), radians
        ``x`` in ``[-pi/2, pi/2]``, ``y`` and ``z`` in ``(-pi, pi]``; at ``cos x = 0``,
        ``z = 0``.
    """
    return euler_from_matrix(matrix, ORDER)


def matrix_from_euler_yxz(angles: ArrayLike) -> FloatArray:
    """``Ry(y) @ Rx(x) @ Rz(z)`` from angles ``(y, x, z)``, shape (..., 3) -> (..., 3, 3)."""
    return matrix_from_euler(angles, ORDER)


def paper_matrix(theta_x: ArrayLike, theta_y: ArrayLike, theta_z: ArrayLike) -> FloatArray:
    """Return the row-vector matrix ``X`` for which the paper's Eq. 2-4 hold exactly.

    ``X = Ry(-theta_y) @ Rz(theta_z) @ Rx(-theta_x)`` (so the column-vector rotation is
    ``X^T = Rx(theta_x) @ Rz(-theta_z) @ Ry(theta_y)``).

    Parameters
    ----------
    theta_x, theta_y, theta_z : array_like, shape (...), radians

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    ry = matrix_about_axis(1, -np.asarray(theta_y, dtype=np.float64))
    rz = matrix_about_axis(2, np.asarray(theta_z, dtype=np.float64))
    rx = matrix_about_axis(0, -np.asarray(theta_x, dtype=np.float64))
    out: FloatArray = ry @ rz @ rx
    return out


def paper_euler_from_matrix(x_matrix: ArrayLike, corrected: bool = False) -> FloatArray:
    """Return the paper's Eq. 2-6 on a row-vector matrix ``X`` (1-based ``(X)_rc`` indices).

    Parameters
    ----------
    x_matrix : array_like, shape (..., 3, 3)
        The paper's ``X_i``.
    corrected : bool
        Use the exact forms instead of the printed ones: ``atan2`` in Eq. 3,
        ``theta_y = atan2(X31, X11)`` for Eq. 4 and ``theta_x = atan2(-X32, X33)`` for Eq. 6.

    Returns
    -------
    ndarray, shape (..., 3), radians
        ``(theta_x, theta_y, theta_z)``.
    """
    x = np.asarray(x_matrix, dtype=np.float64)

    def el(r: int, c: int) -> FloatArray:
        out: FloatArray = x[..., r - 1, c - 1]
        return out

    theta_z = np.arcsin(np.clip(el(2, 1), -1.0, 1.0))
    cos_z = np.cos(theta_z)
    singular = np.abs(cos_z) < 1e-9
    safe_cos = np.where(singular, 1.0, cos_z)
    if corrected:
        theta_x = np.arctan2(el(2, 3), el(2, 2))
        theta_y = np.arctan2(el(3, 1), el(1, 1))
        theta_x_singular = np.arctan2(-el(3, 2), el(3, 3))
    else:
        with np.errstate(divide="ignore", invalid="ignore"):
            theta_x = np.arctan(el(2, 3) / el(2, 2))
            theta_x_singular = np.arctan(el(3, 2) / el(3, 3))
        base = np.arcsin(np.clip(el(3, 1), -1.0, 1.0)) / safe_cos
        theta_y = np.where(el(1, 1) >= 0, base, -base)
    theta_y = np.where(singular, 0.0, theta_y)
    theta_x = np.where(singular, theta_x_singular, theta_x)
    return np.stack([theta_x, theta_y, theta_z], axis=-1)
