"""Skeletons, motions, rotations and forward kinematics (stage 2 of the data flow)."""

from puppetcap.skeleton.kinematics import (
    WorldPose,
    end_site_positions,
    forward_kinematics,
    resample,
)
from puppetcap.skeleton.model import Motion, Skeleton, rest_motion

__all__ = [
    "Motion",
    "Skeleton",
    "WorldPose",
    "end_site_positions",
    "forward_kinematics",
    "resample",
    "rest_motion",
]
