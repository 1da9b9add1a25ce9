"""Refine one frame's chosen marker poses together, held to the rig's joints.

A square marker's pose from its own four corners is least certain in its tilt: seen
face-on at 0.3 px corner noise its rotation scatters by about 10 degrees rms
(:mod:`puppetcap.capture.ippe`). The rig knows more: the joint between two seen segments
must be at one place whichever marker places it, and two markers on one segment (a
multi-face rig) must give that segment one pose. After the tracker has chosen each
marker's IPPE hypothesis, :func:`refine_marker_poses` moves all seen markers' poses at
once to minimise

- every marker's corner reprojection error, at ``corner_sigma_px``;
- every joint gap (the joint placed by the parent segment's marker minus the child
  segment's origin placed by the child's marker), at ``gap_sigma_m``;
- for two markers of one segment, the gap between their estimates of the segment's
  origin (``gap_sigma_m``) and the rotation between their estimates of its orientation
  (``rigid_sigma_rad``),

by Gauss-Newton with Levenberg damping (a numba kernel). Rig terms are robust (Cauchy
weights re-computed every iteration at 3 sigma), so a joint whose rig geometry is off by
centimetres (an uncalibrated puppet) pulls little. A marker with no seen neighbour keeps its
reprojection-only optimum. Measured on virtual-studio renders (``docs/multiview.md``), the
p95 joint error of walk falls from 8.7 to about 4 degrees.

Conventions: metres, radians, column vectors, ``camera_from_marker`` 4x4 rigid transforms
in the camera frame (x right, y down, z forward). Updates are left-multiplied: ``R <-
exp([w]) R``, ``t <- t + v``, both in the camera frame.
"""

from __future__ import annotations

from typing import NamedTuple

import cv2
import numba
import numpy as np
from numpy.typing import NDArray

from puppetcap.capture.camera import CameraModel
from puppetcap.capture.ippe import marker_object_points

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Iterations of Gauss-Newton at most; it stops earlier once a step (radians, metres) is
#: below ``CONVERGED_STEP`` or lowers the cost by less than ``CONVERGED_COST`` of it.
MAX_ITERATIONS = 20
CONVERGED_STEP = 1e-6
CONVERGED_COST = 1e-7
#: Robust scale of the rig terms, in their sigmas (Cauchy).
ROBUST_SCALE = 3.0


class RigEdges(NamedTuple):
    """The rig constraints between one frame's seen markers.

    A named tuple, so the kernel takes it as one argument (numba compiles its attribute
    reads away); :func:`refine_marker_poses` hands it on with C-contiguous int64 pairs and
    float64 arrays.

    Attributes
    ----------
    joint_pairs : ndarray, shape (j, 2), int
        ``(parent marker, child marker)`` rows: the parent segment's marker and the child
        segment's marker of a joint between two seen segments.
    joint_in_parent_marker : ndarray, shape (j, 3), metres
        The joint's position in the parent marker's frame.
    origin_in_child_marker : ndarray, shape (j, 3), metres
        The child segment's origin (the joint) in the child marker's frame.
    rigid_pairs : ndarray, shape (r, 2), int
        ``(first marker, other marker)`` rows: two markers of one segment.
    origin_in_first : ndarray, shape (r, 3), metres
        The segment's origin in the first marker's frame.
    origin_in_other : ndarray, shape (r, 3), metres
        The segment's origin in the other marker's frame.
    other_from_first : ndarray, shape (r, 3, 3)
        Rotation of the first marker's frame in the other's (``marker_from_segment`` of
        the other times ``segment_from_marker`` of the first).
    """

    joint_pairs: IntArray
    joint_in_parent_marker: FloatArray
    origin_in_child_marker: FloatArray
    rigid_pairs: IntArray
    origin_in_first: FloatArray
    origin_in_other: FloatArray
    other_from_first: FloatArray


