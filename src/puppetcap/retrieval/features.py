"""Per-frame features compared by DTW, computed from the rig's joint angles.

Input everywhere: ``angles`` of shape (n_frames, n_segments, 3), radians, in the rig's layout
(:func:`puppetcap.rig.kinematics.joint_angles_from_rotations`: Euler YXZ of
``parent_from_child`` for the root and 3-DOF joints, ``(hinge, 0, 0)`` for hinges).

Feature kinds (:data:`FEATURES`):

``euler``
    the angles themselves, wrapped to [-pi, pi), shape (n, n_segments, 3), radians;
``euler-velocity``
    ``euler`` with the angles' time derivative appended along the last axis (wrapped
    central differences over :data:`VELOCITY_SPAN` frames on each side, scaled by
    :data:`VELOCITY_WEIGHT`, clipped to [-pi/2, pi/2] so that the wrapped angle costs
    compare them as plain numbers): shape (n, n_segments, 6), radians and radians per
    :data:`VELOCITY_WEIGHT` frames. For continuous input at the database rate only (key
    poses have no velocity); a database's clips each get their own, never across clips.
``euler-centered``
    ``euler`` with the angles' deviation from their local circular mean appended along the
    last axis: shape (n, n_segments, 6), radians. A database clip's mean is taken over a
    window of :data:`CENTER_WINDOW_S` around each frame (the span of a query; the whole clip
    if shorter), a query's over its own known frames. The deviation keeps the movement and
    drops the constant posture that a style (old, tired, proud ...) or a puppeteer's offset
    adds to every frame: measured the largest single gain in ``docs/retrieval.md``.
``euler-centered-velocity``
    both: angle, deviation and velocity, shape (n, n_segments, 9).
``quaternion``
    each joint's ``parent_from_child`` rotation as a unit quaternion (w, x, y, z) with
    ``w >= 0``, shape (n, n_segments, 4);
``position``
    each segment's bone end in the root segment's frame (so independent of where the
    performer faced), divided by the rig's height: shape (n, n_segments, 3), unitless.
``direction``
    each segment's unit bone direction in the root segment's frame: shape
    (n, n_segments, 3), unitless. Unlike Euler angles it never wraps and has no gimbal
    lock; unlike ``position`` a joint's error does not spread down its chain. It ignores the
    twist about the bone.
``swing``
    each segment's unit bone direction in its parent's frame (the root's: in its own
    frame, a constant): the swing of a swing-twist decomposition, joint by joint, so an
    error in one joint stays in that joint. Shape (n, n_segments, 3), unitless.

Measured against each other in ``docs/retrieval.md``: the Euler angles with the wrapped
difference beat the direction kinds and positions on the shared database.

Each local cost of :mod:`puppetcap.retrieval.dtw` goes with one kind (:data:`COST_FEATURE`).
"""

from __future__ import annotations

import numpy as np

from puppetcap.rig.kinematics import (
    EULER_ORDER,
    forward_kinematics,
    joint_quaternions,
    joint_rotations_from_angles,
    rest_pose,
    segment_points,
)
from puppetcap.rig.model import Rig
from puppetcap.skeleton.rotations import euler_from_matrix, matrix_from_euler

#: Kinds made of Euler-angle parts, each (n, n_segments, 3), concatenated on the last axis.
EULER_PARTS = {
    "euler": ("angle",),
    "euler-velocity": ("angle", "velocity"),
    "euler-centered": ("angle", "centered"),
    "euler-centered-velocity": ("angle", "centered", "velocity"),
}

FEATURES = (
    *EULER_PARTS,
    "quaternion",
    "position",
    "direction",
    "swing",
)

#: Frames on each side of a frame for the velocity of ``euler-velocity``.
VELOCITY_SPAN = 2
#: Scale of the velocity in ``euler-velocity``: change over this many frames.
VELOCITY_WEIGHT = 3.0
#: Window of the local mean of a database clip's ``centered`` part, seconds.
CENTER_WINDOW_S = 4.0

