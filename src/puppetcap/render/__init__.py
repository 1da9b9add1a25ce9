"""Rendering: a numba-compiled software rasterizer (:mod:`puppetcap.render.raster`) and the
character previews built on it."""
