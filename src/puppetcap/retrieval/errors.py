"""The retrieval stage's error class."""

from __future__ import annotations

from puppetcap.errors import PuppetcapError


class RetrievalError(PuppetcapError):
    """A query or search request that cannot be served."""


class ShardedSearchError(RetrievalError):
    """A sharded search that could not complete: a shard missing, corrupt, lost or late."""
