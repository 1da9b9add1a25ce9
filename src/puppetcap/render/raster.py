"""A small software rasterizer: triangles, z-buffer, Lambert/Blinn shading, textures, shadows.

Deferred design: a numba-compiled kernel scan-converts triangles into a G-buffer holding,
per pixel, the depth, the triangle id and perspective-correct interpolated vertex
attributes (world position, normal, colour, texture coordinates); shading then runs on
the whole G-buffer with numpy. A shadow map is the same kernel run from the light with an
orthographic projection.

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


@numba.njit(cache=True)
def _rasterize_kernel(
    triangles: np.ndarray,
    projected: np.ndarray,
    view_depth: np.ndarray,
    attributes: np.ndarray,
    near: float,
    perspective: bool,
    depth: np.ndarray,
    triangle_id: np.ndarray,
    gbuffer: np.ndarray,
) -> None:  # pragma: no cover - compiled
    height, width = depth.shape
    n_attr = attributes.shape[1]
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
            for px in range(xmin, xmax + 1):
                b0 = ((x1 - px) * (y2 - py) - (x2 - px) * (y1 - py)) * inv_area
                b1 = ((x2 - px) * (y0 - py) - (x0 - px) * (y2 - py)) * inv_area
                b2 = 1.0 - b0 - b1
                if b0 < 0.0 or b1 < 0.0 or b2 < 0.0:
                    continue
                if perspective:
                    inv_z = b0 * w0 + b1 * w1 + b2 * w2
                    z = 1.0 / inv_z
                else:
                    z = b0 * z0 + b1 * z1 + b2 * z2
                if z >= depth[py, px]:
                    continue
                depth[py, px] = z
                triangle_id[py, px] = t
                c0 = b0 * w0 * z if perspective else b0
                c1 = b1 * w1 * z if perspective else b1
                c2 = b2 * w2 * z if perspective else b2
                for k in range(n_attr):
                    gbuffer[py, px, k] = (
                        c0 * attributes[i0, k] + c1 * attributes[i1, k] + c2 * attributes[i2, k]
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
    depth = np.full((height, width), np.inf)
    triangle_id = np.full((height, width), -1, dtype=np.int64)
    gbuffer = np.empty((height, width, N_ATTRIBUTES), dtype=np.float32)
    _rasterize_kernel(
        np.ascontiguousarray(mesh.triangles, dtype=np.int64),
        projected,
        np.ascontiguousarray(z),
        _vertex_attributes(mesh),
        near if perspective else -np.inf,
        perspective,
        depth,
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


def shadow_map(mesh: Mesh, lighting: Lighting) -> ShadowMap:
    """Render the shadow map of ``mesh`` for ``lighting``'s direction."""
    rotation = _light_frame(lighting.direction)
    local = mesh.positions @ rotation.T
    lo, hi = local.min(axis=0), local.max(axis=0)
    extent = float(max(hi[0] - lo[0], hi[1] - lo[1], 1e-6)) * 1.05
    size = lighting.shadow_map_size
    scale = size / extent
    centre = 0.5 * (lo + hi)
    light_from_world = np.eye(4)
    light_from_world[:3, :3] = rotation
    light_from_world[:3, 3] = -rotation @ centre + np.array([0, 0, extent])
    half = size / 2 - 0.5
    shadow = rasterize(
        mesh, light_from_world, (scale, scale, half, half), (size, size), perspective=False
    )
    return ShadowMap(light_from_world, scale, shadow.depth)


