"""The virtual webcam: each effect does what a real camera does, measurably."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from puppetcap.capture.camera import CameraModel
from puppetcap.sim.errors import SimError
from puppetcap.sim.marker_scene import marker_sheet, render_marker, true_corners, view_pose
from puppetcap.sim.webcam import Webcam, WebcamSettings, rolling_shutter, row_times


def _camera(distortion=(0.0, 0.0, 0.0, 0.0, 0.0)) -> CameraModel:
    matrix = np.array([[554.0, 0.0, 319.5], [0.0, 554.0, 239.5], [0.0, 0.0, 1.0]])
    return CameraModel(matrix, np.array(distortion), 640, 480)


def _flat(value: float, shape=(64, 96)) -> np.ndarray:
    return np.full((*shape, 3), value, np.float32)


def test_without_effects_keeps_the_image() -> None:
    rng = np.random.default_rng(0)
    linear = rng.uniform(0.05, 0.95, (48, 64, 3)).astype(np.float32)
    settings = WebcamSettings().without_effects()
    out = Webcam(settings).sensor(linear * (settings.exposure_target / linear.mean()))
    expected = np.clip(linear * settings.exposure_target / linear.mean(), 0, 1)[..., ::-1] * 255
    assert np.abs(out.astype(float) - expected).max() <= 1.0


def test_noise_grows_with_light() -> None:
    """Shot noise: brighter pixels are noisier (gamma 1, no JPEG, so levels are linear)."""
    camera = Webcam(replace(WebcamSettings(), gamma=1.0, jpeg_quality=0, white_balance_drift=0.0))
    scene = np.concatenate([_flat(0.05), _flat(0.6)], axis=1)
    frame = camera.sensor(scene).astype(float)
    dark_std, light_std = frame[:, :96, 1].std(), frame[:, 96:, 1].std()
    assert light_std > 1.8 * dark_std
    quiet = Webcam(replace(WebcamSettings(), gamma=1.0, jpeg_quality=0, full_well=1e12))
    frame = quiet.sensor(scene).astype(float)
    assert frame[:, 96:, 1].std() < 0.5 * light_std


def test_auto_exposure_settles_towards_its_target() -> None:
    camera = Webcam(WebcamSettings(jpeg_quality=0, gamma=1.0, exposure_speed=0.3))
    means = [camera.sensor(_flat(0.05)).mean() / 255 for _ in range(25)]
    assert means[0] < means[5] < means[-1]
    assert abs(means[-1] - camera.settings.exposure_target) < 0.02


def test_vignetting_defocus_and_jpeg() -> None:
    camera = Webcam(WebcamSettings(shake_px=0.0, defocus_sigma_px=0.0, vignetting=0.3))
    out = camera.optics(_flat(0.5, (120, 160)))
    assert out[0, 0, 0] == pytest.approx(0.5 * 0.7, rel=1e-3)
    assert out[60, 80, 0] > 0.499
    step = np.zeros((40, 40, 3), np.float32)
    step[:, 20:] = 1.0
    blurred = Webcam(WebcamSettings(shake_px=0.0, vignetting=0.0)).optics(step)
    assert 0.05 < blurred[10, 19, 0] < 0.5 < blurred[10, 20, 0] < 0.95
    sharp = Webcam(WebcamSettings().without_effects())
    jpeg = Webcam(replace(WebcamSettings().without_effects(), jpeg_quality=30))
    noise = np.random.default_rng(1).uniform(0, 1, (64, 64, 3)).astype(np.float32)
    assert np.abs(sharp.sensor(noise).astype(float) - jpeg.sensor(noise).astype(float)).mean() > 5


def test_rolling_shutter_takes_each_band_at_its_time() -> None:
    times = row_times(480, 0.016)
    assert times[-1] == 0 and times[0] == pytest.approx(-0.016)
    seen = []

    def render_at(t: float, start: int, stop: int) -> np.ndarray:
        seen.append((t, start, stop))
        return np.full((480, 4), t)

    frame = rolling_shutter(render_at, 480, 0.016, bands=4)
    assert len(seen) == 4
    for t, start, stop in seen:
        assert np.all(frame[start:stop] == t)
        assert t == pytest.approx(times[(start + stop - 1) // 2])
    assert frame[0, 0] < frame[-1, 0] < 0


def test_rolling_shutter_skews_a_moving_marker() -> None:
    camera = _camera()
    sheet = marker_sheet("apriltag_36h11", 3)

    def pose_at(t: float) -> np.ndarray:
        return view_pose("y", 0.3, 0.4, offset=(0.5 * t, 0.0))

    frame = rolling_shutter(
        lambda t, a, b: render_marker(camera, pose_at(t), 0.065, sheet, rows=(a, b)),
        480,
        0.03,
        bands=16,
    )
    still = render_marker(camera, pose_at(0.0), 0.065, sheet)
    top = true_corners(camera, pose_at(0.0), 0.065)[:, 1].min()
    row = int(top) + 3
    # rows read earlier show the marker where it was earlier: shifted left
    moved = np.argmax(frame[row, :, 0] > 0.5) - np.argmax(still[row, :, 0] > 0.5)
    assert moved < -1


def test_calibrated_camera_has_a_residual_error() -> None:
    true = _camera((-0.1, 0.03, 0.0, 0.0, 0.0))
    told = Webcam(WebcamSettings(seed=2)).calibrated_camera(true)
    assert not np.allclose(told.camera_matrix, true.camera_matrix)
    assert abs(told.focal_length[0] / true.focal_length[0] - 1) < 0.03
    assert abs(told.distortion[0] - true.distortion[0]) < 0.06
    exact = Webcam(WebcamSettings().without_effects()).calibrated_camera(true)
    assert np.allclose(exact.camera_matrix, true.camera_matrix)
    assert np.allclose(exact.distortion, true.distortion)


def test_bad_settings_name_the_field() -> None:
    with pytest.raises(SimError, match="jpeg_quality"):
        WebcamSettings(jpeg_quality=101)
    with pytest.raises(SimError, match="RGB image"):
        Webcam().sensor(np.zeros((4, 4), np.float32))
