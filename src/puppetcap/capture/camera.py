"""Camera intrinsics: the model, OpenCV FileStorage YAML files, and the default camera.

A calibration file is what OpenCV's own calibration tools write (``cv2.FileStorage``):
``camera_matrix`` (3x3), ``distortion_coefficients`` (1xN: k1, k2, p1, p2, k3, ...),
``image_width``, ``image_height`` (pixels). Without one, :func:`default_camera` gives a
pinhole camera with focal length equal to the image width (about 53 degrees horizontal
field of view) and no distortion; commands announce when they use it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from puppetcap.capture.errors import CaptureError
from puppetcap.io_utils import atomic_path

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class CameraModel:
    """Pinhole intrinsics with OpenCV lens distortion.

    Attributes
    ----------
    camera_matrix : ndarray, shape (3, 3), pixels
    distortion : ndarray, shape (n,), OpenCV coefficients (k1, k2, p1, p2, k3, ...)
    width, height : int, pixels
    is_default : bool
        True for the uncalibrated guess of :func:`default_camera`.
    reprojection_error : float, pixels, or None
        RMS error of the calibration that produced it, if known.
    """

    camera_matrix: FloatArray
    distortion: FloatArray
    width: int
    height: int
    is_default: bool = False
    reprojection_error: float | None = None

    @property
    def focal_length(self) -> tuple[float, float]:
        """(fx, fy), pixels."""
        return float(self.camera_matrix[0, 0]), float(self.camera_matrix[1, 1])

    @property
    def principal_point(self) -> tuple[float, float]:
        """(cx, cy), pixels."""
        return float(self.camera_matrix[0, 2]), float(self.camera_matrix[1, 2])

    def for_size(self, width: int, height: int) -> CameraModel:
        """Return these intrinsics rescaled to another image size of the same aspect."""
        if (width, height) == (self.width, self.height):
            return self
        sx, sy = width / self.width, height / self.height
        k = self.camera_matrix.copy()
        k[0, 0] *= sx
        k[0, 2] = (k[0, 2] + 0.5) * sx - 0.5
        k[1, 1] *= sy
        k[1, 2] = (k[1, 2] + 0.5) * sy - 0.5
        return CameraModel(k, self.distortion, width, height, self.is_default)


def default_camera(width: int, height: int) -> CameraModel:
    """Return the uncalibrated guess: focal length = image width, centred, no distortion."""
    f = float(width)
    k = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1.0]])
    return CameraModel(k, np.zeros(5), int(width), int(height), is_default=True)


def save_camera(camera: CameraModel, path: str | Path) -> None:
    """Write ``camera`` as OpenCV FileStorage YAML (atomically)."""
    with atomic_path(Path(path).with_suffix(Path(path).suffix or ".yaml")) as tmp:
        storage = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
        storage.write("image_width", int(camera.width))
        storage.write("image_height", int(camera.height))
        storage.write("camera_matrix", np.asarray(camera.camera_matrix, np.float64))
        storage.write(
            "distortion_coefficients", np.asarray(camera.distortion, np.float64).reshape(1, -1)
        )
        if camera.reprojection_error is not None:
            storage.write("avg_reprojection_error", float(camera.reprojection_error))
        storage.release()


def load_camera(path: str | Path) -> CameraModel:
    """Read an OpenCV FileStorage calibration (YAML or XML).

    Raises
    ------
    CaptureError
        If the file is not FileStorage or lacks a field (the message names it).
    FileNotFoundError
        If the file does not exist.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(2, "No such file", str(path))
    try:
        storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError):
        raise CaptureError(
            "not an OpenCV FileStorage file (expected %YAML:1.0 with camera_matrix, "
            "distortion_coefficients, image_width, image_height)",
            path=path,
        ) from None
    if not storage.isOpened():
        raise CaptureError("cannot be read as OpenCV FileStorage", path=path)
    try:
        matrix = storage.getNode("camera_matrix").mat()
        if matrix is None or matrix.shape != (3, 3):
            raise CaptureError(
                "field camera_matrix: expected a 3x3 matrix", path=path, token="camera_matrix"
            )
        dist_node = storage.getNode("distortion_coefficients")
        dist = dist_node.mat() if not dist_node.empty() else None
        if dist is None or dist.size not in (4, 5, 8, 12, 14):
            raise CaptureError(
                "field distortion_coefficients: expected 4, 5, 8, 12 or 14 numbers",
                path=path,
                token="distortion_coefficients",
            )
        sizes = []
        for name in ("image_width", "image_height"):
            node = storage.getNode(name)
            value = node.real() if not node.empty() else 0.0
            if not value > 0:
                raise CaptureError(
                    f"field {name}: expected a positive number of pixels", path=path, token=name
                )
            sizes.append(int(value))
        err_node = storage.getNode("avg_reprojection_error")
        error = float(err_node.real()) if not err_node.empty() else None
    finally:
        storage.release()
    if not (matrix[0, 0] > 0 and matrix[1, 1] > 0):
        raise CaptureError(
            "field camera_matrix: focal lengths must be positive", path=path, token="camera_matrix"
        )
    return CameraModel(
        matrix.astype(np.float64),
        dist.astype(np.float64).ravel(),
        sizes[0],
        sizes[1],
        reprojection_error=error,
    )


def camera_to_dict(camera: CameraModel) -> dict[str, Any]:
    """Return the JSON form of a camera model (the track file's ``camera`` object)."""
    return {
        "camera_matrix": camera.camera_matrix.tolist(),
        "distortion_coefficients": camera.distortion.tolist(),
        "image_width": camera.width,
        "image_height": camera.height,
        "default": camera.is_default,
    }
