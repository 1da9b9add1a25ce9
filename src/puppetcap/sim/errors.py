"""The virtual studio's error class."""

from __future__ import annotations

from puppetcap.errors import PuppetcapError


class SimError(PuppetcapError, ValueError):
    """Bad virtual-studio input: a ``simulate`` option, studio settings or a ground-truth file."""
