"""ASF/AMC to skeletons and motions: an ASF skeleton and its AMC frames.

Conventions as in :mod:`puppetcap.formats.asfamc` (axis frames, degrees in the file,
radians and quaternions ``(w, x, y, z)`` in memory).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from puppetcap.formats.asfamc import _AXIS_OF, CMU_FPS, ROOT, Amc, Asf, read_amc, read_asf
from puppetcap.skeleton.model import FloatArray, Motion, Skeleton
from puppetcap.skeleton.rotations import (
    quaternion_apply,
    quaternion_conjugate,
    quaternion_from_euler,
    quaternion_multiply,
    quaternion_normalize,
)


def _fixed_axes_quaternion(angles_xyz: FloatArray, order: str) -> FloatArray:
    """Rotation from x, y, z angles applied about fixed axes in ``order`` (first first).

    Parameters
    ----------
    angles_xyz : ndarray, shape (..., 3), radians
        Angles about x, y and z.
    order : str
        E.g. ``"XYZ"``: ``R = R_Z @ R_Y @ R_X``.

    Returns
    -------
    ndarray, shape (..., 4), quaternion (w, x, y, z)
    """
    reversed_order = order[::-1].upper()
    index = [_AXIS_OF[c.lower()] for c in reversed_order]
    return quaternion_from_euler(angles_xyz[..., index], reversed_order)


def _axis_frames(asf: Asf, names: tuple[str, ...]) -> FloatArray:
    """``C_j`` for each joint (world from axis frame), shape (n_joints, 4)."""
    frames = np.empty((len(names), 4))
    for j, name in enumerate(names):
        if name == ROOT:
            frames[j] = _fixed_axes_quaternion(asf.root.orientation, asf.root.axis)
        else:
            bone = asf.bones[name]
            frames[j] = _fixed_axes_quaternion(bone.axis, bone.axis_order)
    return frames


def asf_to_skeleton(asf: Asf) -> Skeleton:
    """Return the ASF rest pose as a :class:`~puppetcap.skeleton.model.Skeleton`.

    Joint 0 is ``"root"``; joint ``j`` is bone ``j``'s start with the bone's axis frame.
    See the module docstring for the formulas.

    Parameters
    ----------
    asf : Asf

    Returns
    -------
    Skeleton
        ``rest_rotations[j] = C_parent^-1 C_j``, offsets and end sites in file units,
        ``metres_per_unit = 0.0254 / length``.
    """
    names = asf.joint_names
    index = {name: j for j, name in enumerate(names)}
    parent_of = asf.parent_of
    parents = np.array([-1] + [index[parent_of[n]] for n in names[1:]], dtype=np.int64)
    frames = _axis_frames(asf, names)
    rest = np.empty((len(names), 4))
    offsets = np.zeros((len(names), 3))
    rest[0] = frames[0]
    offsets[0] = asf.root.position
    for j in range(1, len(names)):
        p = int(parents[j])
        inverse_parent = quaternion_conjugate(frames[p])
        rest[j] = quaternion_multiply(inverse_parent, frames[j])
        if p > 0:
            offsets[j] = quaternion_apply(inverse_parent, asf.bones[names[p]].vector)
    end_sites = {
        j: quaternion_apply(quaternion_conjugate(frames[j]), asf.bones[name].vector)
        for j, name in enumerate(names)
        if j > 0 and not asf.children.get(name)
    }
    return Skeleton(
        names=names,
        parents=parents,
        offsets=offsets,
        rest_rotations=quaternion_normalize(rest),
        end_sites=end_sites,
        metres_per_unit=asf.units.metres_per_unit,
    )


def _dof_motion(
    values: FloatArray, dof: tuple[str, ...], n_frames: int
) -> tuple[FloatArray, FloatArray]:
    """Rotation ``M`` and translation ``t`` per frame from one bone's dof values.

    Parameters
    ----------
    values : ndarray, shape (n_frames, n_dof)
        Radians for rotations, file units for translations.
    dof : tuple of str
        Lower-case dof names in value order; rotations applied in this order.
    n_frames : int

    Returns
    -------
    rotation : ndarray, shape (n_frames, 4), quaternion
    translation : ndarray, shape (n_frames, 3), file units
    """
    rotation: FloatArray = np.zeros((n_frames, 4))
    rotation[:, 0] = 1.0
    translation: FloatArray = np.zeros((n_frames, 3))
    for k, d in enumerate(dof):
        axis = _AXIS_OF[d[1]]
        if d[0] == "t":
            translation[:, axis] = values[:, k]
            continue
        half = 0.5 * values[:, k]
        elementary = np.zeros((n_frames, 4))
        elementary[:, 0] = np.cos(half)
        elementary[:, 1 + axis] = np.sin(half)
        rotation = quaternion_multiply(elementary, rotation)
    return quaternion_normalize(rotation), translation


def amc_to_motion(asf: Asf, amc: Amc, *, fps: float = CMU_FPS, name: str = "") -> Motion:
    """Convert a parsed ASF/AMC pair to the common motion model, vectorised over frames.

    Parameters
    ----------
    asf : Asf
    amc : Amc
        Read against ``asf``.
    fps : float, optional
        Frames per second (AMC files do not store it; CMU captures at 120).
    name : str, optional

    Returns
    -------
    Motion
        Lengths in file units (``skeleton.metres_per_unit`` converts).
    """
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    skeleton = asf_to_skeleton(asf)
    n_frames, n_joints = amc.n_frames, skeleton.n_joints
    rotations = np.zeros((n_frames, n_joints, 4))
    rotations[..., 0] = 1.0
    translations = np.broadcast_to(skeleton.offsets, (n_frames, n_joints, 3)).copy()
    for j, joint in enumerate(skeleton.names):
        values = amc.channels.get(joint)
        if values is None:
            continue
        dof = tuple(c.lower() for c in asf.root.order) if j == 0 else asf.bones[joint].dof
        rotation, translation = _dof_motion(values, dof, n_frames)
        rotations[:, j] = rotation
        if j == 0:
            translations[:, 0] += translation
        elif np.any(translation):
            translations[:, j] += quaternion_apply(skeleton.rest_rotations[j], translation)
    return Motion(skeleton, rotations, translations, 1.0 / fps, name)


def load_amc(amc_path: str | Path, asf_path: str | Path, *, fps: float = CMU_FPS) -> Motion:
    """Read an AMC motion and its ASF skeleton into a :class:`Motion`.

    Parameters
    ----------
    amc_path : str or Path
    asf_path : str or Path
    fps : float, optional
        Frames per second; 120 for the CMU database.

    Returns
    -------
    Motion
        Named after the AMC file's stem; lengths in file units.

    Raises
    ------
    AsfAmcParseError
        If either file is malformed.
    """
    asf = read_asf(asf_path)
    amc = read_amc(amc_path, asf)
    return amc_to_motion(asf, amc, fps=fps, name=Path(amc_path).stem)
