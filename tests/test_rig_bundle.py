"""Puppet calibration on marker corners (``capture.rig_bundle``): a tiny synthetic capture.

The 'real' puppet is humanoid-10 with four bones 10-12 % off; its markers' corners are
projected through a lens with distortion (OpenCV's ``projectPoints``, not the solver's own
model) with 0.2 px noise, in a rest pose and in random poses. Started from the nominal rig,
the fit must find the real lengths.
"""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from puppetcap.capture.camera import CameraModel
from puppetcap.capture.errors import CaptureError
from puppetcap.capture.ippe import marker_object_points
from puppetcap.capture.rig_bundle import bundle_calibrate
from puppetcap.rig import Rig, forward_kinematics, load_rig
from puppetcap.rig.calibrate import calibrate_rig
from puppetcap.skeleton.rotations import matrix_from_axis_angle

SCALE = {"upper_arm_l": 1.12, "upper_arm_r": 0.9, "thigh_l": 0.88, "thigh_r": 1.1}
N_REST, N_MOVED = 8, 32
CAMERA = CameraModel(
    np.array([[560.0, 0.0, 322.0], [0.0, 560.0, 238.0], [0.0, 0.0, 1.0]]),
    np.array([-0.08, 0.02, 0.0, 0.0, 0.0]),
    640,
    480,
)


def real_puppet(rig: Rig) -> Rig:
    segments = list(rig.segments)
    for s, seg in enumerate(rig.segments):
        if seg.name in SCALE:
            segments[s] = replace(seg, length=seg.length * SCALE[seg.name])
            for c in rig.children(s):
                segments[c] = replace(
                    segments[c], position=rig.segments[c].position * SCALE[seg.name]
                )
    return rig.with_segments(tuple(segments), name="real")


def film(rig: Rig, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Marker poses (n, n_segments, 4, 4) and noisy corners (n, n_segments, 4, 2)."""
    n = N_REST + N_MOVED
    facing = matrix_from_axis_angle(np.array([1.0, 0.0, 0.0]), np.pi)  # the front to the camera
    joints = np.tile(np.eye(3), (n, rig.n_segments, 1, 1))
    for f in range(n):
        v = rng.normal(size=3)
        joints[f, 0] = facing @ matrix_from_axis_angle(v, 0.05 if f < N_REST else 0.25)
        if f < N_REST:
            continue
        for s, seg in enumerate(rig.segments[1:], 1):
            if seg.dof == 1:
                joints[f, s] = matrix_from_axis_angle(seg.axis, rng.uniform(0.0, 1.2))
            else:
                v = rng.normal(size=3)
                joints[f, s] = matrix_from_axis_angle(v, rng.uniform(0.0, 0.5))
    root = np.array([0.0, 0.0, 0.47]) + rng.normal(scale=0.01, size=(n, 3))
    camera_from_marker = forward_kinematics(rig, joints, root) @ rig.segment_from_marker
    corners = np.empty((n, rig.n_segments, 4, 2))
    for f in range(n):
        for s, seg in enumerate(rig.segments):
            pose = camera_from_marker[f, s]
            pixels, _ = cv2.projectPoints(
                marker_object_points(seg.marker_size),
                cv2.Rodrigues(pose[:3, :3])[0],
                pose[:3, 3],
                CAMERA.camera_matrix,
                CAMERA.distortion,
            )
            corners[f, s] = pixels.reshape(4, 2)
    return camera_from_marker, corners + rng.normal(scale=0.2, size=corners.shape)


def length(rig: Rig, name: str) -> float:
    return rig.segments[rig.index(name)].length


def test_bundle_recovers_bone_lengths_from_corners() -> None:
    rng = np.random.default_rng(19)
    nominal = load_rig("humanoid-10")
    real = real_puppet(nominal)
    camera_from_marker, corners = film(real, rng)
    camera_from_marker[N_REST + 3, 5] = np.nan  # a marker not seen in one frame
    corners[N_REST + 3, 5] = np.nan
    # start from the nominal rig (as if the pivots had found nothing)
    start = replace(calibrate_rig(nominal, camera_from_marker, N_REST), rig=nominal)
    report = bundle_calibrate(nominal, start, CAMERA, corners, camera_from_marker, N_REST)
    for name in SCALE:
        true = length(real, name)
        assert abs(length(nominal, name) - true) / true > 0.08  # the start is clearly off
        assert abs(length(report.rig, name) - true) / true < 0.03, (name, length(report.rig, name))
    assert report.rms_px < 0.3  # the corner noise
    assert report.n_rest_frames == N_REST and report.n_moved_frames == N_MOVED
    # marker placements on their segments: within a millimetre
    placed = report.rig.segment_from_marker[:, :3, 3]
    assert np.max(np.linalg.norm(placed - real.segment_from_marker[:, :3, 3], axis=1)) < 1e-3


def test_bundle_rejects_mismatched_arrays() -> None:
    rig = load_rig("humanoid-10")
    poses = np.tile(np.eye(4), (4, rig.n_segments, 1, 1))
    start = calibrate_rig(rig, poses, 4)
    with pytest.raises(CaptureError, match=r"corners: expected shape \(n_frames, 10, 4, 2\)"):
        bundle_calibrate(rig, start, CAMERA, np.zeros((4, 9, 4, 2)), poses, 4)
