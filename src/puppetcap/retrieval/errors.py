"""The retrieval stage's error class."""

from __future__ import annotations

from puppetcap.errors import PuppetcapError


class RetrievalError(PuppetcapError):
    """A query or search request that cannot be served."""