#: ``camera_from_world`` rotation of a level camera facing the puppet (world x = the
#: puppet's left, y = up, z = towards the camera; OpenCV camera x right, y down, z forward):
#: what a query's root orientation is taken relative to when only the camera's is known.
LEVEL_CAMERA_FROM_WORLD = np.diag([1.0, -1.0, -1.0])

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


def compute_features(
    rig: Rig,
    angles: np.ndarray,
    kind: str,
    clips: tuple[np.ndarray, np.ndarray] | None = None,
    known: np.ndarray | None = None,
    center_window: int = 0,
) -> np.ndarray:
    """Features of one kind from joint angles.

    Parameters
    ----------
    rig : Rig
    angles : ndarray, shape (n_frames, n_segments, 3), radians
    kind : str
        One of :data:`FEATURES`.
    clips : (offsets, lengths), ndarray of int each, optional
        The frames hold these clips back to back (a database): velocities and local means
        never cross a clip boundary. Default: one query.
    known : ndarray, shape (n_frames, n_segments), bool, optional
        Without ``clips``: the frames whose joints take part in a query's mean (default all).
    center_window : int, frames
        With ``clips``: the local mean's window (0 or longer than a clip: the whole clip).

    Returns
    -------
    ndarray, shape (n_frames, n_segments, 3 or 4), float64
    """
    a = np.asarray(angles, dtype=np.float64)
    if kind in EULER_PARTS:
        wrapped = np.asarray((a + np.pi) % (2.0 * np.pi) - np.pi)
        parts = []
        for part in EULER_PARTS[kind]:
            if part == "angle":
                parts.append(wrapped)
            elif part == "velocity":
                parts.append(_per_clip_velocity(wrapped, clips, wrap=True))
            elif clips is None:
                parts.append(_centered(wrapped, known))
            else:
                parts.append(_per_clip_centered(wrapped, clips, center_window))
        return np.concatenate(parts, axis=2)
    rotations = joint_rotations_from_angles(rig, a)
    if kind == "quaternion":
        return np.asarray(joint_quaternions(rotations))
    if kind == "position":
        rotations = rotations.copy()
        rotations[:, 0] = np.eye(3)
        poses = forward_kinematics(rig, rotations, np.zeros(3))
        _, ends = segment_points(rig, poses)
        return np.asarray(ends / rig_height(rig))
    if kind == "swing":
        bone = np.stack([seg.direction for seg in rig.segments])
        swing = np.einsum("fsij,sj->fsi", rotations, bone)
        swing[:, 0] = bone[0]
        return np.asarray(swing)
    if kind == "direction":
        rotations = rotations.copy()
        rotations[:, 0] = np.eye(3)
        poses = forward_kinematics(rig, rotations, np.zeros(3))
        bone = np.stack([seg.direction for seg in rig.segments])
        return np.asarray(np.einsum("fsij,sj->fsi", poses[..., :3, :3], bone))
    raise ValueError(f"feature kind must be one of {', '.join(FEATURES)}, got {kind!r}")


def _centered(values: np.ndarray, known: np.ndarray | None = None) -> np.ndarray:
    """Return wrapped deviation of each angle from its circular mean over the ``known`` frames."""
    w = np.ones(values.shape[:2]) if known is None else known.astype(np.float64)
    w = w[..., None]
    mean = np.arctan2((np.sin(values) * w).sum(axis=0), (np.cos(values) * w).sum(axis=0))
    return np.asarray((values - mean[None] + np.pi) % (2.0 * np.pi) - np.pi)


