"""One printed marker seen by a virtual camera: exact renders for detector tests and benchmarks.

The marker is printed black on a white sheet (:data:`QUIET_CELLS` cells of white around
the black square, then the sheet's edge) lying on a grey table. A view is rendered by
mapping the sheet's texture through the homography of its pose (``cv2.warpPerspective``,
bilinear, on an image :data:`SUPERSAMPLE` times finer, only over the sheet's bounding box,
then area-averaged down), and then through the lens (:func:`puppetcap.render.raster.distort_image`),
so a marker corner imaged by :func:`cv2.projectPoints` with the camera's distortion lands
where :func:`true_corners` says.

Marker frame, corner order and pixel coordinates: see :mod:`puppetcap.capture` (origin at
the marker centre, z out of the paper, ArUco corner order, pixel centres at integers).
Lengths in metres, angles in radians, colours linear RGB in [0, 1].
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from puppetcap.capture.camera import CameraModel
from puppetcap.capture.dictionaries import get_dictionary
from puppetcap.capture.ippe import marker_object_points
from puppetcap.render.lens import distort_image
from puppetcap.skeleton.rotations import matrix_about_axis

FloatArray = NDArray[np.float64]

#: White cells around the black square on the printed sheet (each side).
QUIET_CELLS = 2.0
#: Texture pixels per marker cell.
CELL_PX = 40
#: Rendering resolution factor (anti-aliasing).
SUPERSAMPLE = 4
INK = 0.04
PAPER = (0.88, 0.86, 0.82)
TABLE = (0.30, 0.26, 0.22)


@dataclass(frozen=True, eq=False)
class MarkerSheet:
    """A printed marker's texture.

    Attributes
    ----------
    texture : ndarray, shape (n, n), float32
        Reflectance (ink and white paper), the sheet's top-left at texture pixel (0, 0).
    square_px : float
        Side of the black square in texture pixels.
    origin_px : float
        Texture coordinate (pixel centres at integers) of the black square's top-left edge.
    """

    texture: NDArray[np.float32]
    square_px: float
    origin_px: float


@functools.cache
def marker_sheet(dictionary_name: str, marker_id: int) -> MarkerSheet:
    """Print marker ``marker_id`` of ``dictionary_name`` on a sheet (cached)."""
    dictionary = get_dictionary(dictionary_name)
    cells = dictionary.markerSize + 2
    square = cells * CELL_PX
    marker = cv2.aruco.generateImageMarker(dictionary, marker_id, square, borderBits=1)
    quiet = round(QUIET_CELLS * CELL_PX)
    sheet = np.full((square + 2 * quiet, square + 2 * quiet), 255, np.uint8)
    sheet[quiet : quiet + square, quiet : quiet + square] = marker
    reflect = np.where(sheet > 127, 1.0, INK).astype(np.float32)
    return MarkerSheet(reflect, float(square), quiet - 0.5)


def view_pose(
    axis: str,
    angle: float,
    distance: float,
    *,
    roll: float = 0.0,
    offset: tuple[float, float] = (0.0, 0.0),
) -> FloatArray:
    """``camera_from_marker`` of a marker facing the camera, turned about one of its axes.

    Face-on means the marker's z axis points back along the line of sight to its centre,
    its x axis as close to the camera's x as that allows; ``angle`` is then the angle
    between the marker's normal and the line of sight.

    Parameters
    ----------
    axis : {"x", "y"}
        The marker's axis it is turned about (y: a vertical axis, the marker turning left
        or right; x: tipping forward or back).
    angle : float, radians
        0 = face-on.
    distance : float, metres
        Distance of the marker centre along the optical axis.
    roll : float, radians
        Turn of the marker in its own plane (about the line of sight) after the view turn.
    offset : (float, float), metres
        Marker centre's (x, y) in the camera frame.

    Returns
    -------
    ndarray, shape (4, 4)
    """
    if axis not in ("x", "y"):
        raise ValueError(f"axis must be x or y, got {axis!r}")
    centre = np.array([offset[0], offset[1], distance], dtype=np.float64)
    z = -centre / np.linalg.norm(centre)
    x = np.array([1.0, 0.0, 0.0]) - z[0] * z
    x /= np.linalg.norm(x)
    facing = np.column_stack([x, np.cross(z, x), z])
    turn = matrix_about_axis(0 if axis == "x" else 1, angle)
    spin = matrix_about_axis(2, roll)
    pose = np.eye(4)
    pose[:3, :3] = facing @ spin @ turn
    pose[:3, 3] = centre
    return pose


def true_corners(camera: CameraModel, camera_from_marker: FloatArray, size: float) -> FloatArray:
    """Where the marker's corners are imaged, shape (4, 2), pixels, ArUco order."""
    pixels, _ = cv2.projectPoints(
        marker_object_points(size),
        cv2.Rodrigues(np.asarray(camera_from_marker[:3, :3], np.float64))[0],
        np.asarray(camera_from_marker[:3, 3], np.float64),
        camera.camera_matrix,
        camera.distortion,
    )
    return pixels.reshape(4, 2).astype(np.float64)


