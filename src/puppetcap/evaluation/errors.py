"""The evaluation stage's error class."""

from __future__ import annotations

from puppetcap.errors import PuppetcapError


class EvaluationError(PuppetcapError, ValueError):
    """A bad evaluation request: an option, a class list, a setting."""
