"""Synthetic marker observations: a virtual camera in front of a posed rig, with noise.

Used by ``puppetcap eval occlusion``, the calibration tests and the benchmark.
Conventions: metres, radians, column vectors; camera frame = OpenCV (x right, y down,
z forward); marker frame = OpenCV ArUco (z out of the paper).

Noise model (:class:`MarkerNoise`), per marker and frame: the position gets isotropic
Gaussian noise with an RMS 3D error of ``position_sigma`` (default 1 mm, i.e.
``position_sigma / sqrt(3)`` per axis) and the orientation a rotation by an isotropic
Gaussian rotation vector with an RMS angle of ``rotation_sigma`` (default 1 degree), both
multiplied by ``1 / max(cos(view), min_cos)`` where ``view`` is the angle between the
marker's normal and the direction to the camera: markers seen at grazing angles are
measured worse (at 60 degrees twice, capped at ``1 / min_cos`` = 5x). Markers facing away
are still reported (capped), so the number of hidden markers is exactly the number hidden.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from puppetcap.rig.kinematics import transform
from puppetcap.rig.model import Rig
from puppetcap.skeleton.model import FloatArray
from puppetcap.skeleton.rotations import matrix_from_axis_angle


@dataclass(frozen=True)
class MarkerNoise:
    """Noise of a marker pose measurement (see the module docstring).

    Attributes
    ----------
    position_sigma : float, metres
        RMS 3D position error at frontal view.
    rotation_sigma : float, radians
        RMS rotation angle error at frontal view.
    min_cos : float
        Cap of the grazing-angle factor ``1 / max(cos(view), min_cos)``.
    """

    position_sigma: float = 1e-3
    rotation_sigma: float = float(np.radians(1.0))
    min_cos: float = 0.2

    def describe(self) -> str:
        """One line for reports."""
        return (
            f"{self.position_sigma * 1e3:g} mm and {np.degrees(self.rotation_sigma):g} deg RMS per "
            f"marker at frontal view, times 1/cos(view angle) (at most {1 / self.min_cos:g}x)"
        )


NO_NOISE = MarkerNoise(0.0, 0.0)


def camera_in_front(
    target: ArrayLike, distance: float = 0.6, height: float = 0.0, azimuth: float = 0.0
) -> FloatArray:
    """``camera_from_world`` for a camera looking at ``target`` from the front (+z side).

    Parameters
    ----------
    target : array_like, shape (3,), metres
        World point the optical axis goes through (y is up in the world).
    distance : float, metres
    height : float, metres
        Camera height above ``target``.
    azimuth : float, radians
        Rotation of the camera position about the world's vertical axis.

    Returns
    -------
    ndarray, shape (4, 4)
    """
    tgt = np.asarray(target, dtype=np.float64)
    eye = tgt + np.array(
        [distance * np.sin(azimuth), height, distance * np.cos(azimuth)], dtype=np.float64
    )
    forward = tgt - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    world_from_camera_rot = np.stack([right, down, forward], axis=-1)
    rot = world_from_camera_rot.T
    return transform(rot, -rot @ eye)


def noisy_marker_poses(
    camera_from_marker: ArrayLike, noise: MarkerNoise, rng: np.random.Generator
) -> FloatArray:
    """Add measurement noise to exact marker poses.

    Parameters
    ----------
    camera_from_marker : array_like, shape (..., 4, 4), metres
    noise : MarkerNoise
    rng : numpy.random.Generator

    Returns
    -------
    ndarray, shape (..., 4, 4)
    """
    m = np.array(camera_from_marker, dtype=np.float64)
    normal = m[..., :3, 2]
    to_camera = -m[..., :3, 3]
    to_camera /= np.linalg.norm(to_camera, axis=-1, keepdims=True)
    cos = np.sum(normal * to_camera, axis=-1)
    gain = 1.0 / np.maximum(cos, noise.min_cos)
    shape = m.shape[:-2]
    per_axis = 1.0 / np.sqrt(3.0)
    turn = rng.normal(size=shape + (3,)) * (per_axis * noise.rotation_sigma * gain)[..., None]
    angle = np.linalg.norm(turn, axis=-1)
    m[..., :3, :3] = matrix_from_axis_angle(turn, angle) @ m[..., :3, :3]
    m[..., :3, 3] += (
        rng.normal(size=shape + (3,)) * (per_axis * noise.position_sigma * gain)[..., None]
    )
    return m


def observe(
    rig: Rig,
    camera_from_world: ArrayLike,
    world_from_segment: ArrayLike,
    noise: MarkerNoise = NO_NOISE,
    rng: np.random.Generator | None = None,
) -> FloatArray:
    """Marker poses the camera would measure for a posed rig.

    Parameters
    ----------
    rig : Rig
    camera_from_world : array_like, shape (4, 4)
    world_from_segment : array_like, shape (..., n_segments, 4, 4), metres
    noise : MarkerNoise
    rng : numpy.random.Generator, optional
        Needed when ``noise`` is not zero.

    Returns
    -------
    ndarray, shape (..., n_segments, 4, 4)
        ``camera_from_marker`` in segment order (``rig.marker_ids``).
    """
    exact = (
        np.asarray(camera_from_world, dtype=np.float64)
        @ np.asarray(world_from_segment, dtype=np.float64)
        @ rig.segment_from_marker
    )
    if noise.position_sigma == 0 and noise.rotation_sigma == 0:
        return exact
    return noisy_marker_poses(exact, noise, rng if rng is not None else np.random.default_rng())


def random_joint_rotations(
    rig: Rig, n_frames: int, rng: np.random.Generator, spread: float = 0.6
) -> FloatArray:
    """Random joint rotations for test poses.

    3-DOF joints turn by a Gaussian rotation vector of ``spread`` radians per axis, hinges
    uniformly within their limits (or ``[-spread, spread]`` without limits), the root
    uniformly at random about the vertical axis and up to ``spread / 2`` off it.

    Returns
    -------
    ndarray, shape (n_frames, n_segments, 3, 3)
    """
    out = np.empty((n_frames, rig.n_segments, 3, 3))
    for s, seg in enumerate(rig.segments):
        if seg.dof == 1:
            lo, hi = (-spread, spread) if seg.limits is None else seg.limits[0]
            angle = rng.uniform(lo, hi, n_frames)
            out[:, s] = matrix_from_axis_angle(np.broadcast_to(seg.axis, (n_frames, 3)), angle)
        elif seg.dof == 3:
            turn = rng.normal(size=(n_frames, 3)) * spread
            out[:, s] = matrix_from_axis_angle(turn, np.linalg.norm(turn, axis=1))
        else:
            tilt = rng.normal(size=(n_frames, 3)) * spread / 2
            tilt[:, 1] = 0.0
            yaw = rng.uniform(-np.pi, np.pi, n_frames)
            out[:, s] = matrix_from_axis_angle(
                np.broadcast_to([0.0, 1.0, 0.0], (n_frames, 3)), yaw
            ) @ matrix_from_axis_angle(tilt, np.linalg.norm(tilt, axis=1))
    return out


def puppet_in_front(
    world_from_segment: ArrayLike, distance: float = 0.6, height: float = 0.05
) -> FloatArray:
    """Hold a posed rig in front of a camera, facing it, as a user would.

    Each frame's pose is moved so that the root joint is at the world origin and the root's
    heading (its ``z`` axis projected on the floor) points along world ``+z``; the camera
    (:func:`camera_in_front`) looks at the origin from ``distance`` away, ``height`` above.
    Relative joint rotations are unchanged.

    Parameters
    ----------
    world_from_segment : array_like, shape (..., n_segments, 4, 4), metres
        E.g. :attr:`puppetcap.rig.RigPose.world_from_segment` (y up).
    distance, height : float, metres

    Returns
    -------
    ndarray, shape (..., n_segments, 4, 4)
        ``camera_from_segment``.
    """
    w = np.asarray(world_from_segment, dtype=np.float64)
    forward = w[..., 0, :3, 2]
    yaw = np.arctan2(forward[..., 0], forward[..., 2])
    turn = matrix_from_axis_angle(np.broadcast_to([0.0, 1.0, 0.0], yaw.shape + (3,)), -yaw)
    recentre = transform(turn, -np.einsum("...ij,...j->...i", turn, w[..., 0, :3, 3]))
    camera = camera_in_front(np.zeros(3), distance, height)
    out: FloatArray = camera @ recentre[..., None, :, :] @ w
    return out
