"""The virtual studio: rendered markers agree with the ground truth, occlusion, outputs."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from puppetcap.capture.detect import MarkerDetector
from puppetcap.capture.ippe import marker_object_points
from puppetcap.cli import main
from puppetcap.rig import load_rig
from puppetcap.rig.geometry import QUIET_ZONE
from puppetcap.sim.studio import Studio, StudioSettings
from puppetcap.video import read_frames


@pytest.fixture(scope="module")
def clip(data_dir: Path, tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("sim")
    video, truth = out / "kick.y4m", out / "gt.json"
    code = main(
        [
            "simulate",
            str(data_dir / "cmu/bvh/10_01.bvh"),
            "--rig",
            "humanoid-10",
            "-o",
            str(video),
            "--frames",
            "6",
            "--occlude",
            "thigh_l,forearm_r",
            "--ground-truth",
            str(truth),
            "--seed",
            "3",
        ]
    )
    assert code == 0
    return video, json.loads(truth.read_text())


def test_y4m_is_420_with_every_frame(clip) -> None:
    video, truth = clip
    data = video.read_bytes()
    header = data.split(b"\n", 1)[0].decode()
    assert header.startswith("YUV4MPEG2 W640 H480 F30:1") and "C420" in header
    assert len(data) == len(header) + 1 + 6 * (len("FRAME\n") + 640 * 480 * 3 // 2)
    assert len(truth["frames"]) == 6


def test_detected_corners_match_ground_truth_and_hidden_stay_hidden(clip) -> None:
    video, truth = clip
    rig = load_rig("humanoid-10")
    cam = truth["camera"]
    k = np.array(cam["camera_matrix"])
    dist = np.array(cam["distortion_coefficients"])
    detector = MarkerDetector(rig.marker_dictionary, refine="edges")
    hidden_ids = {rig.segments[rig.index(n)].marker_id for n in ("thigh_l", "forearm_r")}
    errors, seen, visible_total = [], 0, 0
    for frame, gt in zip(read_frames(video), truth["frames"], strict=True):
        found = {d.marker_id: d for d in detector.detect(frame)}
        assert not hidden_ids & set(found), "a covered marker was detected"
        for m in gt["markers"]:
            assert m["hidden"] == (m["id"] in hidden_ids)
            if not m["visible"]:
                continue
            visible_total += 1
            if m["id"] not in found:
                continue
            seen += 1
            size = rig.segments[rig.segment_of_marker(m["id"])].marker_size
            rvec = cv2.Rodrigues(np.array(m["rotation"]))[0]
            expected, _ = cv2.projectPoints(
                marker_object_points(size), rvec, np.array(m["translation"]), k, dist
            )
            errors.append(np.abs(found[m["id"]].corners - expected.reshape(4, 2)).max())
    assert visible_total >= 6 * 6
    assert seen / visible_total > 0.9
    assert np.median(errors) < 0.5 and max(errors) < 2.0


def test_ground_truth_angles_are_the_rig_angles_of_the_poses(clip) -> None:
    from puppetcap.rig.kinematics import (
        invert_transform,
        joint_angles_from_rotations,
        joint_rotations_from_poses,
    )

    _, truth = clip
    rig = load_rig("humanoid-10")
    frame = truth["frames"][2]
    poses = []
    for s, m in enumerate(frame["markers"]):
        camera_from_marker = np.eye(4)
        camera_from_marker[:3, :3] = m["rotation"]
        camera_from_marker[:3, 3] = m["translation"]
        poses.append(camera_from_marker @ invert_transform(rig.segments[s].segment_from_marker))
    angles = joint_angles_from_rotations(rig, joint_rotations_from_poses(rig, np.array(poses)))
    assert np.allclose(angles, np.array(frame["joint_angles"]), atol=1e-5)
    # the puppet is in front of the camera and fills a good part of the view
    depths = [m["translation"][2] for m in frame["markers"]]
    assert min(depths) > 0.1 and max(depths) < 1.5


def test_keyframes_to_png_directory(data_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "frames"
    truth = tmp_path / "gt.json"
    assert (
        main(
            [
                "simulate",
                str(data_dir / "cmu/asfamc/11_01.amc"),
                "-o",
                str(out),
                "--keyframes",
                "3",
                "--size",
                "320x240",
                "--occlude-random",
                "2",
                "--ground-truth",
                str(truth),
            ]
        )
        == 0
    )
    files = sorted(out.glob("*.png"))
    assert len(files) == 3 and cv2.imread(str(files[0])).shape == (240, 320, 3)
    gt = json.loads(truth.read_text())
    hidden = [sum(m["hidden"] for m in f["markers"]) for f in gt["frames"]]
    assert hidden == [2, 2, 2]
    images = [cv2.imread(str(f)) for f in files]
    assert np.abs(images[0].astype(int) - images[2].astype(int)).mean() > 1.0


def test_bad_options_exit_2(data_dir: Path, tmp_path: Path, capsys) -> None:
    bvh = str(data_dir / "cmu/bvh/10_04.bvh")
    assert main(["simulate", bvh, "-o", str(tmp_path / "a.mp4"), "--size", "641x480"]) == 2
    assert "--size" in capsys.readouterr().err
    assert main(["simulate", bvh, "-o", str(tmp_path / "a.mp4"), "--occlude", "tail"]) == 2
    assert "no segment 'tail'" in capsys.readouterr().err
    assert not (tmp_path / "a.mp4").exists()


@pytest.fixture(scope="module")
def staged(data_dir: Path):
    """A studio staging of the CMU kick 10_01 (rig joint angles at 30 fps)."""
    from puppetcap.formats.io import load_motion
    from puppetcap.motiondb.build import motion_angles
    from puppetcap.sim.studio import Studio, StudioSettings

    rig = load_rig("humanoid-10")
    angles = motion_angles(rig, load_motion(data_dir / "cmu/bvh/10_01.bvh"), 30.0)[40:52]
    return Studio.from_joint_angles(rig, angles, 30.0, StudioSettings(), stills=True)


def _camera(studio):
    from puppetcap.render.raster import PinholeCamera

    s = studio.settings
    return PinholeCamera(
        studio.camera_from_world,
        *studio.camera.focal_length,
        *studio.camera.principal_point,
        s.width,
        s.height,
    )


def test_renderer_gives_render_s_pixels_frame_after_frame(staged) -> None:
    from puppetcap.render.renderer import Renderer, render
    from puppetcap.sim.studio import PuppetGeometry

    cam = _camera(staged)
    geometry = PuppetGeometry(staged.rig, staged.rects)
    renderer = Renderer(cam, supersample=2)
    culled = Renderer(cam, supersample=2, cull_back_faces=True)
    changed = 0
    # poses far apart and one hiding a marker: the previous frame's window is cleared
    for k, hidden in ((0, set()), (11, {3}), (5, set())):
        mesh = geometry.mesh(staged.world_from_segment[k], hidden)
        lighting = staged._lighting(k)
        expected, expected_depth = render(mesh, cam, lighting, texture=staged.texture)
        image, depth = renderer.render(mesh, lighting, texture=staged.texture)
        np.testing.assert_array_equal(image, expected)
        np.testing.assert_array_equal(depth, expected_depth)
        y0, y1, x0, x1 = renderer.window
        outside = np.ones(image.shape[:2], bool)
        outside[y0:y1, x0:x1] = False
        assert outside.any() and (image[outside] == renderer.background).all()
        # the puppet is closed: culling back faces changes at most a few edge pixels
        changed += int((culled.render(mesh, lighting, texture=staged.texture)[0] != image).sum())
    assert changed < 0.0005 * image.size * 3


def test_interleaved_blur_averages_the_instants(staged) -> None:
    from puppetcap.render.renderer import Renderer

    renderer = Renderer(_camera(staged), supersample=2)
    lighting = staged._lighting(0)
    from puppetcap.sim.studio import PuppetGeometry

    geometry = PuppetGeometry(staged.rig, staged.rects)
    first, last = (geometry.mesh(staged.world_from_segment[k], set()) for k in (0, 2))
    still, still_depth = renderer.render(first, lighting, texture=staged.texture)
    twice, twice_depth = renderer.render_interleaved(
        [first, first], lighting, texture=staged.texture
    )
    np.testing.assert_array_equal(twice, still)
    np.testing.assert_array_equal(twice_depth, still_depth)
    a, _ = renderer.render(first, lighting, texture=staged.texture)
    b, b_depth = renderer.render(last, lighting, texture=staged.texture)
    blurred, depth = renderer.render_interleaved([first, last], lighting, texture=staged.texture)
    np.testing.assert_array_equal(depth, b_depth)
    error = np.abs(blurred - (a + b) / 2) * 255
    moved = np.abs(a - b).max(axis=2) * 255 > 10
    assert moved.sum() > 500
    assert error.mean() < 0.5 and np.median(error[moved]) < 0.25 * np.median(
        np.abs(a - b)[moved] * 255
    )
    with pytest.raises(ValueError, match="1 or 2 meshes"):
        renderer.render_interleaved([first, first, last], lighting)


def test_distortion_of_a_window_is_the_full_distortion(staged) -> None:
    from puppetcap.render.lens import distort_image
    from puppetcap.render.renderer import Renderer
    from puppetcap.sim.studio import PuppetGeometry

    renderer = Renderer(_camera(staged), supersample=1)
    mesh = PuppetGeometry(staged.rig, staged.rects).mesh(staged.world_from_segment[3], set())
    image, _ = renderer.render(mesh, staged._lighting(3), texture=staged.texture)
    k, dist = staged.camera.camera_matrix, staged.camera.distortion
    full = distort_image(image, k, dist)
    windowed = distort_image(image, k, dist, window=renderer.window, background=renderer.background)
    assert np.abs(windowed - full).max() < 1e-6
    # a window at the image's corner: the edge replicated beyond it is resampled too
    corner = np.empty_like(image)
    corner[:] = renderer.background
    corner[:30, :50] = 0.9
    full = distort_image(corner, k, dist)
    windowed = distort_image(corner, k, dist, window=(0, 30, 0, 50), background=renderer.background)
    assert np.abs(windowed - full).max() < 1e-6 and full[0, 0, 0] > 0.8


def test_sensor_noise_is_gaussian_and_new_every_frame(staged) -> None:
    frames = [frame for frame, _ in itertools.islice(staged.frames(), 4)]
    # a corner far from the puppet shows the background (BGR 0.58, 0.55, 0.55 of 255,
    # truncated to 8 bits) with the sensor's noise
    patches = np.array([f[:40, :60].astype(float) for f in frames])
    expected = np.array([0.58, 0.55, 0.55]) * 255 - 0.5
    assert np.abs(patches.mean(axis=(0, 1, 2)) - expected).max() < 0.15
    assert abs(patches.std(axis=(0, 1, 2)).mean() - staged.settings.noise_sigma) < 0.2
    difference = patches[1] - patches[0]
    assert abs(difference.std() - np.sqrt(2) * staged.settings.noise_sigma) < 0.25


@pytest.mark.parametrize(
    ("segment", "axis", "degrees"),
    [("thigh_l", 1, 90.0), ("thigh_r", 1, 60.0), ("upper_arm_l", 0, 90.0)],
)
def test_the_camera_keeps_a_limb_raised_towards_it_in_view(
    segment: str, axis: int, degrees: float
) -> None:
    """Every marker's corners (quiet zone included) project inside the image, every frame."""
    rig = load_rig("humanoid-10")
    angles = np.zeros((2, rig.n_segments, 3))
    angles[1, rig.index(segment), axis] = np.radians(degrees)
    settings = StudioSettings(width=640, height=480)
    studio = Studio.from_joint_angles(rig, angles, 30.0, settings, stills=True)
    camera_matrix = settings.camera_model().camera_matrix
    for s, seg in enumerate(rig.segments):
        corners = marker_object_points(seg.marker_size * (1 + 2 * QUIET_ZONE))
        camera_from_marker = (
            studio.camera_from_world @ studio.world_from_segment[:, s] @ seg.segment_from_marker
        )
        camera = np.einsum("fij,pj->fpi", camera_from_marker[:, :3, :3], corners)
        camera += camera_from_marker[:, None, :3, 3]
        assert (camera[..., 2] > 0.05).all()
        u = camera[..., 0] / camera[..., 2] * camera_matrix[0, 0] + camera_matrix[0, 2]
        v = camera[..., 1] / camera[..., 2] * camera_matrix[1, 1] + camera_matrix[1, 2]
        assert (u >= 0).all() and (u <= settings.width).all(), seg.name
        assert (v >= 0).all() and (v <= settings.height).all(), seg.name
