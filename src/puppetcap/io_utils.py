"""Safe file output: write to a temporary name beside the target, then rename.

A crash, an interrupt (SIGINT) or a termination (SIGTERM) never leaves a half-written file
under the final name, nor the temporary file beside it: :func:`install_termination_handler`
(installed by the command line, and by every helper here when nothing else handles
SIGTERM) turns SIGTERM into :class:`Terminated`, a :class:`KeyboardInterrupt`, so the same
clean-up runs for both signals.

- :func:`atomic_write` / :func:`atomic_write_text` / :func:`atomic_write_bytes`: a file
  object or data;
- :func:`atomic_path`: a temporary path for writers that take a file name (OpenCV,
  imageio, matplotlib), keeping the suffix;
- :func:`atomic_dir`: a whole folder (PNG frames), which replaces the folder's entire
  contents when it holds only files such a writer makes, and is refused otherwise;
- :func:`check_output_suffix`: refuse an output name whose extension no writer handles.

Errors (:class:`OutputError`) name the final path the user asked for, never the
temporary one.
"""

from __future__ import annotations

import contextlib
import fnmatch
import os
import shutil
import signal
import sys
import tempfile
import threading
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import IO

from puppetcap.errors import PuppetcapError


class OutputError(PuppetcapError):
    """An output that cannot be written where the user asked (the message names it)."""


class Terminated(KeyboardInterrupt):
    """Raised in the main thread on SIGTERM (see :func:`install_termination_handler`)."""


#: Interrupts (SIGINT, SIGTERM) that Python could not raise where they struck: in a
#: finaliser or a generator being closed, whose exceptions it only reports as "Exception
#: ignored" and goes on. :func:`swallowed_interrupt` tells the command line about them.
_swallowed: list[KeyboardInterrupt] = []
_default_unraisablehook = sys.unraisablehook


def _unraisable(unraisable: sys.UnraisableHookArgs) -> None:
    if isinstance(unraisable.exc_value, KeyboardInterrupt):
        _swallowed.append(unraisable.exc_value)
        return
    _default_unraisablehook(unraisable)


def swallowed_interrupt() -> KeyboardInterrupt | None:
    """Return the first interrupt that struck in a finaliser and could not stop the run."""
    return _swallowed[0] if _swallowed else None


def _raise_terminated(signum: int, frame: object) -> None:
    # a second SIGTERM during the clean-up must not cut it short
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    raise Terminated()


def install_termination_handler() -> None:
    """Make SIGTERM raise :class:`Terminated` in the main thread, if nothing handles it yet.

    An interrupt that strikes inside a finaliser (where Python prints a traceback and goes
    on) is recorded instead of printed: see :func:`swallowed_interrupt`.
    """
    if threading.current_thread() is not threading.main_thread():
        return
    sys.unraisablehook = _unraisable
    with contextlib.suppress(ValueError, OSError):
        if signal.getsignal(signal.SIGTERM) in (signal.SIG_DFL, None):
            signal.signal(signal.SIGTERM, _raise_terminated)


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask


def _default_mode() -> int:
    """File mode a plain ``open(..., "w")`` would give: 0o666 less the process umask."""
    return 0o666 & ~_umask()


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc) or type(exc).__name__


def check_output_suffix(path: str | Path, suffixes: Iterable[str], what: str = "output") -> Path:
    """Return ``path`` if its extension (case-insensitive) is one of ``suffixes``.

    Raises
    ------
    OutputError
        ``"out.txt: expected an output ending in .png, found '.txt'"``.
    """
    p = Path(path)
    allowed = tuple(s.lower() for s in suffixes)
    if p.suffix.lower() not in allowed:
        raise OutputError(
            f"expected {what} ending in {', '.join(allowed)}, found {p.suffix or '(none)'!r}",
            path=p,
            token=p.suffix,
        )
    return p


def prepare_output(path: str | Path) -> Path:
    """Check ``path`` as a file to write: not a folder, its folder made if missing.

    Raises
    ------
    OutputError
        Naming ``path``.
    """
    target = Path(path)
    try:
        return _checked_output(target)
    except OSError as exc:  # a name too long, a loop of links...
        raise OutputError(f"cannot write: {_reason(exc)}", path=target) from None


