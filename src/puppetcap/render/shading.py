"""Shading of rasterized pixels: Lambert and Blinn-Phong terms, textures, shadows, sky.

:class:`Lighting` describes the light; :func:`shade` shades a G-buffer, and the compiled
kernel :func:`_shade_kernel` is shared with :class:`~puppetcap.render.renderer.Renderer`.
Conventions as in :mod:`puppetcap.render.raster`: camera frame OpenCV's (x right, y down,
z forward), metres, linear RGB floats in [0, 1].
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

from puppetcap.render.raster import (
    N_ATTRIBUTES,
    FloatArray,
    GBuffer,
    Lighting,
    Mesh,
    _background_image,
    _pixel_attributes,
)
from puppetcap.render.shadows import ShadowMap, shadow_map


class Triangles(NamedTuple):
    """The triangles a pixel's attributes are interpolated from (when not from a G-buffer).

    ``triangles (t, 3)`` vertex indices, ``projected (v, 2)`` pixel positions, ``setup
    (t, 4)`` (:func:`~puppetcap.render.raster._triangle_setup`) and ``attributes (v,
    N_ATTRIBUTES)`` (:func:`~puppetcap.render.raster._vertex_attributes`).
    """

    triangles: NDArray[Any]
    projected: NDArray[Any]
    setup: NDArray[Any]
    attributes: NDArray[Any]


class Window(NamedTuple):
    """Where the shaded pixels are: the window's top-left pixel and the sample pattern.

    ``y_lo``, ``x_lo`` (pixels); only the pixels :func:`~puppetcap.render.raster.
    _scan_kernel` draws with ``stride`` and ``phase`` are shaded.
    """

    y_lo: int
    x_lo: int
    stride: int
    phase: int


class Texture(NamedTuple):
    """The surface texture.

    ``texture (h, w, 3)`` float32 RGB, ``use_texture``, ``grey_texture`` (all channels
    equal: one is sampled).
    """

    texture: NDArray[Any]
    use_texture: bool
    grey_texture: bool


class Light(NamedTuple):
    """The light and the viewer.

    Unit ``light`` direction and the ``eye`` (world, metres), ``intensity``, ``ambient``,
    ``specular`` and ``shininess``.
    """

    light: FloatArray
    eye: FloatArray
    intensity: float
    ambient: float
    specular: float
    shininess: float


class Shadow(NamedTuple):
    """The shadow map.

    ``depth (s, s)``, ``light_from_world (4, 4)``, ``scale`` (pixels per metre) and
    ``use_shadow`` (False: no shadows, the rest are placeholders).
    """

    depth: FloatArray
    light_from_world: FloatArray
    scale: float
    use_shadow: bool


@numba.njit(cache=True, nogil=True, inline="always")
def _whole_power(base: float, exponent: int) -> float:  # pragma: no cover - compiled
    """Compute ``base ** exponent`` for a whole ``exponent`` >= 0 by repeated squaring."""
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
    mesh: Triangles,
    window: Window,
    tex: Texture,
    lights: Light,
    shadow: Shadow,
    image: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Shade the covered pixels of ``image``, a window whose top-left pixel is (x_lo, y_lo).

    A pixel's attributes are read from ``gbuffer`` (same window), or with ``interpolate``
    computed from its triangle (``mesh``; perspective projection) as
    :func:`_interpolate_kernel` would store them. With ``grey_texture`` (all three channels
    of ``texture`` equal) one channel is sampled. Only the pixels :func:`_scan_kernel`
    draws with ``stride`` and ``phase`` are shaded.
    """
    triangles, projected, setup, attributes = mesh
    y_lo, x_lo, stride, phase = window
    texture, use_texture, grey_texture = tex
    light, eye, intensity, ambient, specular, shininess = lights
    shadow_depth, light_from_world, shadow_scale, use_shadow = shadow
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


def _texture_arguments(texture: NDArray[Any] | None) -> Texture:
    """Return the :class:`Texture` argument of :func:`_shade_kernel`."""
    if texture is None:
        return Texture(np.zeros((1, 1, 3), dtype=np.float32), False, False)
    tex = np.ascontiguousarray(texture, dtype=np.float32)
    grey = np.array_equal(tex[..., 0], tex[..., 1]) and np.array_equal(tex[..., 0], tex[..., 2])
    return Texture(tex, True, bool(grey))


def _shading_arguments(
    camera_from_world: FloatArray,
    lighting: Lighting,
    shadows: ShadowMap | None,
) -> tuple[Light, Shadow]:
    """Return the :class:`Light` and :class:`Shadow` arguments of :func:`_shade_kernel`."""
    light = np.asarray(lighting.direction, float) / np.linalg.norm(lighting.direction)
    eye = -camera_from_world[:3, :3].T @ camera_from_world[:3, 3]
    if shadows is not None:
        depth, light_from_world, scale = shadows.depth, shadows.light_from_world, shadows.scale
    else:
        depth, light_from_world, scale = np.zeros((1, 1)), np.eye(4), 1.0
    return (
        Light(
            light,
            eye,
            float(lighting.intensity),
            float(lighting.ambient),
            float(lighting.specular),
            float(lighting.shininess),
        ),
        Shadow(depth, light_from_world, float(scale), shadows is not None),
    )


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
        Triangles(
            np.zeros((0, 3), dtype=np.int64),
            np.zeros((0, 2)),
            np.zeros((0, 4)),
            np.zeros((0, N_ATTRIBUTES)),
        ),
        Window(0, 0, 1, 0),
        _texture_arguments(texture),
        *_shading_arguments(camera_from_world, lighting, shadows),
        image,
    )
    return image
