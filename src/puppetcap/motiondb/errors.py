"""The motiondb stage's error classes."""

from __future__ import annotations

from puppetcap.errors import PuppetcapError


class MotionDbError(PuppetcapError):
    """A motion database that is missing, damaged, or used inconsistently."""


class EmptyDatabaseError(MotionDbError):
    """A build or add that would store no motion (every source failed)."""


class LabelError(PuppetcapError, ValueError):
    """A labels CSV that cannot be read."""


class ShardError(MotionDbError):
    """A sharded database whose manifest or one of whose shards is missing or damaged."""
