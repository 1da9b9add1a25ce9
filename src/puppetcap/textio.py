"""One reader for text inputs: UTF-8 files, JSON and YAML, every problem as one line.

:func:`read_text` reads a whole UTF-8 file (a leading byte-order mark is dropped); a file
that is missing, a folder, unreadable, too large, not UTF-8 or binary (NUL bytes) raises
:class:`TextInputError` naming the file, where (line and byte offset for a bad encoding)
and what was expected. :func:`read_json` and :func:`read_yaml` add the parse: malformed
content is reported with its line. Formats with their own parsers (BVH, ASF/AMC) decode
with :func:`decode_text` for the same messages.

This module sits at the bottom of the layering (it imports only :mod:`puppetcap.errors`
and :mod:`puppetcap.options`).
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from puppetcap.errors import PuppetcapError
from puppetcap.options import check_allocation

#: Text inputs larger than this are refused (bytes); motion files are read by their own
#: streaming parsers, this bounds track files, rigs, calibrations, maps and label files.
MAX_TEXT_BYTES = 512 * 1024**2


class TextInputError(PuppetcapError, ValueError):
    """A text input that cannot be read: missing, a folder, wrong encoding, malformed."""


class MissingInputError(TextInputError, FileNotFoundError):
    """An input file that does not exist (a :class:`FileNotFoundError` too)."""


class FolderInputError(TextInputError, IsADirectoryError):
    """A folder where an input file is expected (an :class:`IsADirectoryError` too)."""


@contextlib.contextmanager
def stage_errors(error_class: type[PuppetcapError]) -> Iterator[None]:
    """Re-raise a wrong encoding or malformed content as the stage's own error class.

    A missing file or a folder stays :class:`MissingInputError` / :class:`FolderInputError`
    (also a ``FileNotFoundError`` / ``IsADirectoryError``); the message is unchanged.
    """
    try:
        yield
    except (MissingInputError, FolderInputError):
        raise
    except TextInputError as exc:
        raise error_class(exc.message, path=exc.path, line=exc.line, token=exc.token) from None


def input_error(path: str | Path, exc: OSError, what: str) -> TextInputError:
    """Make one line of an ``OSError`` met opening ``path`` as ``what``."""
    if isinstance(exc, IsADirectoryError) or Path(path).is_dir():
        return FolderInputError(f"is a folder; expected {what}", path=path)
    if isinstance(exc, FileNotFoundError):
        return MissingInputError(f"no such file (expected {what})", path=path)
    if isinstance(exc, NotADirectoryError):
        return TextInputError(f"a part of the path is not a folder (expected {what})", path=path)
    if isinstance(exc, PermissionError):
        return TextInputError(f"permission denied (expected {what})", path=path)
    reason = exc.strerror or errno.errorcode.get(exc.errno or 0, type(exc).__name__)
    return TextInputError(f"cannot be read ({reason}); expected {what}", path=path)


def check_input_file(path: str | Path, what: str) -> Path:
    """Return ``path`` as a Path, if it names a readable regular file.

    Raises
    ------
    TextInputError
        If it is missing, a folder or not a regular file.
    """
    p = Path(path)
    try:
        st = p.stat()
    except OSError as exc:
        raise input_error(p, exc, what) from None
    if p.is_dir():
        raise FolderInputError(f"is a folder; expected {what}", path=p)
    import stat

    if not stat.S_ISREG(st.st_mode):
        raise TextInputError(f"is not a regular file; expected {what}", path=p)
    return p


def read_bytes(path: str | Path, what: str, max_bytes: int = MAX_TEXT_BYTES) -> bytes:
    """Read the bytes of a regular file, at most ``max_bytes`` (see :func:`read_text`)."""
    p = check_input_file(path, what)
    size = p.stat().st_size
    if size > max_bytes:
        raise TextInputError(
            f"is {size / 1e6:.0f} MB; expected {what} of at most {max_bytes / 1e6:.0f} MB",
            path=p,
        )
    check_allocation(size * 4, f"reading {p}")
    try:
        with open(p, "rb") as handle:
            return handle.read(max_bytes + 1)
    except OSError as exc:
        raise input_error(p, exc, what) from None


def decode_text(data: bytes, path: str | Path, what: str) -> str:
    """Decode UTF-8 ``data`` (byte-order mark dropped); one line naming the first bad byte.

    Raises
    ------
    TextInputError
        ``"FILE:LINE: not UTF-8 text (byte 0xff at offset 120); expected a track file"``,
        or for NUL bytes, ``"...: binary data (NUL byte at offset 3); expected ..."``.
    """
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        bad = data[exc.start : exc.start + 1].hex()
        raise TextInputError(
            f"not UTF-8 text (byte 0x{bad} at offset {exc.start}); expected {what}",
            path=path,
            line=line,
        ) from None
    nul = text.find("\x00")
    if nul >= 0:
        line = text.count("\n", 0, nul) + 1
        raise TextInputError(
            f"binary data (NUL byte at offset {nul}); expected {what}", path=path, line=line
        )
    return text


def read_text(path: str | Path, what: str = "a UTF-8 text file") -> str:
    """Read a whole UTF-8 text file (see the module docstring).

    Parameters
    ----------
    path : str or Path
    what : str
        What the file should be, for messages (``"a track file (JSON)"``).

    Raises
    ------
    TextInputError
    """
    return decode_text(read_bytes(path, what), path, what)


def parse_json(text: str, path: str | Path, what: str) -> Any:
    """Parse the JSON ``text`` of ``path``; malformed content is one line with its line."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise TextInputError(
            f"not valid JSON ({exc.msg}, column {exc.colno}); expected {what}",
            path=path,
            line=exc.lineno,
        ) from None
    except RecursionError:
        raise TextInputError(f"JSON nested too deeply; expected {what}", path=path) from None


def read_json(path: str | Path, what: str = "a JSON file") -> Any:
    """Read a JSON file's content (see :func:`read_text` and :func:`parse_json`)."""
    return parse_json(read_text(path, what), path, what)


def parse_yaml(text: str, path: str | Path, what: str) -> Any:
    """Parse the YAML ``text`` of ``path`` (safe loader); malformed content is one line."""
    import yaml

    try:
        return yaml.safe_load(text)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark
        line = mark.line + 1 if mark is not None else None
        problem = exc.problem or exc.context or "malformed"
        raise TextInputError(
            f"not valid YAML ({problem}); expected {what}", path=path, line=line
        ) from None
    except yaml.YAMLError as exc:
        raise TextInputError(f"not valid YAML ({exc}); expected {what}", path=path) from None
    except RecursionError:
        raise TextInputError(f"YAML nested too deeply; expected {what}", path=path) from None


def read_yaml(path: str | Path, what: str = "a YAML file") -> Any:
    """Read a YAML file's content (see :func:`read_text` and :func:`parse_yaml`)."""
    return parse_yaml(read_text(path, what), path, what)


def is_readable_file(path: str | Path) -> bool:
    """Tell whether ``path`` is a regular file this process may read."""
    p = Path(path)
    return p.is_file() and os.access(p, os.R_OK)
