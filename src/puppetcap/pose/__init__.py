"""Joint angles from marker poses, with occlusion recovery (stage 5 of the data flow).

Public API: :class:`JointState`, :class:`PoseFrame`, :func:`solve_pose` (one frame),
:func:`solve_poses` (batched keyframes), :class:`PoseTracker` (continuous mode), the track
file (:mod:`puppetcap.pose.track`), the paper's Euler formulas (:mod:`puppetcap.pose.euler`),
synthetic observations with a stated noise model (:mod:`puppetcap.pose.synthetic`) and the
occlusion evaluation behind ``puppetcap eval occlusion`` (:mod:`puppetcap.pose.evaluate`).

Conventions: camera frame (OpenCV), metres, radians, column vectors, ``a_from_b``; angles
in the layout of :mod:`puppetcap.rig.kinematics` (Euler YXZ; hinges ``(angle, 0, 0)``).
"""

from puppetcap.pose.solver import (
    METHODS,
    PoseError,
    rig_arrays,
    segment_poses_from_markers,
    solve_pose,
    solve_poses,
)
from puppetcap.pose.states import JointState, PoseFrame
from puppetcap.pose.tracker import PoseTracker, track_poses

__all__ = [
    "METHODS",
    "JointState",
    "PoseError",
    "PoseFrame",
    "PoseTracker",
    "rig_arrays",
    "segment_poses_from_markers",
    "solve_pose",
    "solve_poses",
    "track_poses",
]
