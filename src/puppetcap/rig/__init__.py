"""The puppet rig (stage 3): definition, forward kinematics, posing from motions, calibration.

Public API:

- :class:`Rig`, :class:`Segment`, :func:`load_rig`, :func:`save_rig`,
  :func:`builtin_rig_names` (:mod:`puppetcap.rig.model`); :class:`RigError`,
  :class:`MotionMappingError` (:mod:`puppetcap.rig.errors`);
- :func:`forward_kinematics`, :func:`rest_pose`, joint-angle conversions
  (:mod:`puppetcap.rig.kinematics`);
- :func:`rig_pose_from_motion`, :func:`joint_angles_from_motion`, :class:`RigPose`
  (:mod:`puppetcap.rig.mapping`);
- :func:`calibrate_rig` (:mod:`puppetcap.rig.calibrate`), :func:`puppetcap.rig.plot.plot_rig`.

Conventions: metres, radians, column vectors, ``a_from_b``; at the rest pose every segment
frame is parallel to the root's (humanoids: T-pose, x left, y up, z forward).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from puppetcap.lazy import lazy_attributes

if TYPE_CHECKING:
    from puppetcap.rig.calibrate import CalibrationReport, calibrate_rig
    from puppetcap.rig.errors import MotionMappingError, RigError
    from puppetcap.rig.kinematics import (
        forward_kinematics,
        hinge_angle,
        invert_transform,
        joint_angles_from_rotations,
        joint_quaternions,
        joint_rotations_from_angles,
        joint_rotations_from_poses,
        rest_pose,
        transform,
    )
    from puppetcap.rig.mapping import (
        HUMANOID_SEGMENTS,
        RigPose,
        detect_family,
        joint_angles_from_motion,
        joint_quaternions_from_motion,
        motion_mapping,
        rig_pose_from_motion,
    )
    from puppetcap.rig.model import (
        MARKER_DICTIONARIES,
        Rig,
        Segment,
        builtin_rig_names,
        load_rig,
        save_rig,
    )

#: Module of each public name, imported on first use (importing a submodule stays cheap).
_HOMES = {
    "CalibrationReport": "puppetcap.rig.calibrate",
    "calibrate_rig": "puppetcap.rig.calibrate",
    "forward_kinematics": "puppetcap.rig.kinematics",
    "hinge_angle": "puppetcap.rig.kinematics",
    "invert_transform": "puppetcap.rig.kinematics",
    "joint_angles_from_rotations": "puppetcap.rig.kinematics",
    "joint_quaternions": "puppetcap.rig.kinematics",
    "joint_rotations_from_angles": "puppetcap.rig.kinematics",
    "joint_rotations_from_poses": "puppetcap.rig.kinematics",
    "rest_pose": "puppetcap.rig.kinematics",
    "transform": "puppetcap.rig.kinematics",
    "HUMANOID_SEGMENTS": "puppetcap.rig.mapping",
    "MotionMappingError": "puppetcap.rig.errors",
    "RigPose": "puppetcap.rig.mapping",
    "detect_family": "puppetcap.rig.mapping",
    "joint_angles_from_motion": "puppetcap.rig.mapping",
    "joint_quaternions_from_motion": "puppetcap.rig.mapping",
    "motion_mapping": "puppetcap.rig.mapping",
    "rig_pose_from_motion": "puppetcap.rig.mapping",
    "MARKER_DICTIONARIES": "puppetcap.rig.model",
    "Rig": "puppetcap.rig.model",
    "RigError": "puppetcap.rig.errors",
    "Segment": "puppetcap.rig.model",
    "builtin_rig_names": "puppetcap.rig.model",
    "load_rig": "puppetcap.rig.model",
    "save_rig": "puppetcap.rig.model",
}

__all__ = [
    "HUMANOID_SEGMENTS",
    "MARKER_DICTIONARIES",
    "CalibrationReport",
    "MotionMappingError",
    "Rig",
    "RigError",
    "RigPose",
    "Segment",
    "builtin_rig_names",
    "calibrate_rig",
    "detect_family",
    "forward_kinematics",
    "hinge_angle",
    "invert_transform",
    "joint_angles_from_motion",
    "joint_angles_from_rotations",
    "joint_quaternions",
    "joint_quaternions_from_motion",
    "joint_rotations_from_angles",
    "joint_rotations_from_poses",
    "load_rig",
    "motion_mapping",
    "rest_pose",
    "rig_pose_from_motion",
    "save_rig",
    "transform",
]


__getattr__ = lazy_attributes(__name__, _HOMES)
