"""The rig stage's error classes."""

from __future__ import annotations

from puppetcap.errors import PuppetcapError


class RigError(PuppetcapError, ValueError):
    """A rig file or rig argument is invalid; the message names the field."""


class MotionMappingError(RigError):
    """A motion's skeleton cannot be mapped onto the rig."""
