"""Joint angles from marker poses, with occlusion recovery (stage 5 of the data flow).

Public API: :class:`JointState`, :class:`PoseFrame`, :func:`solve_pose` (one frame),
:func:`solve_poses` (batched keyframes), :class:`PoseTracker` (continuous mode), the track
file (:mod:`puppetcap.pose.trackfile`), the paper's Euler formulas (:mod:`puppetcap.pose.euler`)
and the stage's errors (:mod:`puppetcap.pose.errors`). Synthetic observations and the
occlusion evaluation live in :mod:`puppetcap.evaluation`.

Conventions: camera frame (OpenCV), metres, radians, column vectors, ``a_from_b``; angles
in the layout of :mod:`puppetcap.rig.kinematics` (Euler YXZ; hinges ``(angle, 0, 0)``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from puppetcap.lazy import lazy_attributes

if TYPE_CHECKING:
    from puppetcap.pose.continuous import PoseTracker, track_poses
    from puppetcap.pose.errors import PoseError
    from puppetcap.pose.solver import (
        METHODS,
        rig_arrays,
        segment_poses_from_markers,
        solve_pose,
        solve_poses,
    )
    from puppetcap.pose.states import JointState, PoseFrame

#: Module of each public name, imported on first use (importing a submodule stays cheap).
_HOMES = {
    "METHODS": "puppetcap.pose.solver",
    "PoseError": "puppetcap.pose.errors",
    "rig_arrays": "puppetcap.pose.solver",
    "segment_poses_from_markers": "puppetcap.pose.solver",
    "solve_pose": "puppetcap.pose.solver",
    "solve_poses": "puppetcap.pose.solver",
    "JointState": "puppetcap.pose.states",
    "PoseFrame": "puppetcap.pose.states",
    "PoseTracker": "puppetcap.pose.continuous",
    "track_poses": "puppetcap.pose.continuous",
}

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


__getattr__ = lazy_attributes(__name__, _HOMES)
