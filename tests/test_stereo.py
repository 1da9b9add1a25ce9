"""Two-camera calibration from ChArUco views (known poses) and the stereo YAML."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from puppetcap.capture.camera import load_camera, load_stereo
from puppetcap.capture.errors import CaptureError
from puppetcap.capture.sheets import CHARUCO_SQUARE_M, charuco_board
from puppetcap.cli import main
from puppetcap.skeleton.rotations import matrix_angle, matrix_from_axis_angle

PX_PER_SQUARE = 120


def _view(board_image: np.ndarray, k: np.ndarray, camera_from_board: np.ndarray) -> np.ndarray:
    """The board seen by a pinhole camera (640x480) from ``camera_from_board``."""
    scale = CHARUCO_SQUARE_M / PX_PER_SQUARE
    # board pixel (u, v) is the board point (u, v) * scale (pixel centres at +0.5)
    to_board = np.array([[scale, 0, 0.5 * scale], [0, scale, 0.5 * scale], [0, 0, 1.0]])
    r, t = camera_from_board[:3, :3], camera_from_board[:3, 3]
    h = k @ np.column_stack([r[:, 0], r[:, 1], t]) @ to_board
    image = cv2.warpPerspective(board_image, h, (640, 480), flags=cv2.INTER_AREA, borderValue=200)
    return image


def _pose(axis, angle_deg: float, t) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = matrix_from_axis_angle(np.asarray(axis, float), np.radians(angle_deg))
    out[:3, 3] = t
    return out


@pytest.fixture(scope="module")
def stereo_views(tmp_path_factory) -> tuple[Path, Path, np.ndarray]:
    board = charuco_board()
    size = board.getChessboardSize()
    image = board.generateImage((size[0] * PX_PER_SQUARE, size[1] * PX_PER_SQUARE), marginSize=0)
    k = np.array([[600.0, 0, 319.5], [0, 600.0, 239.5], [0, 0, 1]])
    camera1_from_camera0 = _pose([0, 1, 0], 20.0, [-0.17, 0.01, 0.03])
    rng = np.random.default_rng(7)
    root = tmp_path_factory.mktemp("stereo")
    folders = root / "cam0", root / "cam1"
    for f in folders:
        f.mkdir()
    for n in range(16):
        tilt = _pose(rng.normal(size=3), rng.uniform(20, 45), [0, 0, 0])
        centre = np.array([-0.075, -0.105, 0.0])
        place = _pose([1, 0, 0], 0.0, [rng.uniform(-0.04, 0.04), rng.uniform(-0.03, 0.03), 0.55])
        camera0_from_board = place @ tilt @ _pose([1, 0, 0], 0.0, centre)
        for folder, pose in zip(
            folders, (camera0_from_board, camera1_from_camera0 @ camera0_from_board), strict=True
        ):
            cv2.imwrite(str(folder / f"view{n:02d}.png"), _view(image, k, pose))
    return folders[0], folders[1], camera1_from_camera0


def test_two_folders_give_the_second_camera_pose(stereo_views, tmp_path: Path, capsys) -> None:
    cam0, cam1, truth = stereo_views
    out = tmp_path / "stereo.yaml"
    assert main(["calibrate-camera", "--images", str(cam0), str(cam1), "-o", str(out)]) == 0
    assert "second camera" in capsys.readouterr().out
    first, second, camera0_from_camera1 = load_stereo(out)
    # each camera's intrinsics from its own 12 views (the same lens: 600 px)
    assert abs(first.focal_length[0] - 600) < 18 and abs(second.focal_length[0] - 600) < 18
    estimated = np.linalg.inv(camera0_from_camera1)
    assert np.degrees(matrix_angle(estimated[:3, :3], truth[:3, :3])) < 0.5
    assert np.linalg.norm(estimated[:3, 3] - truth[:3, 3]) < 0.003
    # the file still reads as camera 0's calibration
    assert np.allclose(load_camera(out).camera_matrix, first.camera_matrix)


def test_a_single_camera_file_is_not_a_stereo_calibration(stereo_views, tmp_path: Path) -> None:
    cam0, _, _ = stereo_views
    out = tmp_path / "one.yaml"
    assert main(["calibrate-camera", "--images", str(cam0), "-o", str(out)]) == 0
    with pytest.raises(CaptureError, match="no second camera"):
        load_stereo(out)
    assert (
        main(["calibrate-camera", "--images", str(cam0), str(cam0), str(cam0), "-o", str(out)]) == 2
    )
