"""The capture stage's error class."""

from __future__ import annotations

from puppetcap.errors import PuppetcapError


class CaptureError(PuppetcapError, ValueError):
    """Bad capture input: unknown dictionary, unreadable image or video, bad calibration file."""
