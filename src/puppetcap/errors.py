"""Base class for errors caused by user input (files, options, data).

Every stage defines its own subclass (``BvhParseError``, ``RigError``, ...). The CLI prints
``str(error)`` as one line and exits with code 2; it never shows a traceback for them.
"""

from __future__ import annotations

from pathlib import Path


class PuppetcapError(Exception):
    """An error the user can fix: bad input file, bad option, missing data.

    Parameters
    ----------
    message : str
        What was expected and what was found.
    path : str or Path, optional
        The file the problem is in.
    line : int, optional
        1-based line number in ``path``.
    token : str, optional
        The offending token or field name.
    """

    def __init__(
        self,
        message: str,
        *,
        path: str | Path | None = None,
        line: int | None = None,
        token: str | None = None,
    ) -> None:
        self.message = message
        self.path = str(path) if path is not None else None
        self.line = line
        self.token = token
        super().__init__(self.__str__())

    def __str__(self) -> str:
        """Return ``FILE:LINE: message`` (the parts that are known)."""
        where = ""
        if self.path is not None:
            where = self.path
            if self.line is not None:
                where += f":{self.line}"
            where += ": "
        return f"{where}{self.message}"
