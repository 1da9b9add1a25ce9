"""The capture stage's error classes."""

from __future__ import annotations

from puppetcap.errors import PuppetcapError


class CaptureError(PuppetcapError, ValueError):
    """Bad capture input: unknown dictionary, unreadable image or video, bad calibration file."""


class CalibrationRefusedError(CaptureError):
    """The views do not give a trustworthy calibration; the message says why."""