class _CornerTerms(NamedTuple):
    """The reprojection terms of the kernel's ``n`` markers (one argument, as ``RigEdges``).

    Attributes
    ----------
    object_points : ndarray, shape (n, 4, 3), metres
        Each marker's corners in its own frame.
    normalised : ndarray, shape (n, 4, 2)
        The detected corners, undistorted to normalised image coordinates.
    scale : ndarray, shape (2,)
        ``(fx, fy) / corner_sigma_px``: normalised coordinates to corner sigmas.
    """

    object_points: FloatArray
    normalised: FloatArray
    scale: FloatArray


_jit = numba.njit(cache=True, nogil=True)


@_jit
def _rotate(rotation: FloatArray, vector: FloatArray) -> FloatArray:
    out = np.zeros(3)
    for i in range(3):
        out[i] = (
            rotation[i, 0] * vector[0] + rotation[i, 1] * vector[1] + rotation[i, 2] * vector[2]
        )
    return out


@_jit
def _skew_into(out: FloatArray, v: FloatArray, sign: float) -> None:
    """Write ``sign * [v]x`` into ``out`` (3, 3)."""
    out[0, 0], out[0, 1], out[0, 2] = 0.0, -sign * v[2], sign * v[1]
    out[1, 0], out[1, 1], out[1, 2] = sign * v[2], 0.0, -sign * v[0]
    out[2, 0], out[2, 1], out[2, 2] = -sign * v[1], sign * v[0], 0.0


@_jit
def _exp_so3(w: FloatArray) -> FloatArray:
    """Rotation matrix of a rotation vector (Rodrigues)."""
    theta = np.sqrt(w[0] ** 2 + w[1] ** 2 + w[2] ** 2)
    out = np.eye(3)
    if theta < 1e-12:
        return out
    k = np.zeros((3, 3))
    _skew_into(k, w / theta, 1.0)
    return out + np.sin(theta) * k + (1.0 - np.cos(theta)) * (k @ k)


@_jit
def _log_so3(rotation: FloatArray) -> FloatArray:
    """Rotation vector of a rotation matrix (angles below pi)."""
    cos = min(1.0, max(-1.0, (rotation[0, 0] + rotation[1, 1] + rotation[2, 2] - 1.0) / 2.0))
    theta = np.arccos(cos)
    sin = np.sin(theta)
    scale = theta / (2.0 * sin) if sin > 1e-9 else 0.5
    out = np.zeros(3)
    out[0] = (rotation[2, 1] - rotation[1, 2]) * scale
    out[1] = (rotation[0, 2] - rotation[2, 0]) * scale
    out[2] = (rotation[1, 0] - rotation[0, 1]) * scale
    return out


@_jit
def _gap(
    rotation: FloatArray,
    translation: FloatArray,
    a: int,
    b: int,
    point_in_a: FloatArray,
    point_in_b: FloatArray,
) -> FloatArray:
    """Return the camera-frame gap (metres) between a point as markers ``a`` and ``b`` place it."""
    return (
        _rotate(rotation[a], point_in_a)
        + translation[a]
        - _rotate(rotation[b], point_in_b)
        - translation[b]
    )


@_jit
def _pair_residuals(
    rotation: FloatArray,
    translation: FloatArray,
    edges: RigEdges,
    gap_sigma: float,
    rigid_sigma: float,
) -> FloatArray:
    """Rig rows in sigmas, shape (j + 2 r, 3): joint gaps, rigid origin gaps, rigid turns."""
    n_joint, n_rigid = edges.joint_pairs.shape[0], edges.rigid_pairs.shape[0]
    out = np.zeros((n_joint + 2 * n_rigid, 3))
    for e in range(n_joint):
        a, b = edges.joint_pairs[e, 0], edges.joint_pairs[e, 1]
        gap = _gap(
            rotation,
            translation,
            a,
            b,
            edges.joint_in_parent_marker[e],
            edges.origin_in_child_marker[e],
        )
        out[e] = gap / gap_sigma
    for e in range(n_rigid):
        a, b = edges.rigid_pairs[e, 0], edges.rigid_pairs[e, 1]
        gap = _gap(rotation, translation, a, b, edges.origin_in_first[e], edges.origin_in_other[e])
        out[n_joint + e] = gap / gap_sigma
        turn = rotation[b] @ edges.other_from_first[e] @ rotation[a].T
        out[n_joint + n_rigid + e] = _log_so3(turn) / rigid_sigma
    return out