def _checked_output(target: Path) -> Path:
    if target.name in ("", ".", ".."):
        raise OutputError("expected a file name to write, found a folder", path=target)
    if target.is_dir():
        raise OutputError("is a folder; expected a file name to write", path=target)
    parent = target.parent
    if parent.exists() and not parent.is_dir():
        raise OutputError(f"cannot write: {parent} is not a folder", path=target)
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot write: {_reason(exc)} ({parent})", path=target) from None
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"cannot write: permission denied in {parent}", path=target)
    return target


def _own_error(exc: BaseException, temporaries: Iterable[Path]) -> bool:
    """Tell whether ``exc`` is an OSError about writing the temporary output (or nothing)."""
    if not isinstance(exc, OSError) or isinstance(exc, PuppetcapError):
        return False
    if exc.filename is None:
        return True
    name = str(exc.filename)
    return any(name == str(t) or name.startswith(str(t) + os.sep) for t in temporaries)


@contextlib.contextmanager
def _output_errors(target: Path, *temporaries: Path) -> Iterator[None]:
    """Re-raise OSErrors about the temporary output as :class:`OutputError` on ``target``.

    Without ``temporaries`` (making the temporary itself) every OSError is the output's.
    """
    try:
        yield
    except OSError as exc:
        if not temporaries or _own_error(exc, temporaries):
            raise OutputError(f"cannot write: {_reason(exc)}", path=target) from None
        raise


_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def hold_signals() -> bool:
    """Hold SIGINT and SIGTERM back (main thread); return True if they were held."""
    if threading.current_thread() is not threading.main_thread():
        return False
    signal.pthread_sigmask(signal.SIG_BLOCK, _SIGNALS)
    return True


def release_signals(blocked: bool) -> None:
    """Deliver any signal held back by :func:`hold_signals`."""
    if blocked:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, _SIGNALS)


@contextlib.contextmanager
def atomic_write(path: str | Path, mode: str = "w", encoding: str | None = "utf-8") -> Iterator[IO]:
    """Open a temporary file beside ``path``; on success it replaces ``path``.

    Parameters
    ----------
    path : str or Path
        The final file name. Its directory is created if needed.
    mode : {"w", "wb"}
    encoding : str, optional
        Text encoding (ignored for binary mode).

    Yields
    ------
    file object
        Write to it; it is renamed to ``path`` when the block exits without an exception
        and deleted otherwise (also on SIGINT and SIGTERM: the signals are held back while
        the temporary is created, so no moment leaves it unowned).

    Raises
    ------
    OutputError
        If the file cannot be written (naming ``path``).
    """
    install_termination_handler()
    target = prepare_output(path)
    tmp: Path | None = None
    blocked = hold_signals()
    try:
        with _output_errors(target):
            fd, tmp_name = tempfile.mkstemp(
                prefix=f".{target.name}.", suffix=".tmp", dir=target.parent
            )
        tmp = Path(tmp_name)
        release_signals(blocked)
        blocked = False
        with _output_errors(target, tmp):
            os.chmod(tmp, _default_mode())
            if "b" in mode:
                handle: IO = os.fdopen(fd, mode)
            else:
                handle = os.fdopen(fd, mode, encoding=encoding, newline="")
            with handle:
                yield handle
                handle.flush()
                os.fsync(handle.fileno())
            os.replace(tmp, target)
    except BaseException:
        if tmp is not None:
            tmp.unlink(missing_ok=True)
        raise
    finally:
        release_signals(blocked)


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_write(path, "wb", encoding=None) as handle:
        handle.write(data)


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    with atomic_write(path, "w") as handle:
        handle.write(text)


