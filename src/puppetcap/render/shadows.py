"""Shadow maps: the z-buffer pass run from the light with an orthographic projection.

Conventions as in :mod:`puppetcap.render.raster`: camera frame OpenCV's (x right, y down,
z forward), metres, linear RGB floats in [0, 1].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from puppetcap.render.raster import FloatArray, IntArray, Lighting, Mesh, _project, _scan_kernel


def _light_frame(direction: FloatArray) -> FloatArray:
    """Return a rotation ``light_from_world`` whose z axis points along the light's travel."""
    forward = -np.asarray(direction, float) / np.linalg.norm(direction)
    helper = np.array([0.0, 1.0, 0.0]) if abs(forward[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, forward)
    x /= np.linalg.norm(x)
    y = np.cross(forward, x)
    return np.stack([x, y, forward])


@dataclass(frozen=True, eq=False)
class ShadowMap:
    """Depth of the scene seen from a directional light (orthographic).

    Attributes
    ----------
    light_from_world : ndarray, shape (4, 4)
    scale : float, pixels per metre
    depth : ndarray, shape (size, size), metres
    """

    light_from_world: FloatArray
    scale: float
    depth: FloatArray


def _facing_triangles(triangles: IntArray, facing: NDArray[np.bool_]) -> IntArray:
    """Return the triangles with at least one vertex whose normal is ``facing``."""
    out: IntArray = np.ascontiguousarray(triangles[facing[triangles].any(axis=1)])
    return out


def _shadow_depth(
    mesh: Mesh,
    lighting: Lighting,
    depth: FloatArray,
    triangle_id: IntArray,
    cull_back_faces: bool = False,
) -> ShadowMap:
    """:func:`shadow_map` drawn into ``depth`` (size x size, reset here).

    ``triangle_id`` (same shape) is scratch space: written, never read or reset. With
    ``cull_back_faces``, triangles whose vertex normals all point away from the light
    are left out.
    """
    rotation = _light_frame(lighting.direction)
    local = mesh.positions @ rotation.T
    lo, hi = local.min(axis=0), local.max(axis=0)
    extent = float(max(hi[0] - lo[0], hi[1] - lo[1], 1e-6)) * 1.05
    size = depth.shape[0]
    scale = size / extent
    centre = 0.5 * (lo + hi)
    light_from_world = np.eye(4)
    light_from_world[:3, :3] = rotation
    light_from_world[:3, 3] = -rotation @ centre + np.array([0, 0, extent])
    half = size / 2 - 0.5
    triangles, projected, z = _project(mesh, light_from_world, (scale, scale, half, half), False)
    if cull_back_faces:
        triangles = _facing_triangles(triangles, mesh.normals @ lighting.direction >= 0)
    depth.fill(np.inf)
    _scan_kernel(triangles, projected, z, -np.inf, False, depth, triangle_id, 1, 0)
    return ShadowMap(light_from_world, scale, depth)


def shadow_map(mesh: Mesh, lighting: Lighting) -> ShadowMap:
    """Render the shadow map of ``mesh`` for ``lighting``'s direction."""
    size = lighting.shadow_map_size
    return _shadow_depth(
        mesh, lighting, np.empty((size, size)), np.empty((size, size), dtype=np.int64)
    )
