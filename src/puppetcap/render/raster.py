"""A small software rasterizer: triangles, z-buffer, Lambert/Blinn shading, textures, shadows.

Deferred design: a numba-compiled kernel scan-converts triangles into a z-buffer (per
pixel the depth and the id of the nearest triangle; each row of a triangle only over the
span its edges bound). The visible triangle's perspective-correct vertex attributes
(world position, normal, colour, texture coordinates) are then interpolated at each
pixel, into a G-buffer (:func:`rasterize`, shaded by :func:`shade`) or straight into the
numba shading kernel (:func:`render`, :class:`Renderer`). A shadow map is the z-buffer
pass run from the light with an orthographic projection. :class:`Renderer` keeps its
buffers between the frames of a sequence, works only in the window the mesh covers, can
cull back faces of closed meshes, and averages several meshes (instants of a motion) by
interleaved sampling for motion blur.

Conventions: the camera frame is OpenCV's (x right, y down, z forward); pixel centres at
integer coordinates; ``camera_from_world`` maps world points (metres) to the camera frame.
Colours are linear RGB floats in ``[0, 1]``; images returned as float32 (height, width, 3)
RGB. Texture coordinates ``(u, v)`` are in texture pixels (x right, y down) so a texture
of shape (h, w, 3) spans ``u in [-0.5, w - 0.5]``. Triangles with any vertex closer than
``near`` to the camera are dropped (no near-plane clipping): keep the scene in front.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import cv2
import numba
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: G-buffer layout: world position (3), normal (3), colour (3), uv (2), textured flag (1).
N_ATTRIBUTES = 12


@dataclass(frozen=True, eq=False)
class Mesh:
    """Triangles with per-vertex attributes.

    Attributes
    ----------
    positions : ndarray, shape (n_vertices, 3), metres
        World coordinates.
    normals : ndarray, shape (n_vertices, 3), unit
        World-frame vertex normals (flat shading: give each face its own vertices).
    colours : ndarray, shape (n_vertices, 3), linear RGB in [0, 1]
        Used where a triangle is not textured.
    triangles : ndarray, shape (n_triangles, 3), int
        Vertex indices, any winding (no back-face culling).
    uvs : ndarray, shape (n_vertices, 2), texture pixels, optional
    textured : ndarray, shape (n_triangles,), bool, optional
        Which triangles take their colour from the texture (needs ``uvs``).
    """

    positions: FloatArray
    normals: FloatArray
    colours: FloatArray
    triangles: IntArray
    uvs: FloatArray | None = None
    textured: NDArray[np.bool_] | None = None

    def __post_init__(self) -> None:
        n = self.positions.shape[0]
        if self.positions.shape != (n, 3) or self.normals.shape != (n, 3):
            raise ValueError("positions and normals must have shape (n_vertices, 3)")
        if self.colours.shape != (n, 3):
            raise ValueError("colours must have shape (n_vertices, 3)")
        if self.triangles.ndim != 2 or self.triangles.shape[1] != 3:
            raise ValueError("triangles must have shape (n_triangles, 3)")
        if self.uvs is not None and self.uvs.shape != (n, 2):
            raise ValueError("uvs must have shape (n_vertices, 2)")
        if self.textured is not None and self.textured.shape != (self.triangles.shape[0],):
            raise ValueError("textured must have shape (n_triangles,)")

    @property
    def n_triangles(self) -> int:
        """Number of triangles."""
        return int(self.triangles.shape[0])


def merge_meshes(meshes: list[Mesh]) -> Mesh:
    """One mesh holding all of ``meshes`` (uvs default to 0, textured to False)."""
    offsets = np.cumsum([0] + [m.positions.shape[0] for m in meshes[:-1]])
    return Mesh(
        np.concatenate([m.positions for m in meshes]),
        np.concatenate([m.normals for m in meshes]),
        np.concatenate([m.colours for m in meshes]),
        np.concatenate([m.triangles + o for m, o in zip(meshes, offsets, strict=True)]),
        np.concatenate(
            [m.uvs if m.uvs is not None else np.zeros((m.positions.shape[0], 2)) for m in meshes]
        ),
        np.concatenate(
            [
                m.textured if m.textured is not None else np.zeros(m.n_triangles, dtype=bool)
                for m in meshes
            ]
        ),
    )


@dataclass(frozen=True, eq=False)
class PinholeCamera:
    """An ideal pinhole camera (distortion is applied afterwards by :func:`distort_image`).

    Attributes
    ----------
    camera_from_world : ndarray, shape (4, 4), metres
    fx, fy, cx, cy : float, pixels
    width, height : int, pixels
    near : float, metres
        Triangles with a vertex closer than this are dropped.
    """

    camera_from_world: FloatArray
    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    near: float = 0.01

    @property
    def camera_matrix(self) -> FloatArray:
        """The 3x3 intrinsic matrix ``K``."""
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    def scaled(self, factor: int) -> PinholeCamera:
        """The same camera at ``factor`` times the resolution (for supersampling)."""
        return PinholeCamera(
            self.camera_from_world,
            self.fx * factor,
            self.fy * factor,
            (self.cx + 0.5) * factor - 0.5,
            (self.cy + 0.5) * factor - 0.5,
            self.width * factor,
            self.height * factor,
            self.near,
        )


@dataclass(frozen=True, eq=False)
class Lighting:
    """A directional light with ambient term and Blinn-Phong highlights.

    Attributes
    ----------
    direction : ndarray, shape (3,), unit
        World direction *towards* the light.
    intensity : float
        Diffuse light strength (1 = full).
    ambient : float
        Ambient light strength.
    specular : float
        Strength of the Blinn-Phong highlight.
    shininess : float
        Blinn-Phong exponent.
    shadows : bool
        Cast shadows with a shadow map.
    shadow_map_size : int, pixels
    """

    direction: FloatArray
    intensity: float = 0.8
    ambient: float = 0.35
    specular: float = 0.15
    shininess: float = 24.0
    shadows: bool = True
    shadow_map_size: int = 1024


@numba.njit(cache=True, nogil=True, inline="always")
def _edge_weights(
    x0: float,
    y0: float,
    x1: float,
    y1: float,
    x2: float,
    y2: float,
    px: int,
    py: int,
    inv_area: float,
) -> tuple[float, float, float]:  # pragma: no cover - compiled
    """Barycentric weights of pixel (px, py); the one expression every kernel uses."""
    b0 = ((x1 - px) * (y2 - py) - (x2 - px) * (y1 - py)) * inv_area
    b1 = ((x2 - px) * (y0 - py) - (x0 - px) * (y2 - py)) * inv_area
    return b0, b1, 1.0 - b0 - b1


@numba.njit(cache=True, nogil=True, inline="always")
def _row_span(
    x0: float,
    y0: float,
    x1: float,
    y1: float,
    x2: float,
    y2: float,
    py: int,
    inv_area: float,
    xmin: int,
    xmax: int,
) -> tuple[int, int]:  # pragma: no cover - compiled
    """Pixels of row ``py`` that may lie inside the triangle: a superset, never fewer.

    Each weight is linear along the row, ``a + s px``; its zero crossing bounds the span,
    widened by a pixel plus a generous bound of the weight's rounding error (in pixels),
    so every pixel whose computed weights are all non-negative stays inside.
    """
    dy0, dy1, dy2 = y0 - py, y1 - py, y2 - py
    a0 = (x1 * dy2 - x2 * dy1) * inv_area
    a1 = (x2 * dy0 - x0 * dy2) * inv_area
    a2 = 1.0 - a0 - a1
    s0 = (y1 - y2) * inv_area
    s1 = (y2 - y0) * inv_area
    s2 = (y0 - y1) * inv_area
    size = (abs(x0) + abs(x1) + abs(x2) + xmax + 1.0) * (abs(dy0) + abs(dy1) + abs(dy2) + 1.0)
    lo, hi = float(xmin), float(xmax)
    for a, s in ((a0, s0), (a1, s1), (a2, s2)):
        if s == 0.0:
            continue
        slack = 1.0 + 1e-12 * (size * abs(inv_area) + 1.0) / abs(s)
        cross = -a / s
        if s > 0.0:
            lo = max(lo, cross - slack)
        else:
            hi = min(hi, cross + slack)
    if lo > hi:
        return xmin, xmin - 1
    return max(xmin, int(np.floor(lo))), min(xmax, int(np.ceil(hi)))


@numba.njit(cache=True, nogil=True)
def _scan_kernel(
    triangles: np.ndarray,
    projected: np.ndarray,
    view_depth: np.ndarray,
    near: float,
    perspective: bool,
    depth: np.ndarray,
    triangle_id: np.ndarray,
    stride: int,
    phase: int,
) -> None:  # pragma: no cover - compiled
    """Z-buffer pass: nearest depth and triangle of every pixel (triangles in order).

    Only pixels (px, py) with ``(px - py - phase) % stride == 0`` are drawn (stride 1:
    all of them).
    """
    height, width = depth.shape
    for t in range(triangles.shape[0]):
        i0, i1, i2 = triangles[t, 0], triangles[t, 1], triangles[t, 2]
        z0, z1, z2 = view_depth[i0], view_depth[i1], view_depth[i2]
        if z0 < near or z1 < near or z2 < near:
            continue
        x0, y0 = projected[i0, 0], projected[i0, 1]
        x1, y1 = projected[i1, 0], projected[i1, 1]
        x2, y2 = projected[i2, 0], projected[i2, 1]
        area = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
        if abs(area) < 1e-12:
            continue
        xmin = max(int(np.ceil(min(x0, x1, x2))), 0)
        xmax = min(int(np.floor(max(x0, x1, x2))), width - 1)
        ymin = max(int(np.ceil(min(y0, y1, y2))), 0)
        ymax = min(int(np.floor(max(y0, y1, y2))), height - 1)
        if xmin > xmax or ymin > ymax:
            continue
        inv_area = 1.0 / area
        if perspective:
            w0, w1, w2 = 1.0 / z0, 1.0 / z1, 1.0 / z2
        else:
            w0, w1, w2 = 1.0, 1.0, 1.0
        for py in range(ymin, ymax + 1):
            lo, hi = _row_span(x0, y0, x1, y1, x2, y2, py, inv_area, xmin, xmax)
            for px in range(lo + (py + phase - lo) % stride, hi + 1, stride):
                b0, b1, b2 = _edge_weights(x0, y0, x1, y1, x2, y2, px, py, inv_area)
                if b0 < 0.0 or b1 < 0.0 or b2 < 0.0:
                    continue
                if perspective:
                    z = 1.0 / (b0 * w0 + b1 * w1 + b2 * w2)
                else:
                    z = b0 * z0 + b1 * z1 + b2 * z2
                if z >= depth[py, px]:
                    continue
                depth[py, px] = z
                triangle_id[py, px] = t


def _triangle_setup(
    triangles: IntArray, projected: FloatArray, view_depth: FloatArray, perspective: bool
) -> FloatArray:
    """Per triangle: 1 / signed area (pixels^-2) and 1 / depth of its vertices, (n, 4).

    The same floating-point operations as :func:`_scan_kernel`'s (so the same values);
    the depth terms are 1 without ``perspective``.
    """
    p0, p1, p2 = (projected[triangles[:, k]] for k in range(3))
    area = (p1[:, 0] - p0[:, 0]) * (p2[:, 1] - p0[:, 1]) - (p2[:, 0] - p0[:, 0]) * (
        p1[:, 1] - p0[:, 1]
    )
    setup = np.ones((triangles.shape[0], 4))
    with np.errstate(divide="ignore"):
        setup[:, 0] = 1.0 / area
        if perspective:
            setup[:, 1:] = 1.0 / view_depth[triangles]
    return setup


@numba.njit(cache=True, nogil=True, inline="always")
def _pixel_attributes(
    t: int,
    px: int,
    py: int,
    triangles: np.ndarray,
    projected: np.ndarray,
    setup: np.ndarray,
    attributes: np.ndarray,
    perspective: bool,
    shading: bool,
    use_texture: bool,
    out: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Vertex attributes of triangle ``t`` at pixel (px, py), perspective-correct, into ``out``.

    With ``shading``, only those :func:`_shade_kernel` reads: the colour (6-8) is left out
    of textured pixels, the uv (9, 10) out of the others.
    """
    i0, i1, i2 = triangles[t, 0], triangles[t, 1], triangles[t, 2]
    x0, y0 = projected[i0, 0], projected[i0, 1]
    x1, y1 = projected[i1, 0], projected[i1, 1]
    x2, y2 = projected[i2, 0], projected[i2, 1]
    b0, b1, b2 = _edge_weights(x0, y0, x1, y1, x2, y2, px, py, setup[t, 0])
    if perspective:
        w0, w1, w2 = setup[t, 1], setup[t, 2], setup[t, 3]
        z = 1.0 / (b0 * w0 + b1 * w1 + b2 * w2)
        c0, c1, c2 = b0 * w0 * z, b1 * w1 * z, b2 * w2 * z
    else:
        c0, c1, c2 = b0, b1, b2
    if not shading:
        for k in range(attributes.shape[1]):
            out[k] = c0 * attributes[i0, k] + c1 * attributes[i1, k] + c2 * attributes[i2, k]
        return
    # what shading reads: position, normal, the flag, then the colour or the uv
    out[11] = c0 * attributes[i0, 11] + c1 * attributes[i1, 11] + c2 * attributes[i2, 11]
    textured = use_texture and out[11] > 0.5
    for k in range(11):
        if (6 <= k < 9 and textured) or (k >= 9 and not textured):
            continue
        out[k] = c0 * attributes[i0, k] + c1 * attributes[i1, k] + c2 * attributes[i2, k]


