"""The retarget stage's error class."""

from __future__ import annotations

from puppetcap.errors import PuppetcapError


class RetargetError(PuppetcapError, ValueError):
    """Bad input to retargeting: unmappable bones, a bad mapping file, an unusable model."""
