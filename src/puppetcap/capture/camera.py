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
from puppetcap.textio import read_text, stage_errors

#: Suffixes OpenCV FileStorage writes.
CALIBRATION_SUFFIXES = (".yaml", ".yml", ".xml", ".json")
#: Largest image side a calibration may state (pixels).
MAX_IMAGE_SIDE = 100000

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
    with atomic_path(path, CALIBRATION_SUFFIXES, what="a calibration file") as tmp:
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


def save_stereo(
    first: CameraModel,
    second: CameraModel,
    camera1_from_camera0: NDArray[np.float64],
    path: str | Path,
    rms_px: float | None = None,
) -> None:
    """Write a two-camera calibration as OpenCV FileStorage YAML (atomically).

    The first camera's fields are the single-camera ones (so :func:`load_camera` reads it
    as camera 0); the second camera's carry the suffix ``_1``; ``R`` and ``T`` are OpenCV's
    stereo extrinsics (``camera1_from_camera0``, metres).
    """
    with atomic_path(path, CALIBRATION_SUFFIXES, what="a calibration file") as tmp:
        storage = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
        for suffix, camera in (("", first), ("_1", second)):
            storage.write(f"image_width{suffix}", int(camera.width))
            storage.write(f"image_height{suffix}", int(camera.height))
            storage.write(f"camera_matrix{suffix}", np.asarray(camera.camera_matrix, np.float64))
            storage.write(
                f"distortion_coefficients{suffix}",
                np.asarray(camera.distortion, np.float64).reshape(1, -1),
            )
            if camera.reprojection_error is not None:
                storage.write(f"avg_reprojection_error{suffix}", float(camera.reprojection_error))
        pose = np.asarray(camera1_from_camera0, np.float64)
        storage.write("R", pose[:3, :3])
        storage.write("T", pose[:3, 3].reshape(3, 1))
        if rms_px is not None:
            storage.write("stereo_rms_error", float(rms_px))
        storage.release()


def load_stereo(path: str | Path) -> tuple[CameraModel, CameraModel, NDArray[np.float64]]:
    """Read a two-camera calibration (:func:`save_stereo`).

    Returns
    -------
    first, second : CameraModel
    camera0_from_camera1 : ndarray, shape (4, 4), metres
        The second camera's pose in the first one's frame (the inverse of ``R``, ``T``).

    Raises
    ------
    CaptureError
        If the file is not a calibration or has no second camera (the message names it).
    """
    path = Path(path)
    first = load_camera(path)
    storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        matrix = storage.getNode("camera_matrix_1").mat()
        dist = storage.getNode("distortion_coefficients_1").mat()
        width = storage.getNode("image_width_1").real()
        height = storage.getNode("image_height_1").real()
        rotation = storage.getNode("R").mat()
        translation = storage.getNode("T").mat()
    finally:
        storage.release()
    if matrix is None or rotation is None or translation is None or dist is None:
        raise CaptureError(
            "no second camera (camera_matrix_1, R, T): expected a two-camera calibration "
            "from `puppetcap calibrate-camera --images DIR0 DIR1`",
            path=path,
            token="camera_matrix_1",
        )
    if (
        matrix.shape != (3, 3)
        or rotation.shape != (3, 3)
        or translation.size != 3
        or not np.all(np.isfinite(rotation))
        or not np.all(np.isfinite(translation))
        or abs(np.linalg.det(np.asarray(rotation, np.float64)) - 1.0) > 1e-3
        or not 0 < width <= MAX_IMAGE_SIDE
        or not 0 < height <= MAX_IMAGE_SIDE
    ):
        raise CaptureError(
            "fields camera_matrix_1, R, T: expected a 3x3 matrix, a rotation and 3 numbers",
            path=path,
            token="R",
        )
    second = CameraModel(
        matrix.astype(np.float64), dist.astype(np.float64).ravel(), int(width), int(height)
    )
    camera1_from_camera0 = np.eye(4)
    camera1_from_camera0[:3, :3] = rotation
    camera1_from_camera0[:3, 3] = translation.ravel()
    return first, second, np.asarray(np.linalg.inv(camera1_from_camera0), dtype=np.float64)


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
    expected = (
        "an OpenCV FileStorage calibration (%YAML:1.0 with camera_matrix, "
        "distortion_coefficients, image_width, image_height)"
    )
    with stage_errors(CaptureError):
        text = read_text(path, expected)
    if not text.lstrip().startswith(("%YAML", "<?xml", "{")):
        raise CaptureError(
            f"no %YAML:1.0 (or XML) header; expected {expected} (plain YAML is not read)",
            path=path,
            line=1,
        )
    try:
        return _camera_from_storage(path)
    except cv2.error:
        raise CaptureError(f"cannot be read; expected {expected}", path=path) from None


def _camera_from_storage(path: Path) -> CameraModel:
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
            if not 0 < value <= MAX_IMAGE_SIDE:
                raise CaptureError(
                    f"field {name}: expected a number of pixels from 1 to {MAX_IMAGE_SIDE}",
                    path=path,
                    token=name,
                )
            sizes.append(int(value))
        err_node = storage.getNode("avg_reprojection_error")
        error = float(err_node.real()) if not err_node.empty() else None
    finally:
        storage.release()
    if not np.all(np.isfinite(matrix)) or not np.all(np.isfinite(dist)):
        raise CaptureError(
            "field camera_matrix or distortion_coefficients: expected finite numbers",
            path=path,
            token="camera_matrix",
        )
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


def camera_from_dict(info: Any, where: str) -> CameraModel:
    """Return the camera model of :func:`camera_to_dict`'s JSON form.

    Parameters
    ----------
    info : Any
        The parsed ``camera`` object.
    where : str
        The file it came from, for messages.

    Raises
    ------
    CaptureError
        Naming the missing or malformed field.
    """
    if not isinstance(info, dict):
        raise CaptureError(f"{where}: camera: expected an object with camera_matrix")
    try:
        matrix = np.asarray(info.get("camera_matrix"), dtype=np.float64)
        distortion = np.asarray(info.get("distortion_coefficients", []), dtype=np.float64)
    except (TypeError, ValueError):
        raise CaptureError(f"{where}: camera: expected numbers in camera_matrix and "
                           "distortion_coefficients") from None  # fmt: skip
    if matrix.shape != (3, 3) or not np.all(np.isfinite(matrix)) or matrix[0, 0] <= 0:
        raise CaptureError(f"{where}: camera.camera_matrix: expected a 3x3 intrinsic matrix")
    if distortion.ndim != 1 or not np.all(np.isfinite(distortion)):
        raise CaptureError(f"{where}: camera.distortion_coefficients: expected a list of numbers")
    size: list[int] = []
    for name in ("image_width", "image_height"):
        value = info.get(name)
        if isinstance(value, bool) or not isinstance(value, int) or not 0 < value <= MAX_IMAGE_SIDE:
            raise CaptureError(f"{where}: camera.{name}: expected 1 to {MAX_IMAGE_SIDE} pixels")
        size.append(value)
    return CameraModel(matrix, distortion, size[0], size[1], bool(info.get("default", False)))
