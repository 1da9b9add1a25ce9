"""Puppet calibration on marker corners (``capture.rig_bundle``): a tiny synthetic capture.

The 'real' puppet is humanoid-10 with four bones 10-12 % off; its markers' corners are
projected through a lens with distortion (OpenCV's ``projectPoints``, not the solver's own
model) with 0.2 px noise, in a rest pose and in random poses. Started from the nominal rig,
the fit must find the real lengths.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from puppetcap.capture.camera import CameraModel, camera_to_dict
from puppetcap.capture.errors import CaptureError
from puppetcap.capture.ippe import marker_object_points
from puppetcap.capture.rig_bundle import (
    MAX_FRAMES,
    MAX_REST_SHARE,
    _frames_fitted,
    bundle_calibrate,
)
from puppetcap.cli import main
from puppetcap.pose.trackfile import MarkerObservation, Track, TrackFrame, read_track, write_track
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
    # marker placements on their segments stay within a few millimetres (the noise)
    placed = report.rig.segment_from_marker[:, :3, 3]
    assert np.max(np.linalg.norm(placed - real.segment_from_marker[:, :3, 3], axis=1)) < 3e-3


def test_bundle_rejects_mismatched_arrays() -> None:
    rig = load_rig("humanoid-10")
    poses = np.tile(np.eye(4), (4, rig.n_segments, 1, 1))
    start = calibrate_rig(rig, poses, 4)
    with pytest.raises(CaptureError, match=r"corners: expected shape \(n_frames, 10, 4, 2\)"):
        bundle_calibrate(rig, start, CAMERA, np.zeros((4, 9, 4, 2)), poses, 4)


def write_film(path: Path, rig: Rig, rng: np.random.Generator, camera: dict[str, Any]) -> None:
    """A track file of the synthetic film, with corners and the camera."""
    camera_from_marker, corners = film(rig, rng)
    frames = tuple(
        TrackFrame(
            f / 30.0,
            tuple(
                MarkerObservation(seg.marker_id, camera_from_marker[f, s], None, corners[f, s])
                for s, seg in enumerate(rig.segments)
            ),
        )
        for f in range(len(corners))
    )
    write_track(path, Track("humanoid-10", 30.0, frames, camera))


def test_rig_calibrate_cli_fits_the_corners(tmp_path: Path, capsys: Any) -> None:
    nominal = load_rig("humanoid-10")
    real = real_puppet(nominal)
    track = tmp_path / "rest-and-move.json"
    write_film(track, real, np.random.default_rng(5), camera_to_dict(CAMERA))
    read = read_track(track)
    assert read.frames[3].markers[2].corners is not None  # the corners round-trip
    out = tmp_path / "mine.yaml"
    assert main(["rig", "calibrate", str(track), "--rest-frames", str(N_REST), "-o", str(out)]) == 0
    assert "fitted to the marker corners" in capsys.readouterr().out.replace("\n", " ")
    got = load_rig(out)
    for name in SCALE:
        assert abs(length(got, name) / length(real, name) - 1) < 0.03, name
    # --pivots-only: the pose-only solver, as before
    assert main(["rig", "calibrate", str(track), "--rest-frames", str(N_REST), "-o", str(out),
                 "--pivots-only"]) == 0  # fmt: skip
    assert "--pivots-only" in capsys.readouterr().out


def test_rig_calibrate_cli_bad_camera_is_one_line(tmp_path: Path, capsys: Any) -> None:
    track = tmp_path / "bad-camera.json"
    write_film(track, load_rig("humanoid-10"), np.random.default_rng(6), {"camera_matrix": [1, 2]})
    out = tmp_path / "mine.yaml"
    assert main(["rig", "calibrate", str(track), "--rest-frames", str(N_REST), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "camera.camera_matrix: expected a 3x3 intrinsic matrix" in err
    assert "Traceback" not in err and str(track) in err


def test_a_long_rest_pose_leaves_the_fit_its_moved_frames() -> None:
    """90 rest + 300 moved frames (a 3 s rest at 30 fps): the rest pose gets 10 % of the
    150 frames fitted, the moved frames the others, each evenly spread; a short recording
    is fitted whole."""
    frames = _frames_fitted(np.arange(390), 90)
    rest, moved = frames[frames < 90], frames[frames >= 90]
    assert len(frames) == MAX_FRAMES and len(rest) == round(MAX_REST_SHARE * MAX_FRAMES)
    assert rest[0] == 0 and rest[-1] == 89 and moved[0] == 90 and moved[-1] == 389
    assert np.ptp(np.diff(moved)) <= 1 and np.all(np.diff(frames) > 0)
    # few moved frames: the rest pose fills the budget
    frames = _frames_fitted(np.arange(200), 150)
    assert len(frames) == MAX_FRAMES and np.count_nonzero(frames >= 150) == 50
    assert np.array_equal(_frames_fitted(np.arange(40), 8), np.arange(40))
