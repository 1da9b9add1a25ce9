"""Camera files (OpenCV FileStorage), the default camera, and ChArUco calibration."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from puppetcap.capture.calibration import calibrate_from_images
from puppetcap.capture.camera import CameraModel, default_camera, load_camera, save_camera
from puppetcap.capture.errors import CalibrationRefusedError, CaptureError
from puppetcap.capture.sheets import CHARUCO_SQUARE_M, CHARUCO_SQUARES, charuco_board
from puppetcap.cli import main
from puppetcap.render.lens import distort_image
from puppetcap.render.primitives import quad_mesh
from puppetcap.render.raster import Lighting, PinholeCamera
from puppetcap.render.renderer import render

TRUE_K = np.array([[520.0, 0, 326.0], [0, 520.0, 234.0], [0, 0, 1]])
TRUE_DIST = np.array([-0.12, 0.03, 0.0, 0.0, 0.0])


def test_filestorage_round_trip_is_what_opencv_reads(tmp_path: Path) -> None:
    camera = CameraModel(TRUE_K, TRUE_DIST, 640, 480, reprojection_error=0.21)
    path = tmp_path / "camera.yaml"
    save_camera(camera, path)
    text = path.read_text()
    assert text.startswith("%YAML") and "camera_matrix: !!opencv-matrix" in text
    storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    assert np.allclose(storage.getNode("camera_matrix").mat(), TRUE_K)
    assert storage.getNode("image_width").real() == 640
    storage.release()
    back = load_camera(path)
    assert np.allclose(back.camera_matrix, TRUE_K) and np.allclose(back.distortion, TRUE_DIST)
    assert (back.width, back.height, back.reprojection_error) == (640, 480, 0.21)
    half = back.for_size(320, 240)
    assert np.isclose(half.focal_length[0], 260.0) and np.isclose(half.principal_point[0], 162.75)


def test_bad_calibration_files_name_the_field(tmp_path: Path) -> None:
    path = tmp_path / "c.yaml"
    path.write_text("%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n")
    with pytest.raises(CaptureError, match="camera_matrix"):
        load_camera(path)
    path.write_text("hello: [1, 2\n")
    with pytest.raises(CaptureError, match=str(path)):
        load_camera(path)


def test_default_camera_uses_the_image_width() -> None:
    camera = default_camera(1280, 720)
    assert camera.is_default and camera.focal_length == (1280.0, 1280.0)
    assert camera.principal_point == (639.5, 359.5) and not camera.distortion.any()


def _board_views(tilts_deg: list[tuple[float, float]], seed: int = 0) -> list[np.ndarray]:
    """The ChArUco board rendered by the rasterizer with ``TRUE_K`` and ``TRUE_DIST``."""
    rng = np.random.default_rng(seed)
    board = charuco_board()
    px = 60
    image = board.generateImage((CHARUCO_SQUARES[0] * px, CHARUCO_SQUARES[1] * px), marginSize=0)
    pad = px // 2
    texture = np.full((image.shape[0] + 2 * pad, image.shape[1] + 2 * pad), 255, np.uint8)
    texture[pad:-pad, pad:-pad] = image
    rgb = np.repeat(texture[..., None], 3, axis=2).astype(np.float32) / 255
    # a square quad holding the (portrait) board: scale the texture rectangle to a square
    side_px = max(texture.shape)
    square = np.full((side_px, side_px, 3), 1.0, np.float32)
    y0 = (side_px - texture.shape[0]) // 2
    x0 = (side_px - texture.shape[1]) // 2
    square[y0 : y0 + texture.shape[0], x0 : x0 + texture.shape[1]] = rgb
    metres_per_px = CHARUCO_SQUARE_M / px
    half = 0.5 * side_px * metres_per_px
    light = Lighting(
        np.array([0.0, 0.0, -1.0]), ambient=1.0, intensity=0.0, specular=0.0, shadows=False
    )
    views = []
    for ax, ay in tilts_deg:
        rotation = cv2.Rodrigues(np.radians([ax, ay, rng.uniform(-20, 20)]))[0]
        pose = np.eye(4)
        pose[:3, :3] = rotation @ np.diag([1.0, -1.0, -1.0])
        pose[:3, 3] = [rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03), rng.uniform(0.32, 0.4)]
        quad = quad_mesh(pose, half, (-0.5, -0.5, side_px - 0.5, side_px - 0.5))
        cam = PinholeCamera(np.eye(4), 520.0, 520.0, 326.0, 234.0, 640, 480)
        shaded, _ = render(
            quad, cam, light, texture=square, supersample=2, background=(0.5, 0.5, 0.5)
        )
        shaded = distort_image(shaded, TRUE_K, TRUE_DIST)
        noisy = shaded[..., 0] * 255 + rng.normal(0, 1.5, shaded.shape[:2])
        views.append(np.clip(noisy, 0, 255).astype(np.uint8))
    return views


TILTED = [
    (30, 0),
    (-30, 0),
    (0, 30),
    (0, -30),
    (25, 25),
    (-25, 25),
    (25, -25),
    (-25, -25),
    (40, 10),
    (10, -40),
]


def test_calibration_recovers_the_intrinsics(tmp_path: Path, capsys) -> None:
    views = _board_views(TILTED)
    result = calibrate_from_images(views)
    fx, fy = result.camera.focal_length
    cx, cy = result.camera.principal_point
    assert result.views_used == len(TILTED) and result.rms_px < 0.5
    assert abs(fx - 520) / 520 < 0.02 and abs(fy - 520) / 520 < 0.02
    assert abs(cx - 326) < 6 and abs(cy - 234) < 6
    assert abs(result.camera.distortion[0] - TRUE_DIST[0]) < 0.05
    folder = tmp_path / "views"
    folder.mkdir()
    for k, view in enumerate(views):
        cv2.imwrite(str(folder / f"view_{k:02d}.png"), view)
    out = tmp_path / "camera.yaml"
    assert main(["calibrate-camera", "--images", str(folder), "-o", str(out)]) == 0
    assert "RMS reprojection error" in capsys.readouterr().out
    assert abs(load_camera(out).focal_length[0] - 520) < 10.4


def test_calibration_refuses_too_few_views() -> None:
    with pytest.raises(CalibrationRefusedError, match="too few views: 4 of 4"):
        calibrate_from_images(_board_views(TILTED[:4]))


def test_calibration_refuses_face_on_views(tmp_path: Path, capsys) -> None:
    views = _board_views(
        [(2, 1), (-2, 2), (1, -3), (3, 0), (0, 3), (-3, -1), (2, 2), (-1, 3)], seed=4
    )
    with pytest.raises(CalibrationRefusedError, match="too little tilt"):
        calibrate_from_images(views)
    folder = tmp_path / "flat"
    folder.mkdir()
    for k, view in enumerate(views):
        cv2.imwrite(str(folder / f"v{k}.png"), view)
    assert main(["calibrate-camera", "--images", str(folder), "-o", str(tmp_path / "c.yaml")]) == 2
    assert "too little tilt" in capsys.readouterr().err
    assert not (tmp_path / "c.yaml").exists()
