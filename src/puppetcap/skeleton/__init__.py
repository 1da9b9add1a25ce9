"""Skeletons, motions, rotations and forward kinematics (stage 2 of the data flow)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from puppetcap.lazy import lazy_attributes

if TYPE_CHECKING:
    from puppetcap.skeleton.kinematics import (
        WorldPose,
        end_site_positions,
        forward_kinematics,
        resample,
    )
    from puppetcap.skeleton.model import Motion, Skeleton, rest_motion

#: Module of each public name, imported on first use (importing a submodule stays cheap).
_HOMES = {
    "WorldPose": "puppetcap.skeleton.kinematics",
    "end_site_positions": "puppetcap.skeleton.kinematics",
    "forward_kinematics": "puppetcap.skeleton.kinematics",
    "resample": "puppetcap.skeleton.kinematics",
    "Motion": "puppetcap.skeleton.model",
    "Skeleton": "puppetcap.skeleton.model",
    "rest_motion": "puppetcap.skeleton.model",
}

__all__ = [
    "Motion",
    "Skeleton",
    "WorldPose",
    "end_site_positions",
    "forward_kinematics",
    "resample",
    "rest_motion",
]


__getattr__ = lazy_attributes(__name__, _HOMES)
