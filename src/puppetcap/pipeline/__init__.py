"""Camera frames to joint angles: the capture stage, then the pose stage, then a track file.

Public API: :class:`PuppetPipeline`, :class:`PuppetFrame`, :func:`track_file_frame`,
:func:`write_track_file` (:mod:`puppetcap.pipeline.frames`); drawing a frame's result
(:mod:`puppetcap.pipeline.overlay`); ``puppetcap track`` and ``puppetcap rig calibrate``
(:mod:`puppetcap.pipeline.cli`). It sits above ``capture`` and ``pose`` (which do not
import each other) and below ``motiondb``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from puppetcap.lazy import lazy_attributes

if TYPE_CHECKING:
    from puppetcap.pipeline.frames import (
        PuppetFrame,
        PuppetPipeline,
        track_file_frame,
        write_track_file,
    )

_HOMES = {
    "PuppetFrame": "puppetcap.pipeline.frames",
    "PuppetPipeline": "puppetcap.pipeline.frames",
    "track_file_frame": "puppetcap.pipeline.frames",
    "write_track_file": "puppetcap.pipeline.frames",
}

__all__ = ["PuppetFrame", "PuppetPipeline", "track_file_frame", "write_track_file"]

__getattr__ = lazy_attributes(__name__, _HOMES)
