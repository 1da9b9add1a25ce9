"""Frame sequences on disk: MP4 (ffmpeg), Y4M (4:2:0) and directories of PNG files.

Frames are 8-bit BGR arrays of shape (height, width, 3), OpenCV's layout. Writers go to a
temporary name and are renamed on success (:mod:`puppetcap.io_utils`).
"""

from __future__ import annotations

import contextlib
import re
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import cv2
import imageio.v2 as imageio
import numpy as np
from numpy.typing import NDArray

from puppetcap.errors import PuppetcapError
from puppetcap.io_utils import (
    OutputError,
    atomic_dir,
    atomic_path,
    atomic_write,
    check_output_folder,
    prepare_output,
)
from puppetcap.native import native_stderr_silenced
from puppetcap.options import check_allocation

#: Video file suffixes :class:`FrameWriter` writes; any other name is a folder of PNGs.
VIDEO_SUFFIXES = (".mp4", ".y4m")
#: Largest frame side read from a Y4M header (pixels).
MAX_SIDE = 16384
#: The files a PNG frame folder holds (a folder holding anything else is not replaced).
FRAME_PATTERN = "frame_*.png"

Frame = NDArray[Any]


class VideoError(PuppetcapError, ValueError):
    """An unreadable or unsupported video file or frame directory."""


def _y4m_header(width: int, height: int, fps: float) -> bytes:
    num, den = (round(fps * 1000), 1000) if fps != int(fps) else (int(fps), 1)
    return f"YUV4MPEG2 W{width} H{height} F{num}:{den} Ip A1:1 C420jpeg\n".encode("ascii")


def _y4m_frame(frame: Frame) -> bytes:
    height, width = frame.shape[:2]
    if width % 2 or height % 2:
        raise VideoError(f"Y4M 4:2:0 needs even width and height, got {width}x{height}")
    yuv = cv2.cvtColor(frame, cv2.COLOR_BGR2YUV_I420)
    return b"FRAME\n" + yuv.tobytes()