@numba.njit(cache=True)
def _shade_kernel(
    triangle_id: np.ndarray,
    gbuffer: np.ndarray,
    texture: np.ndarray,
    use_texture: bool,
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
    height, width = triangle_id.shape
    th, tw = texture.shape[0], texture.shape[1]
    size = shadow_depth.shape[0]
    centre = size / 2 - 0.5
    bias = 3.0 / shadow_scale
    for y in range(height):
        for x in range(width):
            if triangle_id[y, x] < 0:
                continue
            g = gbuffer[y, x]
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
                gg = (1 - fv) * ((1 - fu) * texture[v0, u0, 1] + fu * texture[v0, u1, 1]) + fv * (
                    (1 - fu) * texture[v1, u0, 1] + fu * texture[v1, u1, 1]
                )
                b = (1 - fv) * ((1 - fu) * texture[v0, u0, 2] + fu * texture[v0, u1, 2]) + fv * (
                    (1 - fu) * texture[v1, u0, 2] + fu * texture[v1, u1, 2]
                )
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
                spec = max((nx * hx + ny * hy + nz * hz) / hn, 0.0) ** shininess
            diffuse = ambient + intensity * lambert * lit
            highlight = specular * spec * lit
            image[y, x, 0] = min(max(r * diffuse + highlight, 0.0), 1.0)
            image[y, x, 1] = min(max(gg * diffuse + highlight, 0.0), 1.0)
            image[y, x, 2] = min(max(b * diffuse + highlight, 0.0), 1.0)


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
    image = np.empty((height, width, 3), dtype=np.float32)
    image[:] = np.asarray(background, dtype=np.float32)
    light = np.asarray(lighting.direction, float) / np.linalg.norm(lighting.direction)
    eye = -camera_from_world[:3, :3].T @ camera_from_world[:3, 3]
    if lighting.shadows:
        shadows = shadow_map(mesh, lighting)
        depth, light_from_world, scale = shadows.depth, shadows.light_from_world, shadows.scale
    else:
        depth, light_from_world, scale = np.zeros((1, 1)), np.eye(4), 1.0
    tex = texture if texture is not None else np.zeros((1, 1, 3), dtype=np.float32)
    _shade_kernel(
        gbuffer.triangle_id,
        gbuffer.attributes,
        np.ascontiguousarray(tex, dtype=np.float32),
        texture is not None,
        light,
        eye,
        float(lighting.intensity),
        float(lighting.ambient),
        float(lighting.specular),
        float(lighting.shininess),
        depth,
        light_from_world,
        float(scale),
        bool(lighting.shadows),
        image,
    )
    return image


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
    big = camera.scaled(supersample) if supersample > 1 else camera
    gbuffer = rasterize(
        mesh,
        camera.camera_from_world,
        (big.fx, big.fy, big.cx, big.cy),
        (big.width, big.height),
        near=camera.near,
    )
    image = shade(
        gbuffer, mesh, camera.camera_from_world, lighting, texture=texture, background=background
    )
    depth = gbuffer.depth
    if supersample > 1:
        image = cv2.resize(image, (camera.width, camera.height), interpolation=cv2.INTER_AREA)
        depth = depth[supersample // 2 :: supersample, supersample // 2 :: supersample]
    return image, depth


def distort_image(
    image: NDArray[Any],
    camera_matrix: FloatArray,
    distortion: FloatArray,
) -> NDArray[Any]:
    """Apply OpenCV lens distortion to an ideal pinhole image (same intrinsics).

    Each output pixel is the ideal image sampled where its undistorted ray lands, so a
    world point imaged by :func:`cv2.projectPoints` with ``distortion`` appears there.

    Parameters
    ----------
    image : ndarray, shape (height, width, channels), float32
    camera_matrix : ndarray, shape (3, 3)
    distortion : ndarray, shape (k,), OpenCV coefficients (k1, k2, p1, p2, k3, ...)

    Returns
    -------
    ndarray, same shape as ``image``
    """
    height, width = image.shape[:2]
    key = (width, height, tuple(np.ravel(camera_matrix)), tuple(np.ravel(distortion)))
    if key not in _DISTORTION_MAPS:
        xs, ys = np.meshgrid(
            np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64)
        )
        pixels = np.stack([xs.ravel(), ys.ravel()], axis=1).reshape(-1, 1, 2)
        ideal = cv2.undistortPoints(pixels, camera_matrix, distortion, P=camera_matrix)
        ideal = ideal.reshape(height, width, 2).astype(np.float32)
        _DISTORTION_MAPS.clear()
        _DISTORTION_MAPS[key] = cv2.convertMaps(ideal[..., 0], ideal[..., 1], cv2.CV_16SC2)
    map1, map2 = _DISTORTION_MAPS[key]
    return cv2.remap(image, map1, map2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


_DISTORTION_MAPS: dict[tuple, tuple[NDArray, NDArray]] = {}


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
    half = np.asarray(half_size, float)
    positions, normals = [], []
    for axis in range(3):
        for sign in (1.0, -1.0):
            n = np.zeros(3)
            n[axis] = sign
            u = np.zeros(3)
            u[(axis + 1) % 3] = 1.0
            v = np.cross(n, u)
            for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                positions.append(half * (n + a * u + b * v))
                normals.append(n)
    local = np.array(positions)
    rot = world_from_box[:3, :3]
    world = local @ rot.T + world_from_box[:3, 3]
    quads = np.arange(24).reshape(6, 4)
    triangles = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]], axis=0)
    triangles = triangles.reshape(2, 6, 3).transpose(1, 0, 2).reshape(12, 3)
    return Mesh(
        world,
        np.array(normals) @ rot.T,
        np.tile(np.asarray(colour, float), (24, 1)),
        triangles.astype(np.int64),
    )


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