@contextlib.contextmanager
def atomic_path(
    path: str | Path, suffixes: Iterable[str] | None = None, *, what: str = "output"
) -> Iterator[Path]:
    """Give a temporary path beside ``path`` for writers that take a name (OpenCV, imageio).

    The temporary name keeps ``path``'s suffix so format detection works. It is renamed to
    ``path`` when the block exits without an exception and deleted otherwise (also on
    SIGINT and SIGTERM).

    Parameters
    ----------
    path : str or Path
    suffixes : iterable of str, optional
        Extensions the writer handles; any other is refused before anything is written.
    what : str
        What the output is, for messages.

    Raises
    ------
    OutputError
        For a refused extension, or when the writer leaves nothing (an empty or missing
        file) or the file cannot be written; naming ``path``.
    """
    install_termination_handler()
    if suffixes is not None:
        check_output_suffix(path, suffixes, what)
    target = prepare_output(path)
    tmp: Path | None = None
    blocked = hold_signals()
    try:
        with _output_errors(target):
            fd, tmp_name = tempfile.mkstemp(
                prefix=f".{target.stem}.", suffix=target.suffix, dir=target.parent
            )
            tmp = Path(tmp_name)
            os.close(fd)
        release_signals(blocked)
        blocked = False
        with _output_errors(target, tmp):
            os.chmod(tmp, _default_mode())
            yield tmp
            if not tmp.is_file() or tmp.stat().st_size == 0:
                raise OutputError(
                    f"nothing was written (no writer for {target.suffix or 'this name'}?)",
                    path=target,
                )
            os.replace(tmp, target)
    except BaseException:
        if tmp is not None:
            tmp.unlink(missing_ok=True)
        raise
    finally:
        release_signals(blocked)


def _folder_is_replaceable(folder: Path, owned: tuple[str, ...]) -> str | None:
    """Return None if every entry of ``folder`` matches ``owned``, else the first that does not."""
    for entry in sorted(folder.iterdir()):
        if entry.is_dir() or not any(fnmatch.fnmatch(entry.name, p) for p in owned):
            return entry.name
    return None


def check_output_folder(path: str | Path, owned: Iterable[str]) -> Path:
    """Check ``path`` as a folder :func:`atomic_dir` may write (see there).

    Raises
    ------
    OutputError
    """
    target = Path(path)
    patterns = tuple(owned)
    if target.exists() and not target.is_dir():
        raise OutputError("exists and is not a folder; expected a folder to write", path=target)
    if target.is_dir():
        stranger = _folder_is_replaceable(target, patterns)
        if stranger is not None:
            raise OutputError(
                f"folder holds {stranger!r}, not only {', '.join(patterns)}; "
                "not replacing it (give a new or empty folder)",
                path=target,
            )
    parent = target.resolve().parent
    if parent.exists() and not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"cannot write: permission denied in {parent}", path=target)
    return target


@contextlib.contextmanager
def atomic_dir(path: str | Path, owned: Iterable[str]) -> Iterator[Path]:
    """Give a temporary folder beside ``path``; on success it replaces ``path`` as a whole.

    Parameters
    ----------
    path : str or Path
        The final folder. If it exists it must hold only files matching ``owned`` (what
        this writer makes, e.g. ``frame_*.png``): its whole contents are replaced, so no
        stale file of an earlier run stays. Anything else there and it is refused, before
        anything is written.
    owned : iterable of str
        Glob patterns of the files the writer makes.

    Yields
    ------
    Path
        The temporary folder to fill; removed with its contents on any exception or signal
        (the signals are held back while it is made and while the folders are swapped).

    Raises
    ------
    OutputError
        Naming ``path``.
    """
    install_termination_handler()
    patterns = tuple(owned)
    target = check_output_folder(path, patterns)
    parent = target.resolve().parent
    tmp: Path | None = None
    old: Path | None = None
    blocked = hold_signals()
    try:
        with _output_errors(target):
            parent.mkdir(parents=True, exist_ok=True)
            tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=parent))
        release_signals(blocked)
        blocked = False
        with _output_errors(target, tmp):
            os.chmod(tmp, 0o777 & ~_umask())
            yield tmp
            blocked = hold_signals()
            if target.is_dir():
                # re-checked: the folder may have changed while the new one was written
                check_output_folder(target, patterns)
                old = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".old", dir=parent))
                os.replace(target, old / "previous")
            os.replace(tmp, target)
    except BaseException:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
        if old is not None and (old / "previous").exists() and not target.exists():
            os.replace(old / "previous", target)
        raise
    finally:
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        release_signals(blocked)
