"""Single-marker detection and pose on rendered views: AprilTag 3 backend, pattern alignment,
refined IPPE with ambiguity, the ``detect`` command, and the tracker's joint-limit term."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from puppetcap.capture.apriltag3 import AprilTag3Detector, corners_from_library, library_detector
from puppetcap.capture.camera import CameraModel, default_camera, save_camera
from puppetcap.capture.errors import CaptureError
from puppetcap.capture.ippe import marker_pose_candidates, rotation_angle
from puppetcap.capture.marker_pose import estimate_marker_pose
from puppetcap.capture.single import detect_markers, resolve_detector_name
from puppetcap.capture.template_fit import refine_corners_by_template
from puppetcap.capture.tracking import MarkerTracker, joint_limit_bounds, joint_limit_excess
from puppetcap.cli import main
from puppetcap.rig.kinematics import hinge_angle, hinge_matrix
from puppetcap.rig.model import load_rig
from puppetcap.sim.marker_scene import marker_sheet, render_marker, true_corners, view_pose
from puppetcap.sim.webcam import Webcam, WebcamSettings
from puppetcap.skeleton.rotations import matrix_about_axis

SIZE = 0.065


@pytest.fixture(scope="module")
def camera() -> CameraModel:
    matrix = np.array([[554.0, 0.0, 319.5], [0.0, 554.0, 239.5], [0.0, 0.0, 1.0]])
    return CameraModel(matrix, np.array([-0.1, 0.03, 0.0, 0.0, 0.0]), 640, 480)


def _view(camera, angle_deg, *, webcam=None, axis="y", marker_id=3, distance=0.35):
    pose = view_pose(axis, np.radians(angle_deg), distance, roll=0.2, offset=(0.02, -0.01))
    sheet = marker_sheet("apriltag_36h11", marker_id)
    linear = render_marker(camera, pose, SIZE, sheet)
    cam = Webcam(webcam or WebcamSettings().without_effects())
    return cam.capture(linear), pose, true_corners(camera, pose, SIZE)


def test_library_corners_are_converted_to_our_order_and_pixels() -> None:
    # an upright tag as the library reports it: from the tag's bottom-left in its own frame
    # (y up, so the screen's top-right), counter-clockwise in that frame
    library = np.array([[10.0, 0.0], [0.0, 0.0], [0.0, 10.0], [10.0, 10.0]])
    ours = corners_from_library(library)
    # ours: top-left, top-right, bottom-right, bottom-left on screen, pixel centres at 0
    assert np.allclose(ours, [[-0.5, -0.5], [9.5, -0.5], [9.5, 9.5], [-0.5, 9.5]])


@pytest.mark.parametrize("angle", [0.0, 40.0, 70.0])
def test_apriltag3_backend_finds_the_marker_with_accurate_corners(camera, angle) -> None:
    image, _, truth = _view(camera, angle)
    for refine in ("edges", "none"):
        found = AprilTag3Detector("apriltag_36h11", refine=refine, upsample=2).detect(image)
        assert [d.marker_id for d in found] == [3]
        assert np.linalg.norm(found[0].corners - truth, axis=1).max() < 0.4


def test_library_detectors_can_be_deleted(camera) -> None:
    """Detectors made and deleted again and again keep working (ours frees the detector
    before its family, the C library's order; the binding's own frees the family first)."""
    import gc

    image, _, _ = _view(camera, 30.0)
    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    for _ in range(10):
        detector = library_detector.__wrapped__("tag36h11", 2.0)
        assert [d.tag_id for d in detector.detect(gray)] == [3]
        del detector
        gc.collect()
    assert [d.tag_id for d in library_detector("tag36h11").detect(gray)] == [3]


def test_apriltag3_backend_rejects_other_dictionaries() -> None:
    with pytest.raises(CaptureError, match="only apriltag_16h5"):
        AprilTag3Detector("4x4_50")
    with pytest.raises(CaptureError, match="reads only AprilTag dictionaries"):
        resolve_detector_name("both", "5x5_100")
    assert resolve_detector_name("auto", "5x5_100") == "opencv"
    assert resolve_detector_name(None, "apriltag_36h11") == "both"


def test_pattern_alignment_beats_the_edge_fit_on_a_webcam_image(camera) -> None:
    """Blur, then the tone curve: the edge fit shrinks the square; the pattern does not."""
    webcam = WebcamSettings(shake_px=0.0, readout=0.0, jpeg_quality=90, seed=4)
    errors_edges, errors_aligned = [], []
    for angle in (0.0, 30.0, 60.0):
        image, _, truth = _view(camera, angle, webcam=webcam)
        found = AprilTag3Detector("apriltag_36h11").detect(image)[0]
        aligned, correlation = refine_corners_by_template(image, found.corners, "apriltag_36h11", 3)
        assert correlation is not None and correlation > 0.8
        errors_edges.append(np.linalg.norm(found.corners - truth, axis=1).mean())
        errors_aligned.append(np.linalg.norm(aligned - truth, axis=1).mean())
    assert max(errors_aligned) < 0.3
    assert np.mean(errors_aligned) < 0.6 * np.mean(errors_edges)


def test_pattern_alignment_keeps_corners_it_cannot_confirm(camera) -> None:
    image, _, truth = _view(camera, 20.0)
    wrong_id, correlation = refine_corners_by_template(image, truth, "apriltag_36h11", 4)
    assert correlation is None and np.array_equal(wrong_id, truth)
    tiny = truth.mean(axis=0) + 0.1 * (truth - truth.mean(axis=0))
    kept, correlation = refine_corners_by_template(image, tiny, "apriltag_36h11", 3)
    assert correlation is None and np.array_equal(kept, tiny)


def test_refined_pose_and_ambiguity(camera) -> None:
    """Face-on with a few tenths of a pixel of corner noise both solutions fit: ambiguous.
    Turned 40 deg, the wrong one misses by pixels. Refinement never raises the error."""
    rng = np.random.default_rng(5)
    pose = view_pose("y", 0.0, 0.6)
    truth = true_corners(camera, pose, SIZE)
    noisy = truth + rng.normal(0, 0.3, truth.shape)
    estimate = estimate_marker_pose(noisy, camera, SIZE)
    assert estimate.ambiguous and estimate.log_ratio < 3.0
    assert len(estimate.candidates) == 2 and estimate.candidates[0] is estimate.pose
    ippe = marker_pose_candidates(noisy, camera, SIZE)
    assert estimate.pose.reprojection_error <= ippe[0].reprojection_error + 1e-9
    turned = view_pose("y", np.radians(40.0), 0.35)
    truth = true_corners(camera, turned, SIZE) + rng.normal(0, 0.3, (4, 2))
    estimate = estimate_marker_pose(truth, camera, SIZE)
    assert not estimate.ambiguous
    assert estimate.candidates[1].reprojection_error > 1.0
    assert np.degrees(rotation_angle(estimate.pose.camera_from_marker[:3, :3], turned[:3, :3])) < 3


def test_default_detect_is_at_least_as_good_as_the_library_on_webcam_views(camera) -> None:
    """A small version of benchmarks/bench_detect.py: puppetcap's default path against the
    AprilTag 3 library's own detection and pose, on the same webcam images."""
    library = library_detector("tag36h11")  # the library's default settings
    told = Webcam(WebcamSettings(seed=1)).calibrated_camera(camera)
    ours, theirs = [], []
    for k, angle in enumerate((-60.0, -25.0, 10.0, 45.0, 75.0)):
        image, pose, _ = _view(camera, angle, webcam=WebcamSettings(seed=k), axis="xy"[k % 2])
        found = detect_markers(image, "apriltag_36h11")
        assert [d.marker_id for d in found] == [3]
        estimate = estimate_marker_pose(found[0].corners, told, SIZE)
        ours.append(
            np.degrees(rotation_angle(estimate.pose.camera_from_marker[:3, :3], pose[:3, :3]))
        )
        (fx, fy), (cx, cy) = told.focal_length, told.principal_point
        gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        seen = library.detect(
            gray, estimate_tag_pose=True, camera_params=(fx, fy, cx + 0.5, cy + 0.5), tag_size=SIZE
        )
        if seen:
            rotation = np.asarray(seen[0].pose_R) @ np.diag([-1.0, 1.0, -1.0])
            theirs.append(np.degrees(rotation_angle(rotation, pose[:3, :3])))
    assert np.median(ours) <= np.median(theirs) and max(ours) < 2.0


