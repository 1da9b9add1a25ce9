"""The pose stage's error classes."""

from __future__ import annotations

from puppetcap.errors import PuppetcapError


class PoseError(PuppetcapError, ValueError):
    """Bad input to the pose solver (unknown method, malformed marker poses)."""


class TrackError(PuppetcapError, ValueError):
    """A track file is malformed; the message names the field."""
