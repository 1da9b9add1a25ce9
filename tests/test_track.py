"""One Euro smoothing, region-of-interest tracking on studio renders, ``puppetcap track``."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from puppetcap.capture.detect import MarkerDetector, tracking_parameters
from puppetcap.capture.dictionaries import get_dictionary
from puppetcap.capture.errors import CaptureError
from puppetcap.capture.filters import OneEuroFilter, PoseFilter, PoseFilterBank
from puppetcap.capture.tracking import MarkerTracker, illumination_normalised
from puppetcap.cli import main
from puppetcap.formats.io import load_motion
from puppetcap.pipeline import PuppetPipeline
from puppetcap.rig import load_rig
from puppetcap.rig.kinematics import joint_rotations_from_angles
from puppetcap.sim.studio import Studio, StudioSettings
from puppetcap.video import FrameWriter

FPS = 30.0


def test_one_euro_removes_jitter_when_still() -> None:
    rng = np.random.default_rng(0)
    noise = rng.normal(0, 0.01, (300, 1))
    filt = OneEuroFilter(min_cutoff=0.5, beta=0.5)
    out = np.array([filt(v, 1 / FPS) for v in noise])
    assert out[30:].std() < 0.35 * noise[30:].std()


def test_one_euro_follows_fast_motion_with_little_lag() -> None:
    """A fast ramp: the One Euro output lags far less than a fixed low-pass at min_cutoff."""
    t = np.arange(120) / FPS
    signal = np.where(t < 1.0, 0.0, 2.0 * (t - 1.0))[:, None]
    one_euro = OneEuroFilter(min_cutoff=1.0, beta=2.0)
    fixed = OneEuroFilter(min_cutoff=1.0, beta=0.0)
    a = np.array([one_euro(v, 1 / FPS) for v in signal])[:, 0]
    b = np.array([fixed(v, 1 / FPS) for v in signal])[:, 0]
    lag_one_euro = (signal[-1, 0] - a[-1]) / 2.0
    lag_fixed = (signal[-1, 0] - b[-1]) / 2.0
    assert lag_fixed > 0.1
    assert lag_one_euro < 0.25 * lag_fixed


def test_pose_filter_smooths_rotation_and_keeps_it_a_rotation() -> None:
    rng = np.random.default_rng(2)
    filt = PoseFilter()
    raw_err, out_err = [], []
    for k in range(90):
        truth = cv2.Rodrigues(np.array([0.0, 0.3, 0.0]))[0]
        noisy = cv2.Rodrigues(rng.normal(0, np.radians(2), 3))[0] @ truth
        pose = np.eye(4)
        pose[:3, :3] = noisy
        pose[:3, 3] = [0, 0, 0.5] + rng.normal(0, 0.002, 3)
        out = filt(pose, 1 / FPS)
        assert np.allclose(out[:3, :3] @ out[:3, :3].T, np.eye(3), atol=1e-9)
        if k > 15:
            raw_err.append(np.linalg.norm(cv2.Rodrigues(noisy @ truth.T)[0]))
            out_err.append(np.linalg.norm(cv2.Rodrigues(out[:3, :3] @ truth.T)[0]))
    assert np.mean(out_err) < 0.5 * np.mean(raw_err)


@pytest.fixture(scope="module")
def walk(data_dir: Path):
    rig = load_rig("humanoid-10")
    motion = load_motion(data_dir / "cmu/bvh/10_04.bvh").slice_frames(1, 200)
    studio = Studio(rig, motion, StudioSettings(), max_frames=36)
    frames = [f for f, _ in studio.frames()]
    return rig, studio, frames


def test_tracker_finds_what_full_frame_detection_finds(walk) -> None:
    rig, studio, frames = walk
    pipeline = PuppetPipeline(rig, studio.camera, redetect_every=15)
    full = MarkerDetector(rig.marker_dictionary, refine="none", parameters=tracking_parameters())
    results = [pipeline.process(f) for f in frames]
    tracked = [r.markers for r in results]
    truth = studio.ground_truth
    n_full = sum(len([d for d in full.detect(f) if d.marker_id in rig.marker_ids]) for f in frames)
    n_tracked = sum(len(t.observations) for t in tracked)
    assert n_tracked >= n_full
    assert sum(t.full_search for t in tracked) <= len(frames) // 3
    visible = truth.visible.sum()
    assert n_tracked >= 0.95 * visible
    errors = []
    child = np.flatnonzero(rig.parents >= 0)
    for k, r in enumerate(results):
        est = r.joint_angles
        ok = ~np.isnan(est[child]).any(axis=1)
        a = joint_rotations_from_angles(rig, np.nan_to_num(est))[child][ok]
        b = joint_rotations_from_angles(rig, truth.joint_angles[k])[child][ok]
        cos = (np.trace(np.swapaxes(a, -1, -2) @ b, axis1=-2, axis2=-1) - 1) / 2
        errors.extend(np.degrees(np.arccos(np.clip(cos, -1, 1))))
    assert np.median(errors) < 4.0 and np.percentile(errors, 95) < 15.0


def _marker_rotation_errors_deg(rig, studio, frames, corner_refinement: str) -> np.ndarray:
    """Angle between each tracked marker's rotation and the true one, degrees."""
    tracker = MarkerTracker(rig, studio.camera, corner_refinement=corner_refinement)
    truth = studio.ground_truth
    errors = []
    for k, frame in enumerate(frames):
        for obs in tracker.process(frame).observations:
            true = truth.camera_from_marker[k, obs.segment, :3, :3]
            cos = (np.trace(obs.pose.camera_from_marker[:3, :3].T @ true) - 1) / 2
            errors.append(np.degrees(np.arccos(np.clip(cos, -1, 1))))
    return np.array(errors)