def test_detect_command_reports_ambiguity(camera, tmp_path: Path, capsys) -> None:
    image, _, truth = _view(camera, 0.0, webcam=WebcamSettings(seed=2, readout=0.0))
    path = tmp_path / "tag.png"
    cv2.imwrite(str(path), image)
    calib = tmp_path / "camera.yaml"
    save_camera(camera, calib)
    args = ["detect", str(path), "--dict", "apriltag_36h11", "--calib", str(calib)]
    assert main([*args, "--marker-size", str(SIZE), "--json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)
    assert row["id"] == 3 and np.linalg.norm(np.array(row["corners"]) - truth, axis=1).max() < 0.5
    errors = [c["reprojection_error"] for c in row["candidates"]]
    assert errors[0] == row["reprojection_error"] <= errors[1]
    assert row["ambiguous"] == (8 * (errors[1] ** 2 - errors[0] ** 2) / (2 * 0.5**2) < 3.0)
    for detector in ("opencv", "apriltag3", "apriltag3-raw", "both"):
        assert main([*args, "--marker-size", str(SIZE), "--json", "--detector", detector]) == 0
        assert json.loads(capsys.readouterr().out)[0]["id"] == 3
    assert main([*args, "--marker-size", str(SIZE), "--detector", "nope"]) == 2
    assert "invalid choice" in capsys.readouterr().err


def test_joint_limits_cost_a_backwards_elbow() -> None:
    rig = load_rig("humanoid-10")
    axes, is_hinge, bounds = joint_limit_bounds(rig)
    hinge = int(np.flatnonzero(is_hinge & np.isfinite(bounds[:, 0, 0]))[0])
    low, high = rig.segments[hinge].limits[0]
    rotations = np.stack(
        [hinge_matrix(rig, hinge, 0.5 * (low + high)), hinge_matrix(rig, hinge, low - 0.4)]
    )
    excess = joint_limit_excess(
        rotations, axes[[hinge, hinge]], is_hinge[[hinge, hinge]], bounds[[hinge, hinge]]
    )
    assert excess[0] == 0.0 and excess[1] == pytest.approx(0.4, abs=1e-9)
    # the same hinge angle as the rig's own (swing-twist) for a rotation about the axis
    angle = hinge_angle(rig, hinge, rotations[1])
    assert angle == pytest.approx(low - 0.4, abs=1e-9)
    ball = int(np.flatnonzero(~is_hinge & np.isfinite(bounds[:, 0, 0]))[0])
    hi_y = bounds[ball, 0, 1]
    inside = joint_limit_excess(np.eye(3), axes[ball], is_hinge[ball], bounds[ball])
    twisted = matrix_about_axis(1, hi_y + 0.3)
    beyond = joint_limit_excess(twisted, axes[ball], is_hinge[ball], bounds[ball])
    assert inside == 0.0 and beyond == pytest.approx(0.3, abs=1e-9)


def test_tracker_resolves_an_ambiguous_elbow_by_its_limits() -> None:
    """Two hypotheses for a forearm's marker that fit the image and the elbow's position
    equally well; one bends the elbow backwards past its limit: the tracker takes the other."""
    rig = load_rig("humanoid-10")
    _, is_hinge, bounds = joint_limit_bounds(rig)
    child = int(np.flatnonzero(is_hinge & np.isfinite(bounds[:, 0, 0]) & (rig.parents >= 0))[0])
    parent = int(rig.parents[child])
    low, high = bounds[child, 0]
    camera_from_parent = np.eye(4)
    camera_from_parent[:3, 3] = [0.0, 0.0, 0.5]
    joint = np.eye(4)
    joint[:3, 3] = rig.segments[child].position
    poses = np.zeros((2, 2, 4, 4))
    for h, angle in enumerate((low - 0.8, 0.5 * (low + high))):
        bend = np.eye(4)
        bend[:3, :3] = hinge_matrix(rig, child, angle)
        camera_from_child = camera_from_parent @ joint @ bend
        poses[1, h] = camera_from_child @ rig.segments[child].segment_from_marker
        poses[0, h] = camera_from_parent @ rig.segments[parent].segment_from_marker
    tracker = MarkerTracker(rig, default_camera(640, 480))
    errors = np.full((2, 2), 0.1)
    segments = np.array([parent, child])
    assert tracker._choose(segments, poses, errors)[1] == 1
    # without the limit term the two are a tie (the first wins)
    tracker._limited[:] = False
    assert tracker._choose(segments, poses, errors)[1] == 0
