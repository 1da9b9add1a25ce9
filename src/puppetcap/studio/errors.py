"""The studio's error class."""

from __future__ import annotations

from puppetcap.errors import PuppetcapError


class StudioError(PuppetcapError, ValueError):
    """Bad input to the studio: a frame, a take, a name or an option; the message says which."""