def _moving_centered(values: np.ndarray, window: int) -> np.ndarray:
    """Return each frame's wrapped deviation from the circular mean around it.

    The mean is over the ``window`` frames around each frame (shifted inside the clip at
    its ends).
    """
    n = values.shape[0]
    if window <= 0 or window >= n:
        return _centered(values)
    half = window // 2
    s = np.concatenate([np.zeros((1,) + values.shape[1:]), np.cumsum(np.sin(values), axis=0)])
    c = np.concatenate([np.zeros((1,) + values.shape[1:]), np.cumsum(np.cos(values), axis=0)])
    idx = np.arange(n)
    lo = np.clip(idx - half, 0, n - window)
    hi = lo + window
    mean = np.arctan2(s[hi] - s[lo], c[hi] - c[lo])
    return np.asarray((values - mean + np.pi) % (2.0 * np.pi) - np.pi)


def _per_clip_centered(
    values: np.ndarray, clips: tuple[np.ndarray, np.ndarray], window: int
) -> np.ndarray:
    out = np.zeros_like(values)
    for off, n in zip(clips[0], clips[1], strict=True):
        out[off : off + n] = _moving_centered(values[off : off + n], window)
    return out


def _per_clip_velocity(
    values: np.ndarray, clips: tuple[np.ndarray, np.ndarray] | None, wrap: bool = False
) -> np.ndarray:
    if clips is None:
        return feature_velocity(values, wrap)
    velocity = np.zeros_like(values)
    for off, n in zip(clips[0], clips[1], strict=True):
        velocity[off : off + n] = feature_velocity(values[off : off + n], wrap)
    return velocity


def feature_velocity(values: np.ndarray, wrap: bool = False) -> np.ndarray:
    """Scaled central-difference velocity of per-frame features (see ``euler-velocity``).

    Parameters
    ----------
    values : ndarray, shape (n_frames, n_segments, n_dims)
    wrap : bool
        The values are angles: differences wrap to [-pi, pi).

    Returns
    -------
    ndarray, shape (n_frames, n_segments, n_dims), per :data:`VELOCITY_WEIGHT` frames
    """
    n = values.shape[0]
    idx = np.arange(n)
    ahead = values[np.minimum(idx + VELOCITY_SPAN, n - 1)]
    behind = values[np.maximum(idx - VELOCITY_SPAN, 0)]
    span = np.maximum(
        np.minimum(idx + VELOCITY_SPAN, n - 1) - np.maximum(idx - VELOCITY_SPAN, 0), 1
    )
    difference = ahead - behind
    if wrap:
        difference = (difference + np.pi) % (2.0 * np.pi) - np.pi
    velocity = difference * (VELOCITY_WEIGHT / span)[:, None, None]
    if wrap:
        # the angle costs wrap differences at pi: keep two velocities' difference below it
        velocity = np.clip(velocity, -np.pi / 2, np.pi / 2)
    return np.asarray(velocity)


def root_angles_in_world(
    camera_root_angles: np.ndarray,
    camera_from_world: np.ndarray = LEVEL_CAMERA_FROM_WORLD,
) -> np.ndarray:
    """Root Euler YXZ angles relative to the world from ones relative to the camera.

    The pose stage gives the root's orientation as ``camera_from_root``; the database holds
    ``world_from_root`` (y up). Comparing the root's lean needs the latter.

    Parameters
    ----------
    camera_root_angles : ndarray, shape (n_frames, 3), radians
        Euler YXZ of ``camera_from_root``; rows with NaN (unknown) stay NaN.
    camera_from_world : ndarray, shape (3, 3)
        Rotation; default a level camera facing the puppet (:data:`LEVEL_CAMERA_FROM_WORLD`).

    Returns
    -------
    ndarray, shape (n_frames, 3), radians
        Euler YXZ of ``world_from_root``.
    """
    a = np.asarray(camera_root_angles, dtype=np.float64)
    finite = np.all(np.isfinite(a), axis=1)
    out = np.full_like(a, np.nan)
    camera_from_root = matrix_from_euler(a[finite], EULER_ORDER)
    world_from_root = np.asarray(camera_from_world, dtype=np.float64).T @ camera_from_root
    out[finite] = euler_from_matrix(world_from_root, EULER_ORDER)
    return out
