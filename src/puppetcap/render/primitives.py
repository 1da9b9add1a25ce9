"""Mesh primitives for scenes: boxes and textured quads.

Conventions as in :mod:`puppetcap.render.raster`: camera frame OpenCV's (x right, y down,
z forward), metres, linear RGB floats in [0, 1].
"""

from __future__ import annotations

import functools

import numpy as np

from puppetcap.render.raster import FloatArray, IntArray, Mesh


def box_mesh(
    world_from_box: FloatArray,
    half_size: FloatArray,
    colour: tuple[float, float, float],
) -> Mesh:
    """Return a box centred on its frame's origin, flat-shaded (24 vertices, 12 triangles).

    Parameters
    ----------
    world_from_box : ndarray, shape (4, 4)
    half_size : ndarray, shape (3,), metres
        Half extents along the box's x, y, z.
    colour : (r, g, b)

    Returns
    -------
    Mesh
        Face order: +x, -x, +y, -y, +z, -z (two triangles each); each face's vertices go
        counter-clockwise seen from outside, starting at its (-u, -v) corner.
    """
    corners, normals, triangles = _unit_box()
    local = np.asarray(half_size, float) * corners
    rot = world_from_box[:3, :3]
    world = local @ rot.T + world_from_box[:3, 3]
    return Mesh(
        world,
        normals @ rot.T,
        np.tile(np.asarray(colour, float), (24, 1)),
        triangles.copy(),
    )


@functools.cache
def _unit_box() -> tuple[FloatArray, FloatArray, IntArray]:
    """:func:`box_mesh` of half size 1 at the origin: corners, normals, triangles."""
    corners, normals = [], []
    for axis in range(3):
        for sign in (1.0, -1.0):
            n = np.zeros(3)
            n[axis] = sign
            u = np.zeros(3)
            u[(axis + 1) % 3] = 1.0
            v = np.cross(n, u)
            for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                corners.append(n + a * u + b * v)
                normals.append(n)
    quads = np.arange(24).reshape(6, 4)
    triangles = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]], axis=0)
    triangles = triangles.reshape(2, 6, 3).transpose(1, 0, 2).reshape(12, 3)
    return np.array(corners), np.array(normals), triangles.astype(np.int64)


def quad_mesh(
    world_from_quad: FloatArray,
    half_size: float,
    uv_rect: tuple[float, float, float, float],
) -> Mesh:
    """Return a textured square in its frame's xy plane, facing +z (a printed marker).

    Parameters
    ----------
    world_from_quad : ndarray, shape (4, 4)
        Quad centre and orientation (x right, y up in the printed image, z out of it).
    half_size : float, metres
    uv_rect : (u0, v0, u1, v1), texture pixels
        Texture rectangle: (u0, v0) is the image's top-left (at quad x = -half, y = +half).

    Returns
    -------
    Mesh
        Two textured triangles.
    """
    h = half_size
    local = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
    u0, v0, u1, v1 = uv_rect
    uvs = np.array([[u0, v0], [u1, v0], [u1, v1], [u0, v1]])
    rot = world_from_quad[:3, :3]
    return Mesh(
        local @ rot.T + world_from_quad[:3, 3],
        np.tile(rot[:, 2], (4, 1)),
        np.ones((4, 3)),
        np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int64),
        uvs,
        np.ones(2, dtype=bool),
    )
