"""A virtual camera that behaves like a webcam: what real cameras do to a clean render.

The virtual studio's renders are clean: sharp, lightly noised, losslessly stored and seen
through exactly the lens the tracker is told about. A real webcam differs in every one of
those. :class:`Webcam` turns an ideal linear-light image into what such a camera delivers,
in the order light meets the parts of a camera:

- optics: defocus (Gaussian, :attr:`WebcamSettings.defocus_sigma_px`), a camera-shake
  streak (a line kernel of random direction, up to :attr:`WebcamSettings.shake_px` long,
  new every frame) and vignetting (``1 - vignetting * r^2``, ``r`` the distance from the
  image centre over the half diagonal); lens distortion itself is drawn by the renderer
  (the studio's lens, or :func:`puppetcap.sim.marker_scene.render_marker`), and what the
  user's calibration says about that lens is :meth:`Webcam.calibrated_camera`: the true
  intrinsics with a residual calibration error (focal length, principal point, k1);
- rolling shutter: :func:`rolling_shutter` composes a frame from renders at each row
  band's read-out time (the top row read first, the bottom row
  :attr:`WebcamSettings.readout` frame intervals later);
- sensor: auto-exposure (a gain steered each frame towards a target mean brightness, a
  fraction :attr:`WebcamSettings.exposure_speed` of the way, so it lags changes of light),
  white balance that drifts (per-channel gains), light-dependent noise (shot noise with
  variance proportional to the collected signal, :attr:`WebcamSettings.full_well`
  electrons at full scale, plus read noise), 8-bit quantisation after a gamma curve;
- compression: a JPEG round trip at :attr:`WebcamSettings.jpeg_quality` (8x8 block
  artefacts, chroma subsampling), as a USB webcam's MJPEG stream.

Images: linear light in [0, 1] as float32 RGB, shape (height, width, 3), in; 8-bit BGR,
shape (height, width, 3), out (OpenCV's channel order). Pixel coordinates are OpenCV's.
Times are seconds, relative to the frame's reference instant (its last row's read-out).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from puppetcap.capture.camera import CameraModel
from puppetcap.sim.errors import SimError

FloatArray = NDArray[np.float64]

#: Resolution of the linear signal before the tone curve (levels).
_TONE_LEVELS = 4096


@dataclass(frozen=True)
class WebcamSettings:
    """What the virtual webcam does to an image (defaults: a typical 640x480 USB webcam).

    Attributes
    ----------
    defocus_sigma_px : float, pixels
        Gaussian blur of a slightly out-of-focus lens.
    shake_px : float, pixels
        Longest camera-shake streak per frame (its length is uniform in [0, shake_px]).
    vignetting : float
        Relative light loss at the image corners.
    readout : float
        Rolling-shutter read-out time of the whole frame, in frame intervals (0 = global
        shutter).
    exposure_target : float
        Mean linear brightness auto-exposure steers to.
    exposure_speed : float
        Fraction of the exposure correction applied per frame (1 = at once).
    white_balance_drift : float
        Amplitude of the per-channel gain errors of white balance (relative).
    full_well : float, electrons
        Signal at full scale; shot noise has a variance of the signal in electrons.
    read_noise : float, 8-bit levels
        Signal-independent noise (1 sigma) before the gamma curve.
    gamma : float
        Output tone curve exponent (``value ** (1 / gamma)``).
    jpeg_quality : int
        JPEG quality of the stream (0 = no compression).
    focal_error : float
        Relative error (1 sigma) of the calibrated focal length.
    principal_point_error_px : float, pixels
        Error (1 sigma) of the calibrated principal point, per axis.
    k1_error : float
        Error (1 sigma) of the calibrated first radial coefficient.
    seed : int
    """

    defocus_sigma_px: float = 0.9
    shake_px: float = 1.5
    vignetting: float = 0.3
    readout: float = 0.5
    exposure_target: float = 0.3
    exposure_speed: float = 0.3
    white_balance_drift: float = 0.06
    full_well: float = 3000.0
    read_noise: float = 1.5
    gamma: float = 2.2
    jpeg_quality: int = 75
    focal_error: float = 0.005
    principal_point_error_px: float = 2.0
    k1_error: float = 0.01
    seed: int = 0

    def __post_init__(self) -> None:
        """Check every setting's range."""
        checks = {
            "defocus_sigma_px": self.defocus_sigma_px >= 0,
            "shake_px": self.shake_px >= 0,
            "vignetting": 0 <= self.vignetting < 1,
            "readout": 0 <= self.readout <= 1,
            "exposure_target": 0 < self.exposure_target < 1,
            "exposure_speed": 0 < self.exposure_speed <= 1,
            "full_well": self.full_well > 0,
            "read_noise": self.read_noise >= 0,
            "gamma": self.gamma > 0,
            "jpeg_quality": 0 <= self.jpeg_quality <= 100,
        }
        for name, ok in checks.items():
            if not ok:
                raise SimError(f"webcam setting {name}: out of range ({getattr(self, name)!r})")

    def without_effects(self) -> WebcamSettings:
        """Return settings that leave a render as it is, up to 8-bit quantisation (no gamma)."""
        return replace(
            self,
            defocus_sigma_px=0.0,
            shake_px=0.0,
            vignetting=0.0,
            readout=0.0,
            white_balance_drift=0.0,
            full_well=1e12,
            read_noise=0.0,
            gamma=1.0,
            jpeg_quality=0,
            focal_error=0.0,
            principal_point_error_px=0.0,
            k1_error=0.0,
        )