def test_edge_refinement_turns_markers_less_wrong_than_corner_subpix(data_dir: Path) -> None:
    """The default corner refinement (edge fits) gives marker rotations closer to the
    truth than ``cornerSubPix`` on the same studio frames (a kick)."""
    rig = load_rig("humanoid-10")
    motion = load_motion(data_dir / "cmu/bvh/10_01.bvh").slice_frames(1, 120)
    studio = Studio(rig, motion, StudioSettings(), max_frames=24)
    frames = [f for f, _ in studio.frames()]
    edges = _marker_rotation_errors_deg(rig, studio, frames, "edges")
    subpix = _marker_rotation_errors_deg(rig, studio, frames, "subpix")
    assert len(edges) >= 200 and len(subpix) >= 200
    assert np.median(edges) < 0.8 * np.median(subpix)
    assert np.percentile(edges, 90) < np.percentile(subpix, 90)
    with pytest.raises(CaptureError, match="corner refinement must be edges or subpix"):
        MarkerTracker(rig, studio.camera, corner_refinement="harris")


def test_track_cli_writes_track_and_preview(walk, tmp_path: Path, capsys) -> None:
    rig, _studio, frames = walk
    video = tmp_path / "walk.y4m"
    with FrameWriter(video, FPS) as out:
        for f in frames[:10]:
            out.write(f)
    track, preview = tmp_path / "track.json", tmp_path / "preview.mp4"
    assert (
        main(
            [
                "track",
                str(video),
                "--rig",
                "humanoid-10",
                "-o",
                str(track),
                "--preview",
                str(preview),
            ]
        )
        == 0
    )
    assert "default intrinsics" in capsys.readouterr().err
    data = json.loads(track.read_text())
    from puppetcap.pose.trackfile import read_track

    back = read_track(track)
    assert back.n_frames == 10 and back.rig == "humanoid-10"
    assert len(back.frames[3].markers) == len(data["frames"][3]["markers"])
    assert data["rig"] == "humanoid-10" and data["camera"]["default"] is True
    assert len(data["frames"]) == 10
    first = data["frames"][0]
    assert len(first["markers"]) >= 8 and len(first["states"]) == rig.n_segments
    assert {m["id"] for m in first["markers"]} <= set(rig.marker_ids)
    capture = cv2.VideoCapture(str(preview))
    ok, image = capture.read()
    capture.release()
    assert ok and image.shape == (480, 640, 3)
    # the overlay is drawn: the preview differs from the input frame where markers are
    assert np.abs(image.astype(int) - frames[0].astype(int)).mean() > 1.0


def test_track_cli_errors(tmp_path: Path, capsys) -> None:
    out = str(tmp_path / "t.json")
    assert main(["track", "--rig", "humanoid-10", "-o", out]) == 2
    assert "either a VIDEO or --camera" in capsys.readouterr().err
    bad = tmp_path / "camera.yaml"
    bad.write_text("%YAML:1.0\n---\nimage_width: 640\n")
    frames = tmp_path / "frames"
    frames.mkdir()
    cv2.imwrite(str(frames / "a.png"), np.zeros((48, 64, 3), np.uint8))
    assert main(["track", str(frames), "--rig", "humanoid-10", "--calib", str(bad), "-o", out]) == 2
    assert "camera_matrix" in capsys.readouterr().err
    # live mode without a camera: a clear message, no traceback
    assert main(["track", "--camera", "97", "--rig", "humanoid-10", "-o", out]) == 2
    assert "cannot open camera 97" in capsys.readouterr().err
    assert main(["calibrate-camera", "--camera", "97", "-o", str(tmp_path / "c.yaml")]) == 2
    assert "cannot open camera 97" in capsys.readouterr().err


