"""Scene pieces for previews: checker ground, stick-figure skeleton, framing camera, light.

Conventions: world +Y up, metres; the camera frame is OpenCV's (x right, y down,
z forward) as in :mod:`puppetcap.render.raster`; ``camera_from_world`` maps world points to
it. Colours are linear RGB in [0, 1].
"""

from __future__ import annotations

import numpy as np

from puppetcap.render.raster import Lighting, Mesh, PinholeCamera
from puppetcap.skeleton.model import FloatArray, IntArray

UP = np.array([0.0, 1.0, 0.0])
#: Ground tile size, metres.
TILE = 0.5
GROUND_COLOURS = (np.array([0.62, 0.63, 0.66]), np.array([0.42, 0.43, 0.47]))
LEFT_COLOUR = np.array([0.15, 0.35, 0.85])
RIGHT_COLOUR = np.array([0.85, 0.2, 0.15])
CENTRE_COLOUR = np.array([0.8, 0.75, 0.6])


def ground_mesh(centre: FloatArray, half_extent: float, height: float) -> Mesh:
    """Return a checkerboard floor of :data:`TILE` tiles.

    Parameters
    ----------
    centre : ndarray, shape (3,), metres
        Only x and z are used.
    half_extent : float, metres
        The floor spans ``centre +- half_extent`` in x and z (rounded out to whole tiles).
    height : float, metres
        The floor's y.

    Returns
    -------
    Mesh
    """
    lo_x = np.floor((centre[0] - half_extent) / TILE) * TILE
    lo_z = np.floor((centre[2] - half_extent) / TILE) * TILE
    n = int(np.ceil(2 * half_extent / TILE)) + 1
    ix, iz = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    ix, iz = ix.ravel(), iz.ravel()
    x0, z0 = lo_x + ix * TILE, lo_z + iz * TILE
    corners = np.stack(
        [
            np.stack([x0, z0], 1),
            np.stack([x0 + TILE, z0], 1),
            np.stack([x0 + TILE, z0 + TILE], 1),
            np.stack([x0, z0 + TILE], 1),
        ],
        axis=1,
    )
    pos = np.zeros((len(x0), 4, 3))
    pos[..., 0] = corners[..., 0]
    pos[..., 1] = height
    pos[..., 2] = corners[..., 1]
    base = 4 * np.arange(len(x0))[:, None]
    tris = np.concatenate([base + [0, 1, 2], base + [0, 2, 3]])
    colour = np.where(((ix + iz) % 2 == 0)[:, None], GROUND_COLOURS[0], GROUND_COLOURS[1])
    colours = np.repeat(colour, 4, axis=0)
    normals = np.tile(UP, (4 * len(x0), 1))
    return Mesh(pos.reshape(-1, 3), normals, colours, tris.astype(np.int64))


def _box_frames(start: FloatArray, end: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    axis = end - start
    length = np.linalg.norm(axis, axis=1)
    a = axis / np.maximum(length, 1e-9)[:, None]
    helper = np.where(np.abs(a[:, 1:2]) < 0.9, UP, np.array([1.0, 0.0, 0.0]))
    u = np.cross(a, helper)
    u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-12)
    v = np.cross(a, u)
    return length, u, v


# Eight corners of a box around a bone, as (along, u, v) multipliers; faces as quads.
_CORNERS = np.array(
    [
        [0, -1, -1],
        [0, 1, -1],
        [0, 1, 1],
        [0, -1, 1],
        [1, -1, -1],
        [1, 1, -1],
        [1, 1, 1],
        [1, -1, 1],
    ],
    dtype=np.float64,
)
_FACES = np.array(
    [[0, 1, 2, 3], [4, 7, 6, 5], [0, 4, 5, 1], [1, 5, 6, 2], [2, 6, 7, 3], [3, 7, 4, 0]]
)