def render_marker(
    camera: CameraModel,
    camera_from_marker: FloatArray,
    size: float,
    sheet: MarkerSheet,
    *,
    light: float = 1.0,
    distort: bool = True,
    rows: tuple[int, int] | None = None,
) -> NDArray[np.float32]:
    """Linear RGB image of the printed marker on a table, through ``camera``'s lens.

    Parameters
    ----------
    camera : CameraModel
        The true lens (its distortion is drawn).
    camera_from_marker : ndarray, shape (4, 4), metres
    size : float, metres
        Side of the black square.
    sheet : MarkerSheet
    light : float
        Illumination (1 = the sheet's white at :data:`PAPER`).
    distort : bool
        Draw the lens distortion (False: the ideal pinhole image, to distort later with
        :func:`puppetcap.render.raster.distort_image`, e.g. once for a composed frame).
    rows : (int, int), optional
        Draw the sheet only in these image rows (start, stop), e.g. one band of a rolling
        shutter (:func:`puppetcap.sim.webcam.rolling_shutter`); the others show the table.

    Returns
    -------
    ndarray, shape (height, width, 3), float32, linear RGB
    """
    s = SUPERSAMPLE
    width, height = camera.width, camera.height
    up = np.array([[s, 0.0, (s - 1) / 2], [0.0, s, (s - 1) / 2], [0.0, 0.0, 1.0]])
    metres_per_px = size / sheet.square_px
    # texture (u, v, 1) -> marker (x, y, 1): the black square's top-left edge at (-h, h)
    h = size / 2
    marker_from_texture = np.array(
        [
            [metres_per_px, 0.0, -h - sheet.origin_px * metres_per_px],
            [0.0, -metres_per_px, h + sheet.origin_px * metres_per_px],
            [0.0, 0.0, 1.0],
        ]
    )
    rotation, translation = camera_from_marker[:3, :3], camera_from_marker[:3, 3]
    plane = np.column_stack([rotation[:, 0], rotation[:, 1], translation])
    homography = up @ camera.camera_matrix @ plane @ marker_from_texture
    n = sheet.texture.shape[0]
    sheet_corners = np.array(
        [[-0.5, -0.5, 1], [n - 0.5, -0.5, 1], [n - 0.5, n - 0.5, 1], [-0.5, n - 0.5, 1]]
    )
    projected = (homography @ sheet_corners.T).T
    out: NDArray[np.float32] = np.empty((height, width, 3), np.float32)
    out[:] = np.array(TABLE, np.float32) * light
    if (projected[:, 2] <= 0).any():
        return out
    xy = projected[:, :2] / projected[:, 2:]
    x0 = int(np.clip(np.floor(xy[:, 0].min() / s) - 2, 0, width))
    y0 = int(np.clip(np.floor(xy[:, 1].min() / s) - 2, 0, height))
    x1 = int(np.clip(np.ceil(xy[:, 0].max() / s) + 3, 0, width))
    y1 = int(np.clip(np.ceil(xy[:, 1].max() / s) + 3, 0, height))
    if rows is not None:
        y0, y1 = max(y0, rows[0]), min(y1, rows[1])
    if x1 <= x0 or y1 <= y0:
        return out
    shift = np.array([[1.0, 0.0, -x0 * s], [0.0, 1.0, -y0 * s], [0.0, 0.0, 1.0]])
    fine = cv2.warpPerspective(
        sheet.texture,
        shift @ homography,
        ((x1 - x0) * s, (y1 - y0) * s),
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=-1.0,
    )
    on_sheet = fine >= 0
    coarse = cv2.resize(
        np.where(on_sheet, fine, 0.0), (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA
    )
    cover = cv2.resize(
        on_sheet.astype(np.float32), (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA
    )
    paper = np.array(PAPER, np.float32) * light
    table = np.array(TABLE, np.float32) * light
    out[y0:y1, x0:x1] = coarse[..., None] * paper + (1.0 - cover[..., None]) * table
    if distort and np.any(camera.distortion):
        out = np.asarray(distort_image(out, camera.camera_matrix, camera.distortion), np.float32)
    return out
