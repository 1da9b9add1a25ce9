"""Drawing a pipeline frame over its camera image: markers, marker axes, the posed skeleton."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from puppetcap.capture.camera import CameraModel
from puppetcap.capture.overlay import draw_detections
from puppetcap.pipeline.frames import PuppetFrame
from puppetcap.pose import JointState
from puppetcap.rig.kinematics import segment_points
from puppetcap.rig.model import Rig

_STATE_COLOURS = {
    JointState.OBSERVED: (60, 220, 60),
    JointState.INFERRED: (0, 200, 255),
    JointState.PREDICTED: (0, 120, 255),
}


def _project(camera: CameraModel, points: NDArray[np.float64]) -> NDArray[np.float64]:
    projected, _ = cv2.projectPoints(
        points.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), camera.camera_matrix, camera.distortion
    )
    out: NDArray[np.float64] = np.asarray(projected, dtype=np.float64).reshape(-1, 2)
    return out


def draw_puppet_frame(
    image: NDArray[Any], rig: Rig, camera: CameraModel, frame: PuppetFrame
) -> None:
    """Markers, marker axes (x red, y green, z blue, half the marker size) and skeleton.

    Draws in place on ``image`` (BGR); each bone coloured by its joint state.
    """
    draw_detections(image, [o.detection for o in frame.markers.observations])
    for obs in frame.markers.observations:
        printed = rig.marker(obs.detection.marker_id)
        axis_length = 0.5 * (printed.size if printed else rig.segments[obs.segment].marker_size)
        cv2.drawFrameAxes(
            image,
            camera.camera_matrix,
            camera.distortion,
            cv2.Rodrigues(obs.pose.camera_from_marker[:3, :3])[0],
            obs.pose.camera_from_marker[:3, 3],
            axis_length,
            2,
        )
    poses = frame.pose.camera_from_segment
    joints, ends = segment_points(rig, np.nan_to_num(poses, nan=0.0))
    for s in range(rig.n_segments):
        state = JointState(int(frame.pose.segment_states[s]))
        if state not in _STATE_COLOURS or not np.all(poses[s, 2, 3] > 0.01):
            continue
        a, b = _project(camera, np.stack([joints[s], ends[s]]))
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            continue
        colour = _STATE_COLOURS[state]
        cv2.line(image, tuple(int(v) for v in a), tuple(int(v) for v in b), colour, 3, cv2.LINE_AA)
        cv2.circle(image, tuple(int(v) for v in a), 4, (255, 255, 255), -1, cv2.LINE_AA)
