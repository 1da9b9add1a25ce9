"""Lens distortion of a rendered image with the OpenCV camera model (radial and tangential).

Pixels at integer coordinates; the distortion coefficients are OpenCV's ``(k1, k2, p1, p2, k3)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from puppetcap.render.raster import FloatArray, _background_image


@dataclass(frozen=True, eq=False)
class _LensMaps:
    """:func:`cv2.remap` maps of a lens, and where each output row and column samples."""

    map1: NDArray[Any]
    map2: NDArray[Any]
    row_y: FloatArray
    column_x: FloatArray


def _lens_maps(
    width: int, height: int, camera_matrix: FloatArray, distortion: FloatArray
) -> _LensMaps:
    key = (width, height, tuple(np.ravel(camera_matrix)), tuple(np.ravel(distortion)))
    if key not in _DISTORTION_MAPS:
        xs, ys = np.meshgrid(
            np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64)
        )
        pixels = np.stack([xs.ravel(), ys.ravel()], axis=1).reshape(-1, 1, 2)
        ideal = cv2.undistortPoints(pixels, camera_matrix, distortion, P=camera_matrix)
        ideal = ideal.reshape(height, width, 2).astype(np.float32)
        map1, map2 = cv2.convertMaps(ideal[..., 0], ideal[..., 1], cv2.CV_16SC2)
        _DISTORTION_MAPS.clear()
        _DISTORTION_MAPS[key] = _LensMaps(
            map1,
            map2,
            np.stack([ideal[..., 1].min(axis=1), ideal[..., 1].max(axis=1)], axis=1),
            np.stack([ideal[..., 0].min(axis=0), ideal[..., 0].max(axis=0)], axis=1),
        )
    return _DISTORTION_MAPS[key]


def distort_image(
    image: NDArray[Any],
    camera_matrix: FloatArray,
    distortion: FloatArray,
    *,
    window: tuple[int, int, int, int] | None = None,
    background: tuple[float, float, float] | NDArray[Any] = (0.0, 0.0, 0.0),
) -> NDArray[Any]:
    """Apply OpenCV lens distortion to an ideal pinhole image (same intrinsics).

    Each output pixel is the ideal image sampled where its undistorted ray lands, so a
    world point imaged by :func:`cv2.projectPoints` with ``distortion`` appears there.

    Parameters
    ----------
    image : ndarray, shape (height, width, 3), float32
    camera_matrix : ndarray, shape (3, 3)
    distortion : ndarray, shape (k,), OpenCV coefficients (k1, k2, p1, p2, k3, ...)
    window : (y0, y1, x0, x1), pixels, end-exclusive, optional
        ``image`` is ``background`` outside this window (e.g. :attr:`Renderer.window`):
        only the output pixels that sample inside it are resampled, the others are
        ``background`` (what resampling gives, to float rounding).
    background : (r, g, b)
        With ``window``.

    Returns
    -------
    ndarray, same shape as ``image``
    """
    height, width = image.shape[:2]
    maps = _lens_maps(width, height, camera_matrix, distortion)
    if window is None:
        return cv2.remap(
            image, maps.map1, maps.map2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
        )
    out = _background_image(height, width, background)
    y0, y1, x0, x1 = window
    # bilinear sampling at (x, y) reads pixels floor(x) and floor(x) + 1, clamped to the
    # image (so beyond the image, its edge rows and columns)
    top, bottom = (y0 - 2 if y0 > 0 else -np.inf), (y1 + 1 if y1 < height else np.inf)
    left, right = (x0 - 2 if x0 > 0 else -np.inf), (x1 + 1 if x1 < width else np.inf)
    rows = np.flatnonzero((maps.row_y[:, 1] > top) & (maps.row_y[:, 0] < bottom))
    columns = np.flatnonzero((maps.column_x[:, 1] > left) & (maps.column_x[:, 0] < right))
    if y1 > y0 and x1 > x0 and len(rows) and len(columns):
        r0, r1, c0, c1 = rows[0], rows[-1] + 1, columns[0], columns[-1] + 1
        out[r0:r1, c0:c1] = cv2.remap(
            image,
            np.ascontiguousarray(maps.map1[r0:r1, c0:c1]),
            np.ascontiguousarray(maps.map2[r0:r1, c0:c1]),
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )
    return out


_DISTORTION_MAPS: dict[tuple, _LensMaps] = {}
