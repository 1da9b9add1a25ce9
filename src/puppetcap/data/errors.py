"""Errors of the data stage (getting and indexing datasets)."""

from __future__ import annotations

from puppetcap.errors import PuppetcapError


class DataError(PuppetcapError):
    """A dataset could not be fetched or found: bad trial id, HTTP error, no connection."""


class HttpStatusError(DataError):
    """The server answered a download with an HTTP error status (e.g. 404).

    Attributes
    ----------
    status : int
        The HTTP status code.
    """

    def __init__(self, message: str, *, status: int, token: str | None = None) -> None:
        self.status = status
        super().__init__(message, token=token)


class CmuIndexError(DataError, ValueError):
    """A malformed CMU trial index file."""
