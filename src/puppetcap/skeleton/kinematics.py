"""Forward kinematics and resampling, vectorised over frames.

World frame: the motion file's own axes and units (see :mod:`puppetcap.skeleton.model`).
The loop runs over joints (tens), never over frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from puppetcap.skeleton.errors import SkeletonError
from puppetcap.skeleton.model import FloatArray, Motion
from puppetcap.skeleton.rotations import (
    quaternion_apply,
    quaternion_multiply,
    quaternion_normalize,
    quaternion_slerp,
)


@dataclass(frozen=True, eq=False)
class WorldPose:
    """World transforms of every joint over frames.

    Attributes
    ----------
    positions : ndarray, shape (n_frames, n_joints, 3), file units
        ``world_from_joint`` translation.
    rotations : ndarray, shape (n_frames, n_joints, 4), quaternion (w, x, y, z)
        ``world_from_joint`` rotation.
    """

    positions: FloatArray
    rotations: FloatArray


def forward_kinematics(motion: Motion) -> WorldPose:
    """World positions and orientations of all joints for all frames.

    Parameters
    ----------
    motion : Motion

    Returns
    -------
    WorldPose
    """
    skel = motion.skeleton
    n_f, n_j = motion.n_frames, skel.n_joints
    positions = np.empty((n_f, n_j, 3))
    rotations = np.empty((n_f, n_j, 4))
    local = quaternion_multiply(skel.rest_rotations[None, :, :], motion.local_rotations)
    for j in range(n_j):
        p = skel.parents[j]
        if p < 0:
            rotations[:, j] = local[:, j]
            positions[:, j] = motion.local_translations[:, j]
        else:
            rotations[:, j] = quaternion_multiply(rotations[:, p], local[:, j])
            positions[:, j] = positions[:, p] + quaternion_apply(
                rotations[:, p], motion.local_translations[:, j]
            )
    return WorldPose(positions, quaternion_normalize(rotations))


def end_site_positions(motion: Motion, pose: WorldPose | None = None) -> dict[int, FloatArray]:
    """World positions of the skeleton's end sites.

    Returns
    -------
    dict of int to ndarray, shape (n_frames, 3), file units
        Keyed by the joint each end site hangs on.
    """
    pose = forward_kinematics(motion) if pose is None else pose
    return {
        j: pose.positions[:, j] + quaternion_apply(pose.rotations[:, j], off)
        for j, off in motion.skeleton.end_sites.items()
    }


def resample(motion: Motion, fps: float) -> Motion:
    """Resample a motion to another frame rate.

    Rotations are interpolated with slerp, translations linearly. The new motion spans the
    same time range ``[0, (n_frames - 1) * frame_time]``.

    Parameters
    ----------
    motion : Motion
    fps : float
        Target frames per second (> 0).

    Returns
    -------
    Motion
    """
    if not fps > 0:
        raise SkeletonError(f"fps must be positive, got {fps}")
    n = motion.n_frames
    span = (n - 1) * motion.frame_time
    n_new = int(np.floor(span * fps + 1e-9)) + 1
    t_src = np.arange(n_new) / fps / motion.frame_time
    i0 = np.clip(np.floor(t_src).astype(np.int64), 0, n - 1)
    i1 = np.clip(i0 + 1, 0, n - 1)
    w = (t_src - i0)[:, None]
    rot = quaternion_slerp(
        motion.local_rotations[i0],
        motion.local_rotations[i1],
        np.broadcast_to(w, (n_new, 1)) * np.ones((1, motion.skeleton.n_joints)),
    )
    trans = (1.0 - w[..., None]) * motion.local_translations[i0] + w[
        ..., None
    ] * motion.local_translations[i1]
    return Motion(motion.skeleton, rot, trans, 1.0 / fps, motion.name)