@_jit
def _cost(
    rotation: FloatArray,
    translation: FloatArray,
    corners: _CornerTerms,
    pair_rows: FloatArray,
) -> float:
    """Squared corner residuals plus the rig rows' Cauchy losses; inf behind the camera."""
    total = 0.0
    obj, normalised, scale = corners.object_points, corners.normalised, corners.scale
    for k in range(rotation.shape[0]):
        for c in range(4):
            p = _rotate(rotation[k], obj[k, c]) + translation[k]
            if p[2] <= 0.0:
                return np.inf
            for i in range(2):
                r = (p[i] / p[2] - normalised[k, c, i]) * scale[i]
                total += r * r
    for e in range(pair_rows.shape[0]):
        norm2 = pair_rows[e, 0] ** 2 + pair_rows[e, 1] ** 2 + pair_rows[e, 2] ** 2
        total += ROBUST_SCALE**2 * np.log1p(norm2 / ROBUST_SCALE**2)
    return total


@_jit
def _add_pair(
    jtj: FloatArray,
    jtr: FloatArray,
    a: int,
    b: int,
    residual: FloatArray,
    jac_a: FloatArray,
    jac_b: FloatArray,
) -> None:
    """Add one rig row (3,) with Jacobians (3, 6) of markers ``a`` and ``b``, robustly.

    Written as loops: small matrix products through BLAS cost more than the arithmetic.
    """
    norm2 = residual[0] ** 2 + residual[1] ** 2 + residual[2] ** 2
    weight2 = 1.0 / (1.0 + norm2 / ROBUST_SCALE**2)
    sa, sb = 6 * a, 6 * b
    for i in range(6):
        ga = 0.0
        gb = 0.0
        for r in range(3):
            ga += jac_a[r, i] * residual[r]
            gb += jac_b[r, i] * residual[r]
        jtr[sa + i] += weight2 * ga
        jtr[sb + i] += weight2 * gb
        for j in range(6):
            aa = 0.0
            bb = 0.0
            ab = 0.0
            for r in range(3):
                aa += jac_a[r, i] * jac_a[r, j]
                bb += jac_b[r, i] * jac_b[r, j]
                ab += jac_a[r, i] * jac_b[r, j]
            jtj[sa + i, sa + j] += weight2 * aa
            jtj[sb + i, sb + j] += weight2 * bb
            jtj[sa + i, sb + j] += weight2 * ab
            jtj[sb + j, sa + i] += weight2 * ab


