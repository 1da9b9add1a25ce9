"""The studio's error class."""

from __future__ import annotations

from typing import Any

from puppetcap.errors import PuppetcapError


class StudioError(PuppetcapError, ValueError):
    """Bad input to the studio: a frame, a take, a name or an option; the message says which.

    ``http_status`` is the HTTP status a route answers it with (400 unless said otherwise,
    413 for a body over a limit).
    """

    def __init__(self, message: str, *, http_status: int = 400, **kwargs: Any) -> None:
        super().__init__(message, **kwargs)
        self.http_status = http_status
