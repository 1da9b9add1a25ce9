"""Per-frame features compared by DTW, computed from the rig's joint angles.

Input everywhere: ``angles`` of shape (n_frames, n_segments, 3), radians, in the rig's layout
(:func:`puppetcap.rig.kinematics.joint_angles_from_rotations`: Euler YXZ of
``parent_from_child`` for the root and 3-DOF joints, ``(hinge, 0, 0)`` for hinges).

Feature kinds (:data:`FEATURES`):

``euler``
    the angles themselves, wrapped to [-pi, pi), shape (n, n_segments, 3), radians;
``quaternion``
    each joint's ``parent_from_child`` rotation as a unit quaternion (w, x, y, z) with
    ``w >= 0``, shape (n, n_segments, 4);
``position``
    each segment's bone end in the root segment's frame (so independent of where the
    performer faced), divided by the rig's height: shape (n, n_segments, 3), unitless.

Each local cost of :mod:`puppetcap.retrieval.dtw` goes with one kind (:data:`COST_FEATURE`).
"""

from __future__ import annotations

import numpy as np

from puppetcap.rig.kinematics import (
    forward_kinematics,
    joint_quaternions,
    joint_rotations_from_angles,
    rest_pose,
    segment_points,
)
from puppetcap.rig.model import Rig

FEATURES = ("euler", "quaternion", "position")

#: The feature kind each local cost compares.
COST_FEATURE = {
    "canberra-paper": "euler",
    "canberra": "euler",
    "l1": "euler",
    "geodesic": "quaternion",
    "euclidean": "position",
}


def rig_height(rig: Rig) -> float:
    """Vertical extent of the rig's rest pose, metres."""
    joints, ends = segment_points(rig, rest_pose(rig))
    ys = np.concatenate([joints[:, 1], ends[:, 1]])
    return float(max(ys.max() - ys.min(), 1e-9))


def compute_features(rig: Rig, angles: np.ndarray, kind: str) -> np.ndarray:
    """Features of one kind from joint angles.

    Parameters
    ----------
    rig : Rig
    angles : ndarray, shape (n_frames, n_segments, 3), radians
    kind : str
        One of :data:`FEATURES`.

    Returns
    -------
    ndarray, shape (n_frames, n_segments, 3 or 4), float64
    """
    a = np.asarray(angles, dtype=np.float64)
    if kind == "euler":
        return np.asarray((a + np.pi) % (2.0 * np.pi) - np.pi)
    rotations = joint_rotations_from_angles(rig, a)
    if kind == "quaternion":
        return np.asarray(joint_quaternions(rotations))
    if kind == "position":
        rotations = rotations.copy()
        rotations[:, 0] = np.eye(3)
        poses = forward_kinematics(rig, rotations, np.zeros(3))
        _, ends = segment_points(rig, poses)
        return np.asarray(ends / rig_height(rig))
    raise ValueError(f"feature kind must be one of {', '.join(FEATURES)}, got {kind!r}")
