"""The JSON written by ``puppetcap track``: per frame, marker observations and joint angles.

It is the track file of :mod:`puppetcap.pose.track` (``read_track`` reads it back); this
module adds the detection details (corners, IPPE ambiguity) that the pose stage ignores.

Layout::

    {"format": "puppetcap-track", "version": 1, "rig": "humanoid-10", "fps": 30.0,
     "camera": {"camera_matrix": [[3x3]], "distortion_coefficients": [...],
                "image_width": w, "image_height": h, "default": false},
     "segments": ["pelvis", ...], "angle_units": "radians",
     "frames": [{"frame": 0, "t": 0.0, "keyframe": false,
                 "markers": [{"id": 7, "segment": "shin_l", "corners": [[x, y] x 4],
                              "rotation": [[3x3]], "translation": [x, y, z],
                              "reprojection_error": px, "ambiguous": false}],
                 "joint_angles": [[a, b, c] or null per segment],
                 "states": ["observed" | "inferred" | "predicted" | "unknown", ...]}]}

Angles in radians (the rig layout, :mod:`puppetcap.rig.kinematics`), translations in
metres, corners in pixels.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from puppetcap.capture.camera import CameraModel
from puppetcap.capture.tracking import TrackedFrame
from puppetcap.pose import JointState
from puppetcap.rig.model import Rig


def camera_to_dict(camera: CameraModel) -> dict[str, Any]:
    """The JSON form of a camera model."""
    return {
        "camera_matrix": camera.camera_matrix.tolist(),
        "distortion_coefficients": camera.distortion.tolist(),
        "image_width": camera.width,
        "image_height": camera.height,
        "default": camera.is_default,
    }


def frame_to_dict(
    rig: Rig, frame: TrackedFrame, fps: float, keyframe: bool = False
) -> dict[str, Any]:
    """The JSON form of one tracked frame (``t`` = frame index / ``fps``, seconds)."""
    markers = []
    for obs in frame.observations:
        pose = obs.pose.camera_from_marker
        markers.append(
            {
                "id": obs.detection.marker_id,
                "segment": rig.segments[obs.segment].name,
                "corners": np.round(obs.detection.corners, 3).tolist(),
                "rotation": np.round(pose[:3, :3], 7).tolist(),
                "translation": np.round(pose[:3, 3], 6).tolist(),
                "reprojection_error": round(obs.pose.reprojection_error, 4),
                "ambiguous": obs.ambiguous,
            }
        )
    angles: list[Any] = []
    states: list[str] = []
    if frame.pose is not None:
        for row, state in zip(frame.pose.angles, frame.pose.states, strict=True):
            angles.append(None if np.isnan(row).any() else np.round(row, 7).tolist())
            states.append(JointState(int(state)).name.lower())
    return {
        "frame": frame.index,
        "t": round(frame.index / fps, 6),
        "keyframe": keyframe,
        "markers": markers,
        "joint_angles": angles,
        "states": states,
    }


def track_to_dict(
    rig: Rig, camera: CameraModel, fps: float, frames: list[dict[str, Any]]
) -> dict[str, Any]:
    """The whole track file from frame dictionaries (:func:`frame_to_dict`)."""
    return {
        "format": "puppetcap-track",
        "version": 1,
        "rig": rig.name,
        "fps": fps,
        "camera": camera_to_dict(camera),
        "segments": list(rig.names),
        "angle_units": "radians",
        "frames": frames,
    }
