"""Rig forward kinematics and the joint-angle representation, vectorised over frames.

Frames and conventions (see :mod:`puppetcap.rig.model`): column vectors, ``a_from_b``,
metres, radians. ``joint_rotations[..., s]`` is the rotation part of ``parent_from_child``
for segment ``s``; for the root it is the rotation of ``reference_from_root`` (the world
for motions, the camera for marker observations).

Joint angles, shape ``(..., n_segments, 3)``, radians:

- root and 3-DOF joints: Euler YXZ of the joint rotation, ``R = Ry(a[0]) @ Rx(a[1]) @
  Rz(a[2])`` (:func:`puppetcap.skeleton.rotations.euler_from_matrix` with ``"YXZ"``; see
  :mod:`puppetcap.pose.euler` for how this relates to the paper's Eq. 2-6);
- 1-DOF hinges: ``a[0]`` is the signed hinge angle about the rig's axis (right hand rule),
  ``a[1] = a[2] = 0``. Every rig reports hinges the same way, so the layout does not
  depend on which axis a hinge turns about.

Unknown joints carry NaN in all three components.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from puppetcap.rig.model import Rig
from puppetcap.skeleton.model import FloatArray
from puppetcap.skeleton.rotations import (
    euler_from_matrix,
    matrix_from_axis_angle,
    matrix_from_euler,
    quaternion_from_matrix,
)

EULER_ORDER = "YXZ"


def transform(rotation: ArrayLike, translation: ArrayLike) -> FloatArray:
    """Homogeneous 4x4 transforms from rotations (..., 3, 3) and translations (..., 3)."""
    rot = np.asarray(rotation, dtype=np.float64)
    trans = np.asarray(translation, dtype=np.float64)
    shape = np.broadcast_shapes(rot.shape[:-2], trans.shape[:-1])
    out = np.zeros(shape + (4, 4))
    out[..., :3, :3] = rot
    out[..., :3, 3] = trans
    out[..., 3, 3] = 1.0
    return out


def invert_transform(a_from_b: ArrayLike) -> FloatArray:
    """``b_from_a`` for rigid transforms ``a_from_b``, shape (..., 4, 4)."""
    m = np.asarray(a_from_b, dtype=np.float64)
    rot_t = np.swapaxes(m[..., :3, :3], -1, -2)
    return transform(rot_t, -np.einsum("...ij,...j->...i", rot_t, m[..., :3, 3]))


def hinge_angle(rig: Rig, segment: int, rotation: ArrayLike) -> FloatArray:
    """Signed angle of the twist of ``rotation`` about the segment's hinge axis.

    This is the swing-twist decomposition's twist: exact for a pure hinge rotation, and the
    closest hinge angle for any other rotation (e.g. a motion-capture elbow).

    Parameters
    ----------
    rig : Rig
    segment : int
        A 1-DOF segment.
    rotation : array_like, shape (..., 3, 3)

    Returns
    -------
    ndarray, shape (...), radians in (-pi, pi]
    """
    q = quaternion_from_matrix(rotation)
    axis = rig.segments[segment].axis
    along = q[..., 1:] @ axis
    angle = 2.0 * np.arctan2(along, q[..., 0])
    out: FloatArray = np.where(angle > np.pi, angle - 2 * np.pi, angle)
    return out


def hinge_matrix(rig: Rig, segment: int, angle: ArrayLike) -> FloatArray:
    """Rotation matrices of the segment's hinge at ``angle`` (radians), shape (..., 3, 3)."""
    a = np.asarray(angle, dtype=np.float64)
    return matrix_from_axis_angle(np.broadcast_to(rig.segments[segment].axis, a.shape + (3,)), a)


def constrain_rotations(rig: Rig, joint_rotations: ArrayLike, clamp: bool = True) -> FloatArray:
    """Replace each hinge's rotation by its closest hinge rotation (optionally clamped).

    Parameters
    ----------
    rig : Rig
    joint_rotations : array_like, shape (..., n_segments, 3, 3)
    clamp : bool
        Clamp hinge angles to the segment's limits when it has some.

    Returns
    -------
    ndarray, shape (..., n_segments, 3, 3)
    """
    out = np.array(joint_rotations, dtype=np.float64)
    for s, seg in enumerate(rig.segments):
        if seg.dof != 1:
            continue
        angle = hinge_angle(rig, s, out[..., s, :, :])
        if clamp and seg.limits is not None:
            angle = np.clip(angle, seg.limits[0, 0], seg.limits[0, 1])
        out[..., s, :, :] = hinge_matrix(rig, s, angle)
    return out