def bone_mesh(
    starts: FloatArray, ends: FloatArray, colours: FloatArray, thickness: FloatArray
) -> Mesh:
    """Flat-shaded boxes, one per bone.

    Parameters
    ----------
    starts, ends : ndarray, shape (n_bones, 3), metres
    colours : ndarray, shape (n_bones, 3)
    thickness : ndarray, shape (n_bones,), metres
        Half-width of each box.

    Returns
    -------
    Mesh
    """
    _, u, v = _box_frames(starts, ends)
    axis = ends - starts
    corners = (
        starts[:, None, :]
        + _CORNERS[None, :, 0:1] * axis[:, None, :]
        + _CORNERS[None, :, 1:2] * thickness[:, None, None] * u[:, None, :]
        + _CORNERS[None, :, 2:3] * thickness[:, None, None] * v[:, None, :]
    )
    face_pos = corners[:, _FACES]  # (n, 6, 4, 3)
    normal = np.cross(face_pos[:, :, 1] - face_pos[:, :, 0], face_pos[:, :, 2] - face_pos[:, :, 0])
    normal /= np.maximum(np.linalg.norm(normal, axis=-1, keepdims=True), 1e-12)
    n = len(starts)
    pos = face_pos.reshape(-1, 3)
    nrm = np.repeat(normal.reshape(-1, 3), 4, axis=0)
    col = np.repeat(colours, 24, axis=0)
    base = 4 * np.arange(n * 6)[:, None]
    tris = np.concatenate([base + [0, 1, 2], base + [0, 2, 3]]).astype(np.int64)
    return Mesh(pos, nrm, col, tris)


def look_at(eye: FloatArray, target: FloatArray) -> FloatArray:
    """``camera_from_world`` (4, 4) of a camera at ``eye`` looking at ``target``, +Y up."""
    forward = target - eye
    forward = forward / np.linalg.norm(forward)
    right = np.cross(forward, UP)
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    rot = np.stack([right, down, forward])
    out = np.eye(4)
    out[:3, :3] = rot
    out[:3, 3] = -rot @ eye
    return out


def framing_cameras(
    centres: FloatArray,
    radius: float,
    size: tuple[int, int],
    facing: FloatArray,
    *,
    fov_deg: float = 40.0,
    azimuth_deg: float = 35.0,
    elevation_deg: float = 12.0,
) -> list[PinholeCamera]:
    """One camera per frame that keeps a sphere around each frame's centre in view.

    Parameters
    ----------
    centres : ndarray, shape (n_frames, 3), metres
        Where to look in each frame (smoothed by the caller).
    radius : float, metres
        Radius of the sphere that must stay in view.
    size : (width, height), pixels
    facing : ndarray, shape (3,)
        The character's facing at the start; the camera stands in front of it, turned by
        ``azimuth_deg`` about +Y and raised by ``elevation_deg``.
    fov_deg : float
        Field of view across the image's smaller side.

    Returns
    -------
    list of PinholeCamera
    """
    width, height = size
    f = 0.5 * min(width, height) / np.tan(np.radians(fov_deg) / 2)
    distance = 1.1 * radius / np.sin(np.radians(fov_deg) / 2)
    fwd = np.asarray(facing, dtype=np.float64).copy()
    fwd[1] = 0.0
    fwd = fwd / np.linalg.norm(fwd) if np.linalg.norm(fwd) > 1e-9 else np.array([0.0, 0.0, 1.0])
    az, el = np.radians(azimuth_deg), np.radians(elevation_deg)
    side = np.cross(UP, fwd)
    direction = np.cos(el) * (np.cos(az) * fwd + np.sin(az) * side) + np.sin(el) * UP
    cams = []
    for c in centres:
        cams.append(
            PinholeCamera(
                look_at(c + distance * direction, c),
                f,
                f,
                (width - 1) / 2,
                (height - 1) / 2,
                width,
                height,
                near=0.05,
            )
        )
    return cams


def default_lighting(shadow_map_size: int = 1024) -> Lighting:
    """Key light from above, front-left; soft ambient; shadows on."""
    direction = np.array([0.35, 1.0, 0.55])
    return Lighting(direction / np.linalg.norm(direction), shadow_map_size=shadow_map_size)


def smooth_track(points: FloatArray, window: int) -> FloatArray:
    """Return moving average over ``window`` frames (edges padded), shape like ``points``."""
    if window <= 1 or len(points) < 2:
        return points.copy()
    pad = window // 2
    padded = np.concatenate([np.repeat(points[:1], pad, 0), points, np.repeat(points[-1:], pad, 0)])
    kernel = np.ones(window) / window
    out = np.stack(
        [np.convolve(padded[:, k], kernel, mode="valid") for k in range(points.shape[1])], 1
    )
    smoothed: FloatArray = out[: len(points)]
    return smoothed


def skeleton_bones(parents: IntArray) -> tuple[IntArray, IntArray]:
    """Parent and child joint indices of each bone (every non-root joint), shape (n_bones,)."""
    children = np.flatnonzero(parents >= 0)
    return parents[children].astype(np.int64), children.astype(np.int64)