@_jit
def _refine_kernel(
    rotation: FloatArray,
    translation: FloatArray,
    corners: _CornerTerms,
    edges: RigEdges,
    gap_sigma: float,
    rigid_sigma: float,
) -> None:
    """Gauss-Newton with Levenberg damping; ``rotation`` and ``translation`` in place."""
    n = rotation.shape[0]
    obj, normalised, scale = corners.object_points, corners.normalised, corners.scale
    joint_pairs, rigid_pairs = edges.joint_pairs, edges.rigid_pairs
    n_joint, n_rigid = joint_pairs.shape[0], rigid_pairs.shape[0]
    rows = _pair_residuals(rotation, translation, edges, gap_sigma, rigid_sigma)
    current = _cost(rotation, translation, corners, rows)
    damping = 1e-3
    dproj = np.zeros((2, 3))
    dpoint = np.zeros((3, 6))
    jac_a = np.zeros((3, 6))
    jac_b = np.zeros((3, 6))
    skew = np.zeros((3, 3))
    eye = np.eye(3)
    res = np.zeros(2)
    jac = np.zeros((2, 6))
    dpoint[:, 3:] = eye
    for _ in range(MAX_ITERATIONS):
        jtj = np.zeros((6 * n, 6 * n))
        jtr = np.zeros(6 * n)
        for k in range(n):
            s = 6 * k
            for c in range(4):
                rotated = _rotate(rotation[k], obj[k, c])
                p = rotated + translation[k]
                z = p[2]
                dproj[0, 0], dproj[0, 1], dproj[0, 2] = scale[0] / z, 0.0, -scale[0] * p[0] / z**2
                dproj[1, 0], dproj[1, 1], dproj[1, 2] = 0.0, scale[1] / z, -scale[1] * p[1] / z**2
                _skew_into(skew, rotated, -1.0)
                dpoint[:, :3] = skew
                for i in range(2):
                    res[i] = (p[i] / z - normalised[k, c, i]) * scale[i]
                    for j in range(6):
                        jac[i, j] = (
                            dproj[i, 0] * dpoint[0, j]
                            + dproj[i, 1] * dpoint[1, j]
                            + dproj[i, 2] * dpoint[2, j]
                        )
                for i in range(6):
                    jtr[s + i] += jac[0, i] * res[0] + jac[1, i] * res[1]
                    for j in range(6):
                        jtj[s + i, s + j] += jac[0, i] * jac[0, j] + jac[1, i] * jac[1, j]
        for e in range(n_joint):
            a, b = joint_pairs[e, 0], joint_pairs[e, 1]
            _skew_into(
                skew, _rotate(rotation[a], edges.joint_in_parent_marker[e]), -1.0 / gap_sigma
            )
            jac_a[:, :3] = skew
            jac_a[:, 3:] = eye / gap_sigma
            _skew_into(skew, _rotate(rotation[b], edges.origin_in_child_marker[e]), 1.0 / gap_sigma)
            jac_b[:, :3] = skew
            jac_b[:, 3:] = -eye / gap_sigma
            _add_pair(jtj, jtr, a, b, rows[e], jac_a, jac_b)
        for e in range(n_rigid):
            a, b = rigid_pairs[e, 0], rigid_pairs[e, 1]
            _skew_into(skew, _rotate(rotation[a], edges.origin_in_first[e]), -1.0 / gap_sigma)
            jac_a[:, :3] = skew
            jac_a[:, 3:] = eye / gap_sigma
            _skew_into(skew, _rotate(rotation[b], edges.origin_in_other[e]), 1.0 / gap_sigma)
            jac_b[:, :3] = skew
            jac_b[:, 3:] = -eye / gap_sigma
            _add_pair(jtj, jtr, a, b, rows[n_joint + e], jac_a, jac_b)
            # turn = exp(w_b) R_b F R_a^T exp(-w_a): d log / dw is about +I for b, -I for a
            jac_a[:, :] = 0.0
            jac_b[:, :] = 0.0
            jac_a[:, :3] = -eye / rigid_sigma
            jac_b[:, :3] = eye / rigid_sigma
            _add_pair(jtj, jtr, a, b, rows[n_joint + n_rigid + e], jac_a, jac_b)
        damped = np.diag(np.maximum(np.diag(jtj), 1e-9))
        largest = 0.0
        before = current
        while True:
            step: FloatArray = np.linalg.solve(jtj + damping * damped, -jtr)  # type: ignore[assignment]
            new_rotation = np.empty_like(rotation)
            new_translation = np.empty_like(translation)
            for k in range(n):
                new_rotation[k] = _exp_so3(step[6 * k : 6 * k + 3]) @ rotation[k]
                new_translation[k] = translation[k] + step[6 * k + 3 : 6 * k + 6]
            new_rows = _pair_residuals(new_rotation, new_translation, edges, gap_sigma, rigid_sigma)
            new_cost = _cost(new_rotation, new_translation, corners, new_rows)
            if new_cost <= current:
                rotation[:] = new_rotation
                translation[:] = new_translation
                rows, current = new_rows, new_cost
                damping = max(damping / 10.0, 1e-7)
                largest = np.abs(step).max()
                break
            damping *= 10.0
            if damping > 1e4:
                return
        if largest < CONVERGED_STEP or before - current < CONVERGED_COST * before:
            return


