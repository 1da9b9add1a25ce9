"""The motiondb stage's error classes."""

from __future__ import annotations

from puppetcap.errors import PuppetcapError


class MotionDbError(PuppetcapError):
    """A motion database that is missing, damaged, or used inconsistently."""


class LabelError(PuppetcapError, ValueError):
    """A labels CSV that cannot be read."""