def row_times(height: int, readout_s: float) -> FloatArray:
    """Read-out time of each image row, seconds (the last row at 0).

    Parameters
    ----------
    height : int, pixels
    readout_s : float, seconds
        Time from the first row's read-out to the last's.

    Returns
    -------
    ndarray, shape (height,), seconds, <= 0
    """
    return (np.arange(height) / max(height - 1, 1) - 1.0) * readout_s


def rolling_shutter(
    render_at: Callable[[float, int, int], NDArray[Any]],
    height: int,
    readout_s: float,
    bands: int = 8,
) -> NDArray[Any]:
    """Compose a frame whose rows are read out one after another from renders.

    The rows are split into ``bands`` equal bands; each band is taken from a render at the
    read-out time of its middle row (:func:`row_times`).

    Parameters
    ----------
    render_at : callable
        ``render_at(t, start, stop)`` is the image at time ``t`` (seconds, <= 0), shape
        (height, ...); only its rows ``start:stop`` are used (a renderer may skip the
        others).
    height : int, pixels
    readout_s : float, seconds
    bands : int

    Returns
    -------
    ndarray, shape of ``render_at``'s images
    """
    if readout_s <= 0 or bands <= 1:
        return render_at(0.0, 0, height)
    times = row_times(height, readout_s)
    edges = np.linspace(0, height, bands + 1).round().astype(int)
    out: NDArray[Any] | None = None
    for start, stop in itertools.pairwise(edges):
        if stop <= start:
            continue
        image = render_at(float(times[(start + stop - 1) // 2]), int(start), int(stop))
        if out is None:
            out = np.empty_like(image)
        out[start:stop] = image[start:stop]
    if out is None:
        raise SimError(f"rolling shutter: an image of height {height} has no rows")
    return out


def _line_kernel(length: float, angle: float) -> NDArray[np.float32]:
    """Draw a normalised line kernel ``length`` pixels long at ``angle`` radians."""
    half = max(int(np.ceil(length / 2)) + 1, 1)
    size = 2 * half + 1
    kernel: NDArray[np.float32] = np.zeros((size * 4, size * 4), np.float32)
    dx, dy = np.cos(angle) * length * 2, np.sin(angle) * length * 2
    centre = size * 2 - 0.5
    cv2.line(
        kernel,
        (round(centre - dx), round(centre - dy)),
        (round(centre + dx), round(centre + dy)),
        1.0,
        thickness=1,
        lineType=cv2.LINE_AA,
    )
    kernel = np.asarray(cv2.resize(kernel, (size, size), interpolation=cv2.INTER_AREA), np.float32)
    return kernel / max(float(kernel.sum()), 1e-12)


class Webcam:
    """The virtual webcam (stateful over a clip: auto-exposure and white balance drift).

    Parameters
    ----------
    settings : WebcamSettings
    """

    def __init__(self, settings: WebcamSettings | None = None) -> None:
        self.settings = settings or WebcamSettings()
        self._rng = np.random.default_rng(self.settings.seed)
        self._gain = 1.0
        self._frame = 0
        self._balance_phase = self._rng.uniform(0, 2 * np.pi, 3)
        ramp = np.linspace(0.0, 1.0, _TONE_LEVELS)
        self._tone = (ramp ** (1.0 / self.settings.gamma) * 255.0 + 0.5).astype(np.uint8)

    def reset(self) -> None:
        """Start a new clip (exposure settles again from unit gain)."""
        self._gain = 1.0
        self._frame = 0

    def calibrated_camera(self, true_camera: CameraModel) -> CameraModel:
        """Return what the user's calibration says about ``true_camera``.

        The same model with a residual error (focal length, principal point, k1; drawn once
        per call).

        Parameters
        ----------
        true_camera : CameraModel
            The lens the images were rendered through.

        Returns
        -------
        CameraModel
        """
        s = self.settings
        matrix = true_camera.camera_matrix.astype(np.float64).copy()
        scale = 1.0 + s.focal_error * self._rng.standard_normal()
        matrix[0, 0] *= scale
        matrix[1, 1] *= scale
        matrix[:2, 2] += s.principal_point_error_px * self._rng.standard_normal(2)
        distortion = np.zeros(max(5, len(true_camera.distortion)))
        distortion[: len(true_camera.distortion)] = true_camera.distortion
        distortion[0] += s.k1_error * self._rng.standard_normal()
        return CameraModel(
            matrix,
            distortion,
            true_camera.width,
            true_camera.height,
            reprojection_error=0.3,
        )

    def optics(self, linear: NDArray[Any]) -> NDArray[np.float32]:
        """Defocus, camera shake and vignetting of a linear RGB image (float32 out)."""
        s = self.settings
        image: NDArray[Any] = np.asarray(linear, np.float32)
        if s.defocus_sigma_px > 0:
            image = cv2.GaussianBlur(image, (0, 0), s.defocus_sigma_px)
        if s.shake_px > 0:
            length = self._rng.uniform(0, s.shake_px)
            if length > 0.25:
                kernel = _line_kernel(length, self._rng.uniform(0, np.pi))
                image = cv2.filter2D(image, -1, kernel, borderType=cv2.BORDER_REPLICATE)
        if s.vignetting > 0:
            height, width = image.shape[:2]
            y, x = np.ogrid[:height, :width]
            r2 = ((x - (width - 1) / 2) ** 2 + (y - (height - 1) / 2) ** 2) / (
                ((width - 1) / 2) ** 2 + ((height - 1) / 2) ** 2
            )
            falloff = (1.0 - s.vignetting * r2).astype(np.float32)
            image = image * (falloff[..., None] if image.ndim == 3 else falloff)
        return np.ascontiguousarray(image, dtype=np.float32)

    def sensor(self, linear: NDArray[Any]) -> NDArray[np.uint8]:
        """Auto-exposure, white balance, shot and read noise, gamma, 8 bits, JPEG.

        Parameters
        ----------
        linear : ndarray, shape (height, width, 3), float32
            Linear RGB light reaching the sensor (after :meth:`optics`).

        Returns
        -------
        ndarray, shape (height, width, 3), uint8, BGR
        """
        s = self.settings
        image = np.asarray(linear, np.float32)
        if image.ndim != 3 or image.shape[2] != 3:
            raise SimError(f"webcam: expected an RGB image (h, w, 3), got shape {image.shape}")
        mean = float(image.mean())
        wanted = s.exposure_target / max(mean, 1e-4)
        self._gain *= (wanted / self._gain) ** s.exposure_speed
        self._gain = float(np.clip(self._gain, 0.05, 20.0))
        phase = self._balance_phase + 0.05 * self._frame
        balance = 1.0 + s.white_balance_drift * np.sin(phase)
        gains = (self._gain * balance * s.full_well).astype(np.float32)
        electrons = np.clip(image * gains, 0.0, np.float32(s.full_well))
        read = np.float32((s.read_noise / 255.0 * s.full_well) ** 2)
        noise = self._rng.standard_normal(image.shape, dtype=np.float32)
        noisy = electrons + np.sqrt(electrons + read) * noise
        levels = np.clip(noisy * np.float32((_TONE_LEVELS - 1) / s.full_well), 0, _TONE_LEVELS - 1)
        bgr = np.ascontiguousarray(self._tone[levels.astype(np.int32)][..., ::-1])
        self._frame += 1
        if s.jpeg_quality > 0:
            ok, encoded = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, s.jpeg_quality])
            if not ok:
                raise SimError("webcam: JPEG encoding failed")
            decoded = cv2.imdecode(encoded, cv2.IMREAD_COLOR)
            if decoded is None:
                raise SimError("webcam: JPEG decoding failed")
            bgr = np.asarray(decoded, np.uint8)
        return bgr

    def capture(self, linear: NDArray[Any]) -> NDArray[np.uint8]:
        """:meth:`optics` then :meth:`sensor`: a linear RGB render to the webcam's frame."""
        return self.sensor(self.optics(linear))
