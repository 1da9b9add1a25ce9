"""Rendering meshes to images: :class:`Renderer` for frame sequences, :func:`render` for one.

:class:`Renderer` keeps its buffers between the frames of a sequence, works only in the
window the mesh covers, can cull back faces of closed meshes, and averages several meshes
(instants of a motion) by interleaved sampling for motion blur.

Conventions as in :mod:`puppetcap.render.raster`: camera frame OpenCV's (x right, y down,
z forward), metres, linear RGB floats in [0, 1].
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from puppetcap.render.raster import (
    N_ATTRIBUTES,
    FloatArray,
    IntArray,
    Lighting,
    Mesh,
    PinholeCamera,
    _background_image,
    _project,
    _scan_kernel,
    _triangle_setup,
    _vertex_attributes,
)
from puppetcap.render.shading import (
    Texture,
    Triangles,
    Window,
    _shade_kernel,
    _shading_arguments,
    _texture_arguments,
)
from puppetcap.render.shadows import ShadowMap, _facing_triangles, _shadow_depth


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
        self._texture_cache: tuple[Any, Texture] | None = None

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
        """Return the average of ``meshes`` (e.g. instants of a motion), by interleaved sampling.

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
                    Triangles(
                        triangles,
                        projected,
                        _triangle_setup(triangles, projected, z, True),
                        _vertex_attributes(mesh),
                    ),
                    Window(y0, x0, stride, phase + 1),
                    self._texture(texture),
                    *_shading_arguments(cfw, lighting, shadows),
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

    def _texture(self, texture: NDArray[Any] | None) -> Texture:
        """Return :func:`_texture_arguments`, kept while the same texture array comes back."""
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
