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
from puppetcap.io_utils import atomic_path, atomic_write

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


class FrameWriter:
    """Write frames to ``.mp4``, ``.y4m`` or a directory of ``frame_NNNNN.png``.

    Use as a context manager; the output appears under its final name on a clean exit.

    Parameters
    ----------
    path : Path
        A file ending in ``.mp4`` or ``.y4m``, otherwise a directory for PNG files.
    fps : float
    """

    def __init__(self, path: str | Path, fps: float) -> None:
        self.path = Path(path)
        self.fps = float(fps)
        self.count = 0
        self._stack = contextlib.ExitStack()
        self._mp4: Any = None
        self._y4m: IO | None = None
        self.kind = {".mp4": "mp4", ".y4m": "y4m"}.get(self.path.suffix.lower(), "png")

    def __enter__(self) -> FrameWriter:
        """Open the output (a directory of PNG files is created)."""
        if self.kind == "png":
            self.path.mkdir(parents=True, exist_ok=True)
        return self

    def write(self, frame: Frame) -> None:
        """Append one BGR frame, shape (height, width, 3), uint8."""
        if self.kind == "png":
            target = self.path / f"frame_{self.count:05d}.png"
            with atomic_path(target) as tmp:
                cv2.imwrite(str(tmp), frame)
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
        if self._mp4 is not None:
            self._mp4.close()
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
            image = cv2.imread(str(file), cv2.IMREAD_COLOR)
            if image is None:
                raise VideoError("cannot be read as an image", path=file)
            yield image
        return
    if path.suffix.lower() == ".y4m":
        yield from _read_y4m(path)
        return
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
