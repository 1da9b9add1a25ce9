"""The render stage's error classes."""

from __future__ import annotations

from puppetcap.errors import PuppetcapError


class RenderError(PuppetcapError, ValueError):
    """A preview that cannot be made from the given input or options."""