def forward_kinematics(
    rig: Rig, joint_rotations: ArrayLike, root_translation: ArrayLike
) -> FloatArray:
    """``reference_from_segment`` for all segments from joint rotations.

    Parameters
    ----------
    rig : Rig
    joint_rotations : array_like, shape (..., n_segments, 3, 3)
        ``parent_from_child`` rotations; index 0 is ``reference_from_root``.
    root_translation : array_like, shape (..., 3), metres
        Position of the root joint in the reference frame.

    Returns
    -------
    ndarray, shape (..., n_segments, 4, 4), metres
    """
    rot = np.asarray(joint_rotations, dtype=np.float64)
    root_t = np.asarray(root_translation, dtype=np.float64)
    shape = np.broadcast_shapes(rot.shape[:-3], root_t.shape[:-1])
    n = rig.n_segments
    world_rot = np.empty(shape + (n, 3, 3))
    world_pos = np.empty(shape + (n, 3))
    for s, seg in enumerate(rig.segments):
        if seg.parent < 0:
            world_rot[..., s, :, :] = rot[..., s, :, :]
            world_pos[..., s, :] = root_t
        else:
            p = seg.parent
            world_rot[..., s, :, :] = world_rot[..., p, :, :] @ rot[..., s, :, :]
            world_pos[..., s, :] = world_pos[..., p, :] + world_rot[..., p, :, :] @ seg.position
    return transform(world_rot, world_pos)


def joint_rotations_from_poses(rig: Rig, reference_from_segment: ArrayLike) -> FloatArray:
    """``parent_from_child`` rotations (paper Eq. 1) from segment poses.

    Parameters
    ----------
    rig : Rig
    reference_from_segment : array_like, shape (..., n_segments, 4, 4)
        Or only the rotations, shape (..., n_segments, 3, 3).

    Returns
    -------
    ndarray, shape (..., n_segments, 3, 3)
        Index 0 is ``reference_from_root``. NaN poses give NaN rotations.
    """
    m = np.asarray(reference_from_segment, dtype=np.float64)[..., :3, :3]
    parents = rig.parents
    out = m.copy()
    child = np.flatnonzero(parents >= 0)
    out[..., child, :, :] = np.swapaxes(m[..., parents[child], :, :], -1, -2) @ m[..., child, :, :]
    return out


def joint_angles_from_rotations(rig: Rig, joint_rotations: ArrayLike) -> FloatArray:
    """Joint angles in the module's layout from joint rotations.

    Parameters
    ----------
    rig : Rig
    joint_rotations : array_like, shape (..., n_segments, 3, 3)

    Returns
    -------
    ndarray, shape (..., n_segments, 3), radians
        Euler YXZ for the root and 3-DOF joints, ``(hinge, 0, 0)`` for hinges.
    """
    rot = np.asarray(joint_rotations, dtype=np.float64)
    angles = euler_from_matrix(rot, EULER_ORDER)
    for s, seg in enumerate(rig.segments):
        if seg.dof == 1:
            hinge = hinge_angle(rig, s, rot[..., s, :, :])
            angles[..., s, 0] = hinge
            angles[..., s, 1:] = np.where(np.isnan(hinge), np.nan, 0.0)[..., None]
    return angles


def joint_rotations_from_angles(rig: Rig, joint_angles: ArrayLike) -> FloatArray:
    """Inverse of :func:`joint_angles_from_rotations`, shape (..., n_segments, 3, 3)."""
    a = np.asarray(joint_angles, dtype=np.float64)
    out = matrix_from_euler(a, EULER_ORDER)
    for s, seg in enumerate(rig.segments):
        if seg.dof == 1:
            out[..., s, :, :] = hinge_matrix(rig, s, a[..., s, 0])
    return out


def joint_quaternions(joint_rotations: ArrayLike) -> FloatArray:
    """Quaternions (w, x, y, z), ``w >= 0``, of joint rotations, shape (..., n_segments, 4)."""
    return quaternion_from_matrix(joint_rotations)


def rest_pose(rig: Rig) -> FloatArray:
    """``world_from_segment`` of the rest pose (all joints identity), shape (n_segments, 4, 4)."""
    rot = np.broadcast_to(np.eye(3), (rig.n_segments, 3, 3))
    return forward_kinematics(rig, rot, rig.segments[0].position)


def segment_points(rig: Rig, reference_from_segment: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Joint and bone-end positions of every segment.

    Returns
    -------
    joints : ndarray, shape (..., n_segments, 3), metres
    ends : ndarray, shape (..., n_segments, 3), metres
    """
    m = np.asarray(reference_from_segment, dtype=np.float64)
    ends_local = np.stack([s.end for s in rig.segments])
    ends = m[..., :3, 3] + np.einsum("...ij,...j->...i", m[..., :3, :3], ends_local)
    return m[..., :3, 3], ends
