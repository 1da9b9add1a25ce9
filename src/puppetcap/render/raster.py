"""A small software rasterizer: triangles, z-buffer, G-buffer; the scene's camera and light.

Deferred design: a numba-compiled kernel scan-converts triangles into a z-buffer (per
pixel the depth and the id of the nearest triangle; each row of a triangle only over the
span its edges bound). The visible triangle's perspective-correct vertex attributes
(world position, normal, colour, texture coordinates) are then interpolated at each
pixel, into a G-buffer (:func:`rasterize`, shaded by :func:`puppetcap.render.shading.shade`)
or straight into the numba shading kernel (:mod:`puppetcap.render.renderer`). Shadow maps
(:mod:`~puppetcap.render.shadows`) are the z-buffer pass run from the light; lens
distortion is :mod:`~puppetcap.render.lens`; boxes and quads are
:mod:`~puppetcap.render.primitives`.

Conventions: the camera frame is OpenCV's (x right, y down, z forward); pixel centres at
integer coordinates; ``camera_from_world`` maps world points (metres) to the camera frame.
Colours are linear RGB floats in ``[0, 1]``; images returned as float32 (height, width, 3)
RGB. Texture coordinates ``(u, v)`` are in texture pixels (x right, y down) so a texture
of shape (h, w, 3) spans ``u in [-0.5, w - 0.5]``. Triangles with any vertex closer than
``near`` to the camera are dropped (no near-plane clipping): keep the scene in front.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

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
        """Check the fields' shapes and values (an error naming the field otherwise)."""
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
        """Return the same camera at ``factor`` times the resolution (for supersampling)."""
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


def _background_image(
    height: int, width: int, background: tuple[float, float, float] | NDArray[Any]
) -> NDArray[Any]:
    """Return an image of the background colour, shape (height, width, 3), float32."""
    image = np.empty((height, width, 3), dtype=np.float32)
    image.reshape(height, width * 3)[:] = np.tile(np.asarray(background, np.float32), width)
    return image