def refine_marker_poses(
    camera_from_marker: FloatArray,
    corners: FloatArray,
    sizes: FloatArray,
    camera: CameraModel,
    edges: RigEdges,
    *,
    corner_sigma_px: float,
    gap_sigma_m: float,
    rigid_sigma_rad: float,
) -> tuple[FloatArray, FloatArray]:
    """Refine a frame's marker poses together (see the module docstring).

    Parameters
    ----------
    camera_from_marker : ndarray, shape (n, 4, 4), metres
        Starting poses (the chosen IPPE hypotheses).
    corners : ndarray, shape (n, 4, 2), pixels
        Detected corners, ArUco order.
    sizes : ndarray, shape (n,), metres
        Marker side lengths.
    camera : CameraModel
    edges : RigEdges
        The rig constraints between these markers (its rows index them).
    corner_sigma_px, gap_sigma_m, rigid_sigma_rad : float
        Noise scales of the three kinds of term (pixels, metres, radians).

    Returns
    -------
    camera_from_marker : ndarray, shape (n, 4, 4), metres
        The refined poses.
    reprojection_error : ndarray, shape (n,), pixels
        Each marker's RMS corner error at its refined pose.
    """
    n = len(camera_from_marker)
    rotation = np.ascontiguousarray(camera_from_marker[:, :3, :3], dtype=np.float64)
    translation = np.ascontiguousarray(camera_from_marker[:, :3, 3], dtype=np.float64)
    obj = np.stack([marker_object_points(float(size)) for size in sizes])
    fx, fy = camera.focal_length
    normalised = cv2.undistortPoints(
        corners.reshape(-1, 1, 2).astype(np.float64), camera.camera_matrix, camera.distortion
    ).reshape(n, 4, 2)
    corner_terms = _CornerTerms(
        obj,
        np.ascontiguousarray(normalised, dtype=np.float64),
        np.array([fx, fy]) / corner_sigma_px,
    )
    # one compiled signature: C-contiguous int64 pairs, float64 geometry
    kernel_edges = RigEdges(
        np.ascontiguousarray(edges.joint_pairs, dtype=np.int64),
        np.ascontiguousarray(edges.joint_in_parent_marker, dtype=np.float64),
        np.ascontiguousarray(edges.origin_in_child_marker, dtype=np.float64),
        np.ascontiguousarray(edges.rigid_pairs, dtype=np.int64),
        np.ascontiguousarray(edges.origin_in_first, dtype=np.float64),
        np.ascontiguousarray(edges.origin_in_other, dtype=np.float64),
        np.ascontiguousarray(edges.other_from_first, dtype=np.float64),
    )
    _refine_kernel(
        rotation,
        translation,
        corner_terms,
        kernel_edges,
        float(gap_sigma_m),
        float(rigid_sigma_rad),
    )
    refined = np.repeat(np.eye(4)[None], n, axis=0)
    refined[:, :3, :3] = rotation
    refined[:, :3, 3] = translation
    points = np.einsum("nij,nkj->nki", rotation, obj) + translation[:, None, :]
    image, _ = cv2.projectPoints(
        points.reshape(-1, 3), np.zeros(3), np.zeros(3), camera.camera_matrix, camera.distortion
    )
    error = np.sqrt(((image.reshape(n, 4, 2) - corners) ** 2).sum(axis=2).mean(axis=1))
    return refined, error