@numba.njit(cache=True, nogil=True)
def _interpolate_kernel(
    triangles: np.ndarray,
    projected: np.ndarray,
    setup: np.ndarray,
    attributes: np.ndarray,
    perspective: bool,
    triangle_id: np.ndarray,
    gbuffer: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Vertex attributes of each covered pixel's triangle into the G-buffer."""
    height, width = triangle_id.shape
    for y in range(height):
        for x in range(width):
            t = triangle_id[y, x]
            if t >= 0:
                _pixel_attributes(
                    t,
                    x,
                    y,
                    triangles,
                    projected,
                    setup,
                    attributes,
                    perspective,
                    False,
                    False,
                    gbuffer[y, x],
                )


@dataclass(frozen=True, eq=False)
class GBuffer:
    """Per-pixel results of rasterization.

    Attributes
    ----------
    depth : ndarray, shape (height, width), metres
        Distance along the view axis; ``inf`` where nothing was drawn.
    triangle_id : ndarray, shape (height, width), int
        Index of the visible triangle, -1 for background.
    attributes : ndarray, shape (height, width, N_ATTRIBUTES), float32
        World position (3), normal (3), colour (3), uv (2), textured flag (1); undefined
        where ``triangle_id`` is -1.
    """

    depth: FloatArray
    triangle_id: IntArray
    attributes: NDArray[Any]

    @property
    def covered(self) -> NDArray[np.bool_]:
        """Pixels where some triangle was drawn, shape (height, width)."""
        return self.triangle_id >= 0


def _vertex_attributes(mesh: Mesh) -> FloatArray:
    n = mesh.positions.shape[0]
    uvs = mesh.uvs if mesh.uvs is not None else np.zeros((n, 2))
    flag = np.zeros(n)
    if mesh.textured is not None:
        flag[mesh.triangles[mesh.textured].ravel()] = 1.0
    return np.ascontiguousarray(
        np.concatenate([mesh.positions, mesh.normals, mesh.colours, uvs, flag[:, None]], axis=1)
    )


def _project(
    mesh: Mesh,
    camera_from_world: FloatArray,
    project: tuple[float, float, float, float],
    perspective: bool,
) -> tuple[IntArray, FloatArray, FloatArray]:
    """Triangles (contiguous int64), pixel coordinates (n, 2) and view depth (n,) of vertices."""
    fx, fy, cx, cy = project
    points = mesh.positions @ camera_from_world[:3, :3].T + camera_from_world[:3, 3]
    z = points[:, 2]
    projected = np.empty((points.shape[0], 2))
    if perspective:
        safe = np.where(z > 1e-9, z, 1e-9)
        projected[:, 0] = fx * points[:, 0] / safe + cx
        projected[:, 1] = fy * points[:, 1] / safe + cy
    else:
        projected[:, 0] = fx * points[:, 0] + cx
        projected[:, 1] = fy * points[:, 1] + cy
    triangles = np.ascontiguousarray(mesh.triangles, dtype=np.int64)
    return triangles, projected, np.ascontiguousarray(z)


def rasterize(
    mesh: Mesh,
    camera_from_world: FloatArray,
    project: tuple[float, float, float, float],
    size: tuple[int, int],
    *,
    perspective: bool = True,
    near: float = 0.01,
) -> GBuffer:
    """Scan-convert ``mesh`` into a G-buffer.

    Parameters
    ----------
    mesh : Mesh
    camera_from_world : ndarray, shape (4, 4)
    project : (fx, fy, cx, cy), pixels (perspective) or pixels per metre (orthographic)
    size : (width, height), pixels
    perspective : bool
        Pinhole projection ``x = fx X / Z + cx``; otherwise orthographic ``x = fx X + cx``.
    near : float, metres

    Returns
    -------
    GBuffer
    """
    width, height = size
    triangles, projected, z = _project(mesh, camera_from_world, project, perspective)
    depth = np.full((height, width), np.inf)
    triangle_id = np.full((height, width), -1, dtype=np.int64)
    _scan_kernel(
        triangles,
        projected,
        z,
        near if perspective else -np.inf,
        perspective,
        depth,
        triangle_id,
        1,
        0,
    )
    gbuffer = np.empty((height, width, N_ATTRIBUTES), dtype=np.float32)
    _interpolate_kernel(
        triangles,
        projected,
        _triangle_setup(triangles, projected, z, perspective),
        _vertex_attributes(mesh),
        perspective,
        triangle_id,
        gbuffer,
    )
    return GBuffer(depth, triangle_id, gbuffer)


def _light_frame(direction: FloatArray) -> FloatArray:
    """A rotation ``light_from_world`` whose z axis points along the light's travel."""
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
    """The triangles with at least one vertex whose normal is ``facing``."""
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


@numba.njit(cache=True, nogil=True, inline="always")
def _whole_power(base: float, exponent: int) -> float:  # pragma: no cover - compiled
    """``base ** exponent`` for a whole ``exponent`` >= 0, by repeated squaring."""
    out = 1.0
    while exponent:
        if exponent & 1:
            out *= base
        base *= base
        exponent >>= 1
    return out


@numba.njit(cache=True, nogil=True)
def _shade_kernel(
    triangle_id: np.ndarray,
    interpolate: bool,
    gbuffer: np.ndarray,
    triangles: np.ndarray,
    projected: np.ndarray,
    setup: np.ndarray,
    attributes: np.ndarray,
    y_lo: int,
    x_lo: int,
    stride: int,
    phase: int,
    texture: np.ndarray,
    use_texture: bool,
    grey_texture: bool,
    light: np.ndarray,
    eye: np.ndarray,
    intensity: float,
    ambient: float,
    specular: float,
    shininess: float,
    shadow_depth: np.ndarray,
    light_from_world: np.ndarray,
    shadow_scale: float,
    use_shadow: bool,
    image: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Shade the covered pixels of ``image``, a window whose top-left pixel is (x_lo, y_lo).

    A pixel's attributes are read from ``gbuffer`` (same window), or with ``interpolate``
    computed from its triangle (``triangles``, ``projected``, ``setup``, ``attributes``;
    perspective projection) as :func:`_interpolate_kernel` would store them. With
    ``grey_texture`` (all three channels of ``texture`` equal) one channel is sampled.
    Only the pixels :func:`_scan_kernel` draws with ``stride`` and ``phase`` are shaded.
    """
    height, width = triangle_id.shape
    th, tw = texture.shape[0], texture.shape[1]
    size = shadow_depth.shape[0]
    centre = size / 2 - 0.5
    bias = 3.0 / shadow_scale
    whole = int(shininess) if 0 <= shininess <= 1024 and shininess == int(shininess) else -1
    g = np.empty(N_ATTRIBUTES, dtype=np.float32)
    for y in range(height):
        for x in range((y + y_lo - x_lo + phase) % stride, width, stride):
            t = triangle_id[y, x]
            if t < 0:
                continue
            if interpolate:
                _pixel_attributes(
                    t,
                    x + x_lo,
                    y + y_lo,
                    triangles,
                    projected,
                    setup,
                    attributes,
                    True,
                    True,
                    use_texture,
                    g,
                )
            else:
                for k in range(N_ATTRIBUTES):
                    g[k] = gbuffer[y, x, k]
            nx, ny, nz = g[3], g[4], g[5]
            norm = np.sqrt(nx * nx + ny * ny + nz * nz) + 1e-12
            nx, ny, nz = nx / norm, ny / norm, nz / norm
            vx, vy, vz = eye[0] - g[0], eye[1] - g[1], eye[2] - g[2]
            vn = np.sqrt(vx * vx + vy * vy + vz * vz) + 1e-12
            vx, vy, vz = vx / vn, vy / vn, vz / vn
            if nx * vx + ny * vy + nz * vz < 0:
                nx, ny, nz = -nx, -ny, -nz
            r, gg, b = g[6], g[7], g[8]
            if use_texture and g[11] > 0.5:
                u = min(max(g[9], 0.0), tw - 1.0)
                v = min(max(g[10], 0.0), th - 1.0)
                u0, v0 = int(u), int(v)
                u1, v1 = min(u0 + 1, tw - 1), min(v0 + 1, th - 1)
                fu, fv = u - u0, v - v0
                r = (1 - fv) * ((1 - fu) * texture[v0, u0, 0] + fu * texture[v0, u1, 0]) + fv * (
                    (1 - fu) * texture[v1, u0, 0] + fu * texture[v1, u1, 0]
                )
                if grey_texture:
                    gg = b = r
                else:
                    gg = (1 - fv) * (
                        (1 - fu) * texture[v0, u0, 1] + fu * texture[v0, u1, 1]
                    ) + fv * ((1 - fu) * texture[v1, u0, 1] + fu * texture[v1, u1, 1])
                    b = (1 - fv) * (
                        (1 - fu) * texture[v0, u0, 2] + fu * texture[v0, u1, 2]
                    ) + fv * ((1 - fu) * texture[v1, u0, 2] + fu * texture[v1, u1, 2])
            lambert = max(nx * light[0] + ny * light[1] + nz * light[2], 0.0)
            lit = 1.0
            if use_shadow and lambert > 0:
                px = (
                    light_from_world[0, 0] * g[0]
                    + light_from_world[0, 1] * g[1]
                    + light_from_world[0, 2] * g[2]
                    + light_from_world[0, 3]
                )
                py = (
                    light_from_world[1, 0] * g[0]
                    + light_from_world[1, 1] * g[1]
                    + light_from_world[1, 2] * g[2]
                    + light_from_world[1, 3]
                )
                pz = (
                    light_from_world[2, 0] * g[0]
                    + light_from_world[2, 1] * g[1]
                    + light_from_world[2, 2] * g[2]
                    + light_from_world[2, 3]
                )
                su = min(max(int(np.rint(px * shadow_scale + centre)), 0), size - 1)
                sv = min(max(int(np.rint(py * shadow_scale + centre)), 0), size - 1)
                if pz > shadow_depth[sv, su] + bias:
                    lit = 0.0
            hx, hy, hz = light[0] + vx, light[1] + vy, light[2] + vz
            hn = np.sqrt(hx * hx + hy * hy + hz * hz) + 1e-12
            spec = 0.0
            if lambert > 0:
                cosine = max((nx * hx + ny * hy + nz * hz) / hn, 0.0)
                spec = _whole_power(cosine, whole) if whole >= 0 else cosine**shininess
            diffuse = ambient + intensity * lambert * lit
            highlight = specular * spec * lit
            image[y, x, 0] = min(max(r * diffuse + highlight, 0.0), 1.0)
            image[y, x, 1] = min(max(gg * diffuse + highlight, 0.0), 1.0)
            image[y, x, 2] = min(max(b * diffuse + highlight, 0.0), 1.0)


#: ``texture`` to ``use_shadow`` of :func:`_shade_kernel`.
_ShadingArguments = tuple[
    NDArray[Any],
    bool,
    bool,
    FloatArray,
    FloatArray,
    float,
    float,
    float,
    float,
    FloatArray,
    FloatArray,
    float,
    bool,
]


def _texture_arguments(texture: NDArray[Any] | None) -> tuple[NDArray[Any], bool, bool]:
    """``texture``, ``use_texture`` and ``grey_texture`` of :func:`_shade_kernel`."""
    if texture is None:
        return np.zeros((1, 1, 3), dtype=np.float32), False, False
    tex = np.ascontiguousarray(texture, dtype=np.float32)
    grey = np.array_equal(tex[..., 0], tex[..., 1]) and np.array_equal(tex[..., 0], tex[..., 2])
    return tex, True, bool(grey)


def _shading_arguments(
    camera_from_world: FloatArray,
    lighting: Lighting,
    texture: tuple[NDArray[Any], bool, bool],
    shadows: ShadowMap | None,
) -> _ShadingArguments:
    """The shading arguments of :func:`_shade_kernel`, from ``texture`` to ``use_shadow``.

    ``texture`` is what :func:`_texture_arguments` gives.
    """
    light = np.asarray(lighting.direction, float) / np.linalg.norm(lighting.direction)
    eye = -camera_from_world[:3, :3].T @ camera_from_world[:3, 3]
    if shadows is not None:
        depth, light_from_world, scale = shadows.depth, shadows.light_from_world, shadows.scale
    else:
        depth, light_from_world, scale = np.zeros((1, 1)), np.eye(4), 1.0
    return (
        *texture,
        light,
        eye,
        float(lighting.intensity),
        float(lighting.ambient),
        float(lighting.specular),
        float(lighting.shininess),
        depth,
        light_from_world,
        float(scale),
        shadows is not None,
    )


def _background_image(
    height: int, width: int, background: tuple[float, float, float] | NDArray[Any]
) -> NDArray[Any]:
    """An image of the background colour, shape (height, width, 3), float32."""
    image = np.empty((height, width, 3), dtype=np.float32)
    image.reshape(height, width * 3)[:] = np.tile(np.asarray(background, np.float32), width)
    return image


def shade(
    gbuffer: GBuffer,
    mesh: Mesh,
    camera_from_world: FloatArray,
    lighting: Lighting,
    *,
    texture: NDArray[Any] | None = None,
    background: tuple[float, float, float] = (0.55, 0.55, 0.58),
) -> NDArray[Any]:
    """Shade a G-buffer: texture or vertex colour, Lambert diffuse, Blinn-Phong specular.

    Surfaces are lit from both sides (normals are turned towards the viewer). With
    ``lighting.shadows``, a shadow map of ``mesh`` decides which points see the light.

    Parameters
    ----------
    gbuffer : GBuffer
    mesh : Mesh
        The mesh that was rasterized (for shadows).
    camera_from_world : ndarray, shape (4, 4)
    lighting : Lighting
    texture : ndarray, shape (h, w, 3), float32 RGB in [0, 1], optional
    background : (r, g, b)

    Returns
    -------
    ndarray, shape (height, width, 3), float32, linear RGB
    """
    height, width = gbuffer.depth.shape
    image = _background_image(height, width, background)
    shadows = shadow_map(mesh, lighting) if lighting.shadows else None
    _shade_kernel(
        gbuffer.triangle_id,
        False,
        gbuffer.attributes,
        np.zeros((0, 3), dtype=np.int64),
        np.zeros((0, 2)),
        np.zeros((0, 4)),
        np.zeros((0, N_ATTRIBUTES)),
        0,
        0,
        1,
        0,
        *_shading_arguments(camera_from_world, lighting, _texture_arguments(texture), shadows),
        image,
    )
    return image


class Renderer:
    """Renders frames through one camera, keeping its buffers from frame to frame.

    ``Renderer(camera, ...).render(mesh, lighting)`` gives exactly what :func:`render`
    gives (the same pixels, unless back faces are culled). It is faster, the more so for
    a sequence of frames: the supersampled z-buffer and the shadow map are allocated
    once, only the window the previous frame drew into is cleared, attributes are
    interpolated and shaded in one pass without a G-buffer, and only the window around
    the mesh's projected vertices (aligned to the supersampling blocks) is shaded and
    averaged down, the rest of the image being background. A texture is checked
    (contiguous float32, grey or not) once while the same array object is passed: do not
    modify it in place between frames.

    Parameters
    ----------
    camera : PinholeCamera
    supersample : int
        Render at this many times the resolution and average down (anti-aliasing).
    background : (r, g, b)
    cull_back_faces : bool
        Leave out triangles whose vertex normals all point away from the camera (and,
        in the shadow map, from the light): the same image, faster, for closed meshes
        whose normals point outwards (and single-sided surfaces never seen from behind).

    Attributes
    ----------
    factor : int
        The supersampling factor (at least 1).
    background : ndarray, shape (3,), float32
    cull_back_faces : bool
    """

    def __init__(
        self,
        camera: PinholeCamera,
        *,
        supersample: int = 2,
        background: tuple[float, float, float] = (0.55, 0.55, 0.58),
        cull_back_faces: bool = False,
    ) -> None:
        self.camera = camera
        self.cull_back_faces = cull_back_faces
        self.factor = supersample if supersample > 1 else 1
        self._big = camera.scaled(self.factor) if self.factor > 1 else camera
        height, width = self._big.height, self._big.width
        self._depth = np.full((height, width), np.inf)
        self._ids = np.full((height, width), -1, dtype=np.int64)
        self._shaded = np.empty((height, width, 3), dtype=np.float32)
        self.background = np.asarray(background, np.float32)
        self._background_row = np.tile(self.background, (width, 1))
        self._background = _background_image(camera.height, camera.width, background)
        self._dirty = (0, 0, 0, 0)
        self._shadow: tuple[FloatArray, IntArray] | None = None
        self._texture_cache: tuple[Any, tuple[NDArray[Any], bool, bool]] | None = None

    def _window(self, projected: FloatArray, z: FloatArray) -> tuple[int, int, int, int]:
        """(y0, y1, x0, x1), end-exclusive, holding every drawable triangle, block-aligned."""
        front = projected[z >= self.camera.near]
        if not len(front):
            return 0, 0, 0, 0
        f, big = self.factor, self._big
        lo = np.floor(front.min(axis=0))
        hi = np.ceil(front.max(axis=0)) + 1
        x0 = int(np.clip(lo[0], 0, big.width)) // f * f
        y0 = int(np.clip(lo[1], 0, big.height)) // f * f
        x1 = -(-int(np.clip(hi[0], 0, big.width)) // f) * f
        y1 = -(-int(np.clip(hi[1], 0, big.height)) // f) * f
        if x1 <= x0 or y1 <= y0:
            return 0, 0, 0, 0
        return y0, y1, x0, x1

    @property
    def window(self) -> tuple[int, int, int, int]:
        """(y0, y1, x0, x1), pixels, end-exclusive: outside it the last image is background."""
        y0, y1, x0, x1 = self._dirty
        f = self.factor
        return y0 // f, y1 // f, x0 // f, x1 // f

    def render(
        self, mesh: Mesh, lighting: Lighting, *, texture: NDArray[Any] | None = None
    ) -> tuple[NDArray[Any], FloatArray]:
        """Render ``mesh``: shaded image and depth (as :func:`render`; new arrays each call).

        Parameters
        ----------
        mesh : Mesh
        lighting : Lighting
        texture : ndarray, shape (h, w, 3), float32 RGB, optional

        Returns
        -------
        image : ndarray, shape (height, width, 3), float32, linear RGB in [0, 1]
        depth : ndarray, shape (height, width), metres
            At full resolution (nearest sample of each pixel's block); ``inf`` for
            background.
        """
        return self._draw([mesh], lighting, texture, 1)

    def render_interleaved(
        self, meshes: list[Mesh], lighting: Lighting, *, texture: NDArray[Any] | None = None
    ) -> tuple[NDArray[Any], FloatArray]:
        """The average of ``meshes`` (e.g. instants of a motion), by interleaved sampling.

        Each mesh is drawn at every ``supersample``-th sample of the supersampled image:
        in row ``r`` of each pixel's ``supersample`` x ``supersample`` block, mesh ``j``
        takes column ``(r + j + 1) % supersample``, so each takes one sample per row and
        column of every pixel, and the pixel's average mixes all meshes equally: a
        space-time box filter with as many samples per pixel as :meth:`render` draws,
        where rendering each mesh in full and averaging draws ``supersample`` times more.
        A still scene gives exactly :meth:`render`'s image.

        Parameters
        ----------
        meshes : list of Mesh
            As many as the supersampling factor (or one).
        lighting : Lighting
            Shared; each mesh casts its own shadows.
        texture : ndarray, shape (h, w, 3), float32 RGB, optional

        Returns
        -------
        image : ndarray, shape (height, width, 3), float32, linear RGB in [0, 1]
        depth : ndarray, shape (height, width), metres
            Of the last mesh (its samples are the blocks' centres, as in :meth:`render`);
            ``inf`` for background.

        Raises
        ------
        ValueError
            If there are neither one nor ``supersample`` meshes.
        """
        if len(meshes) not in (1, self.factor):
            raise ValueError(
                f"interleaved sampling takes 1 or {self.factor} meshes, got {len(meshes)}"
            )
        return self._draw(meshes, lighting, texture, len(meshes))

    def _draw(
        self,
        meshes: list[Mesh],
        lighting: Lighting,
        texture: NDArray[Any] | None,
        stride: int,
    ) -> tuple[NDArray[Any], FloatArray]:
        camera, big, f = self.camera, self._big, self.factor
        cfw = camera.camera_from_world
        project = (big.fx, big.fy, big.cx, big.cy)
        scenes = [(mesh, *_project(mesh, cfw, project, True)) for mesh in meshes]
        if self.cull_back_faces:
            eye = -cfw[:3, :3].T @ cfw[:3, 3]
            scenes = [
                (
                    mesh,
                    _facing_triangles(
                        triangles, np.einsum("vi,vi->v", mesh.normals, eye - mesh.positions) >= 0
                    ),
                    projected,
                    z,
                )
                for mesh, triangles, projected, z in scenes
            ]
        y0, y1, x0, x1 = self._dirty
        self._depth[y0:y1, x0:x1] = np.inf
        self._ids[y0:y1, x0:x1] = -1
        windows = np.array([self._window(projected, z) for _, _, projected, z in scenes])
        drawn = windows[windows[:, 1] > windows[:, 0]]
        y0, y1, x0, x1 = self._dirty = (
            (
                int(drawn[:, 0].min()),
                int(drawn[:, 1].max()),
                int(drawn[:, 2].min()),
                int(drawn[:, 3].max()),
            )
            if len(drawn)
            else (0, 0, 0, 0)
        )
        image = self._background.copy()
        if y1 > y0:
            shaded = self._shaded[y0:y1, x0:x1]
            shaded[:] = self._background_row[: x1 - x0]
            for phase, (mesh, triangles, projected, z) in enumerate(scenes):
                _scan_kernel(
                    triangles,
                    projected,
                    z,
                    camera.near,
                    True,
                    self._depth,
                    self._ids,
                    stride,
                    phase + 1,
                )
                shadows = self._shadow_map(mesh, lighting)
                _shade_kernel(
                    self._ids[y0:y1, x0:x1],
                    True,
                    np.zeros((0, 0, N_ATTRIBUTES), dtype=np.float32),
                    triangles,
                    projected,
                    _triangle_setup(triangles, projected, z, True),
                    _vertex_attributes(mesh),
                    y0,
                    x0,
                    stride,
                    phase + 1,
                    *_shading_arguments(cfw, lighting, self._texture(texture), shadows),
                    shaded,
                )
            if f > 1:
                image[y0 // f : y1 // f, x0 // f : x1 // f] = cv2.resize(
                    shaded, ((x1 - x0) // f, (y1 - y0) // f), interpolation=cv2.INTER_AREA
                )
            else:
                image[y0:y1, x0:x1] = shaded
        depth = np.ascontiguousarray(self._depth[f // 2 :: f, f // 2 :: f])
        return image, depth

    def _texture(self, texture: NDArray[Any] | None) -> tuple[NDArray[Any], bool, bool]:
        """:func:`_texture_arguments`, kept while the same texture array comes back."""
        if self._texture_cache is None or self._texture_cache[0] is not texture:
            self._texture_cache = (texture, _texture_arguments(texture))
        return self._texture_cache[1]

    def _shadow_map(self, mesh: Mesh, lighting: Lighting) -> ShadowMap | None:
        if not lighting.shadows:
            return None
        size = lighting.shadow_map_size
        if self._shadow is None or self._shadow[0].shape[0] < size:
            self._shadow = (np.empty((size, size)), np.empty((size, size), dtype=np.int64))
        depth, triangle_id = self._shadow
        return _shadow_depth(
            mesh, lighting, depth[:size, :size], triangle_id[:size, :size], self.cull_back_faces
        )


def render(
    mesh: Mesh,
    camera: PinholeCamera,
    lighting: Lighting,
    *,
    texture: NDArray[Any] | None = None,
    supersample: int = 2,
    background: tuple[float, float, float] = (0.55, 0.55, 0.58),
) -> tuple[NDArray[Any], FloatArray]:
    """Render ``mesh`` seen by ``camera``: shaded image and depth.

    Parameters
    ----------
    mesh : Mesh
    camera : PinholeCamera
    lighting : Lighting
    texture : ndarray, shape (h, w, 3), float32 RGB, optional
    supersample : int
        Render at this many times the resolution and average down (anti-aliasing).
    background : (r, g, b)

    Returns
    -------
    image : ndarray, shape (height, width, 3), float32, linear RGB in [0, 1]
    depth : ndarray, shape (height, width), metres
        At full resolution (nearest sample of each pixel's block); ``inf`` for background.
    """
    renderer = Renderer(camera, supersample=supersample, background=background)
    return renderer.render(mesh, lighting, texture=texture)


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


def box_mesh(
    world_from_box: FloatArray,
    half_size: FloatArray,
    colour: tuple[float, float, float],
) -> Mesh:
    """A box centred on its frame's origin, flat-shaded (24 vertices, 12 triangles).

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
    """A textured square in its frame's xy plane, facing +z (a printed marker).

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
