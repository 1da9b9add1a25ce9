"""Rendering: a numba-compiled software rasterizer and the character previews built on it.

:mod:`~puppetcap.render.raster` (scan conversion, the camera and the light),
:mod:`~puppetcap.render.shading`, :mod:`~puppetcap.render.shadows`,
:mod:`~puppetcap.render.lens` (distortion), :mod:`~puppetcap.render.primitives` (boxes,
quads), :mod:`~puppetcap.render.renderer` (frames and sequences), and the previews
(:mod:`~puppetcap.render.preview`, :mod:`~puppetcap.render.skinning`,
:mod:`~puppetcap.render.scene`).
"""
