"""Native libraries' own console output, kept off the user's stderr.

The command line promises one line on stderr for bad input; OpenCV, FFmpeg and libpng
print their own warnings there (``[ WARN:0] can't open camera``, ``moov atom not found``,
``libpng error: ...``). :func:`quiet_native_logging` lowers OpenCV's and FFmpeg's log
levels before ``cv2`` is imported (the command line calls it first); libpng writes to
the C ``stderr`` directly, so decoders run inside :func:`native_stderr_silenced`.
The errors themselves still reach the user, as puppetcap's one-line messages.
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
from collections.abc import Iterator


def quiet_native_logging() -> None:
    """Set OpenCV's and FFmpeg's log levels (unless the environment already sets them)."""
    os.environ.setdefault("OPENCV_LOG_LEVEL", "FATAL")
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")


@contextlib.contextmanager
def native_stderr_silenced() -> Iterator[None]:
    """Send file descriptor 2 to ``/dev/null`` for the block (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):
        yield
        return
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
