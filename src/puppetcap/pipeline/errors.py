"""The pipeline stage's error class."""

from __future__ import annotations

from puppetcap.errors import PuppetcapError


class PipelineError(PuppetcapError, ValueError):
    """Bad input to the frames-to-angles pipeline: a video, a camera, an option."""
