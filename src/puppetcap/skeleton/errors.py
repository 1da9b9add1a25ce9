"""The skeleton stage's error class."""

from __future__ import annotations

from puppetcap.errors import PuppetcapError


class SkeletonError(PuppetcapError, ValueError):
    """An invalid skeleton, motion or rotation argument (shapes, order, names, rates).

    A :class:`ValueError` too, so callers that validated with ``ValueError`` keep working.
    """