def check_frame_output(path: str | Path) -> Path:
    """Check ``path`` as a :class:`FrameWriter` output, before any frame is made.

    Raises
    ------
    OutputError
        For a file name with another suffix than ``.mp4``/``.y4m`` (``out.avi``: no writer
        here), a folder named like a video, or a folder holding other files than frames.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix in VIDEO_SUFFIXES:
        return prepare_output(p)
    if suffix and not p.is_dir():
        raise OutputError(
            f"expected a video ending in {', '.join(VIDEO_SUFFIXES)} or a folder for PNG "
            f"frames (a name without an extension), found {p.suffix!r}",
            path=p,
            token=p.suffix,
        )
    return check_output_folder(p, (FRAME_PATTERN,))


class FrameWriter:
    """Write frames to ``.mp4``, ``.y4m`` or a directory of ``frame_NNNNN.png``.

    Use as a context manager; the output appears under its final name on a clean exit.
    A frame folder is written beside its final name and replaces it as a whole (an
    earlier run's frames never stay); see :func:`puppetcap.io_utils.atomic_dir`.

    Parameters
    ----------
    path : Path
        A file ending in ``.mp4`` or ``.y4m``, otherwise a directory for PNG files
        (checked by :func:`check_frame_output`).
    fps : float
    """

    def __init__(self, path: str | Path, fps: float) -> None:
        self.path = Path(path)
        self.fps = float(fps)
        self.count = 0
        self._stack = contextlib.ExitStack()
        self._mp4: Any = None
        self._y4m: IO | None = None
        self._folder: Path | None = None
        self.kind = {".mp4": "mp4", ".y4m": "y4m"}.get(self.path.suffix.lower(), "png")

    def __enter__(self) -> FrameWriter:
        """Open the output (checked first; a folder of PNG files is written beside it)."""
        check_frame_output(self.path)
        if self.kind == "png":
            self._folder = self._stack.enter_context(atomic_dir(self.path, (FRAME_PATTERN,)))
        return self

    def write(self, frame: Frame) -> None:
        """Append one BGR frame, shape (height, width, 3), uint8."""
        if self.kind == "png":
            if self._folder is None:
                raise VideoError("FrameWriter.write called outside its with-block")
            if not cv2.imwrite(str(self._folder / f"frame_{self.count:05d}.png"), frame):
                raise OutputError("cannot write a PNG frame", path=self.path)
        elif self.kind == "y4m":
            if self._y4m is None:
                self._y4m = self._stack.enter_context(atomic_write(self.path, "wb", None))
                self._y4m.write(_y4m_header(frame.shape[1], frame.shape[0], self.fps))
            self._y4m.write(_y4m_frame(frame))
        else:
            if self._mp4 is None:
                tmp = self._stack.enter_context(atomic_path(self.path))
                self._mp4 = imageio.get_writer(
                    str(tmp),
                    fps=self.fps,
                    codec="libx264",
                    quality=9,
                    macro_block_size=1,
                    ffmpeg_log_level="error",
                )
            self._mp4.append_data(frame[..., ::-1])
        self.count += 1

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        """Close the output: renamed into place on success, removed on an exception."""
        try:
            if self._mp4 is not None:
                self._mp4.close()
        except BaseException as close_exc:
            self._stack.__exit__(type(close_exc), close_exc, close_exc.__traceback__)
            raise
        if exc_type is None and self.count == 0:
            empty = VideoError("no frames to write", path=self.path)
            self._stack.__exit__(VideoError, empty, None)
            raise empty
        self._stack.__exit__(exc_type, exc, tb)  # type: ignore[arg-type]


def _read_y4m(path: Path) -> Iterator[Frame]:
    with path.open("rb") as handle:
        header = handle.readline().decode("ascii", "replace").split()
        if not header or header[0] != "YUV4MPEG2":
            raise VideoError(
                "not a YUV4MPEG2 file (first line must start with YUV4MPEG2)", path=path, line=1
            )
        fields = {item[0]: item[1:] for item in header[1:]}
        try:
            width, height = int(fields["W"]), int(fields["H"])
        except (KeyError, ValueError):
            raise VideoError("header needs W<width> and H<height>", path=path, line=1) from None
        if not (0 < width <= MAX_SIDE and 0 < height <= MAX_SIDE) or width % 2 or height % 2:
            raise VideoError(
                f"frame size {width}x{height}: expected even sides from 2 to {MAX_SIDE} pixels",
                path=path,
                line=1,
                token="W",
            )
        check_allocation(width * height * 6, f"{path}: Y4M frames of {width}x{height}")
        colour = fields.get("C", "420jpeg")
        if not colour.startswith("420"):
            raise VideoError(
                f"only 4:2:0 Y4M is supported, got C{colour}", path=path, line=1, token="C"
            )
        size = width * height * 3 // 2
        while True:
            marker = handle.readline()
            if not marker:
                return
            if not marker.startswith(b"FRAME"):
                raise VideoError("expected a FRAME header", path=path)
            data = handle.read(size)
            if len(data) < size:
                raise VideoError("truncated frame at the end of the file", path=path)
            yuv = np.frombuffer(data, np.uint8).reshape(height * 3 // 2, width)
            yield cv2.cvtColor(yuv, cv2.COLOR_YUV2BGR_I420)


def y4m_fps(path: str | Path) -> float:
    """Return the frame rate in a Y4M header."""
    with Path(path).open("rb") as handle:
        header = handle.readline().decode("ascii", "replace").split()
    for item in header[1:]:
        match = re.fullmatch(r"F(\d+):(\d+)", item)
        if match and int(match.group(2)):
            return int(match.group(1)) / int(match.group(2))
    return 30.0


def read_frames(path: str | Path) -> Iterator[Frame]:
    """BGR frames of a video file (anything OpenCV/ffmpeg reads, or Y4M) or PNG directory.

    Raises
    ------
    VideoError
        If nothing can be read from ``path``.
    FileNotFoundError
        If it does not exist.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(2, "No such file or directory", str(path))
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix.lower() in (".png", ".jpg", ".jpeg"))
        if not files:
            raise VideoError("directory holds no .png or .jpg frames", path=path)
        for file in files:
            with native_stderr_silenced():
                image = cv2.imread(str(file), cv2.IMREAD_COLOR)
            if image is None:
                raise VideoError("cannot be read as an image", path=file)
            yield image
        return
    if path.suffix.lower() == ".y4m":
        yield from _read_y4m(path)
        return
    with native_stderr_silenced():
        capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        raise VideoError("cannot be opened as a video", path=path)
    count = 0
    try:
        while True:
            ok, frame = capture.read()
            if not ok:
                break
            count += 1
            yield frame
    finally:
        capture.release()
    if count == 0:
        raise VideoError("no frames could be decoded", path=path)


def video_fps(path: str | Path, default: float = 30.0) -> float:
    """Frame rate of a video file (``default`` for frame directories or when unknown)."""
    path = Path(path)
    if path.is_dir():
        return default
    if path.suffix.lower() == ".y4m":
        return y4m_fps(path)
    capture = cv2.VideoCapture(str(path))
    fps = capture.get(cv2.CAP_PROP_FPS) if capture.isOpened() else 0.0
    capture.release()
    return float(fps) if fps and fps > 0 else default