def test_pose_filter_bank_matches_one_filter_per_slot_and_resets() -> None:
    rng = np.random.default_rng(4)
    bank, singles = PoseFilterBank(3), [PoseFilter(), PoseFilter()]
    slots = np.array([2, 0])
    for k in range(40):
        poses = np.tile(np.eye(4), (2, 1, 1))
        for i in range(2):
            poses[i, :3, :3] = cv2.Rodrigues(
                np.array([0.3 * i, 0.02 * k, 0.0]) + rng.normal(0, 0.03, 3)
            )[0]
            poses[i, :3, 3] = [0.1 * i, 0.0, 0.5 + 0.01 * k] + rng.normal(0, 0.002, 3)
        if k == 25:
            bank.reset(np.array([0]))
            singles[1].reset()
        out = bank(slots, poses, 1 / FPS)
        for i in range(2):
            ref = singles[i](poses[i], 1 / FPS)
            cos = (np.trace(out[i, :3, :3].T @ ref[:3, :3]) - 1) / 2
            assert np.degrees(np.arccos(min(cos, 1.0))) < 0.5
            assert np.allclose(out[i, :3, 3], ref[:3, 3], atol=1e-4)
        assert np.allclose(out[1], poses[1]) == (k in (0, 25))


def _shadowed_marker(marker_id: int, shade: float) -> np.ndarray:
    """A 36 px 4x4 marker on white, the right half of the picture in a hard shadow."""
    pattern = cv2.aruco.generateImageMarker(get_dictionary("4x4_50"), marker_id, 36)
    image = np.full((120, 120), 235, np.uint8)
    image[42:78, 42:78] = np.where(pattern > 128, 235, 20)
    image[:, 60:] = (image[:, 60:] * shade).astype(np.uint8)
    return np.asarray(cv2.GaussianBlur(image, (0, 0), 0.7))


def test_a_shadow_across_a_marker_is_read_after_dividing_out_the_lighting() -> None:
    detector = cv2.aruco.ArucoDetector(get_dictionary("4x4_50"), tracking_parameters())
    plain = normalised = 0
    for marker_id in range(6):
        image = _shadowed_marker(marker_id, 0.35)
        ids = detector.detectMarkers(image)[1]
        plain += ids is not None and marker_id in ids.ravel()
        ids = detector.detectMarkers(illumination_normalised(image))[1]
        normalised += ids is not None and marker_id in ids.ravel()
    assert plain <= 1 and normalised == 6
    # the lighting is divided out: a uniformly darker picture comes out the same
    image = _shadowed_marker(0, 1.0)
    darker = (image * 0.5).astype(np.uint8)
    diff = np.abs(illumination_normalised(image).astype(int) - illumination_normalised(darker))
    assert np.median(diff) <= 2


def test_track_cli_without_rig_refinement_keeps_each_markers_own_pose(walk, tmp_path: Path) -> None:
    """``--no-rig-refinement`` records each marker's own IPPE pose (for ``rig calibrate``):
    the same markers, poses that differ from the refined ones by a little, not by flips."""
    from puppetcap.pose.trackfile import read_track

    _rig, _studio, frames = walk
    video = tmp_path / "walk.y4m"
    with FrameWriter(video, FPS) as out:
        for f in frames[:8]:
            out.write(f)
    tracks = {}
    for name, extra in (("held", []), ("own", ["--no-rig-refinement"])):
        path = tmp_path / f"{name}.json"
        argv = ["track", str(video), "--rig", "humanoid-10", "-o", str(path), "--keyframes"]
        assert main([*argv, *extra]) == 0
        tracks[name] = read_track(path)
    turns = []
    for held, own in zip(tracks["held"].frames, tracks["own"].frames, strict=True):
        a, b = held.camera_from_marker(), own.camera_from_marker()
        assert a.keys() == b.keys()
        for marker_id in a:
            cos = (np.trace(a[marker_id][:3, :3].T @ b[marker_id][:3, :3]) - 1) / 2
            turns.append(np.degrees(np.arccos(np.clip(cos, -1, 1))))
    assert 0.05 < np.median(turns) < 5.0 and max(turns) < 30.0, (np.median(turns), max(turns))
