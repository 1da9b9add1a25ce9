"""Camera frames as the browser sends them: JPEG bytes, checked before they are decoded.

A frame is refused (with a one-line :class:`~puppetcap.studio.errors.StudioError`) when it
is empty, larger than :data:`MAX_FRAME_BYTES`, not a baseline or progressive JPEG (SOI
marker and a frame header), or larger than :data:`MAX_SIDE_PX` on a side. The size comes
from the JPEG's frame header (:func:`jpeg_size`), so an 8000x8000 frame is refused without
decoding 192 MB of pixels. Decoding is OpenCV's (``cv2.imdecode``), to BGR ``uint8``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from puppetcap.studio.errors import StudioError

#: Largest frame accepted, bytes (a 640x480 webcam JPEG is 20-80 kB).
MAX_FRAME_BYTES = 8 * 1024 * 1024
#: Largest image side accepted, pixels.
MAX_SIDE_PX = 4096

#: JPEG start-of-frame markers (SOF0-SOF15 without DHT, JPG and DAC).
_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


def jpeg_size(data: bytes) -> tuple[int, int]:
    """Width and height (pixels) from a JPEG's frame header, without decoding it.

    Parameters
    ----------
    data : bytes

    Returns
    -------
    (int, int)
        Width, height.

    Raises
    ------
    StudioError
        If ``data`` does not start with a JPEG SOI marker or holds no frame header.
    """
    if len(data) < 4 or data[0] != 0xFF or data[1] != 0xD8:
        head = data[:4].hex(" ") if data else "nothing"
        raise StudioError(f"frame: expected JPEG bytes (FF D8 ...), got {head}", token="frame")
    i, n = 2, len(data)
    while i + 4 <= n:
        if data[i] != 0xFF:
            raise StudioError(
                f"frame: JPEG marker expected at byte {i}, got {data[i]:#04x}", token="frame"
            )
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            i += 2
            continue
        length = (data[i + 2] << 8) | data[i + 3]
        if length < 2:
            break
        if marker in _SOF:
            if i + 9 > n:
                break
            height = (data[i + 5] << 8) | data[i + 6]
            width = (data[i + 7] << 8) | data[i + 8]
            return width, height
        if marker in (0xDA, 0xD9):  # scan data or end before any frame header
            break
        i += 2 + length
    raise StudioError("frame: JPEG without a frame header (truncated?)", token="frame")


def decode_frame(data: bytes) -> NDArray[Any]:
    """Check a JPEG frame and decode it to BGR.

    Parameters
    ----------
    data : bytes

    Returns
    -------
    ndarray, shape (height, width, 3), uint8

    Raises
    ------
    StudioError
        Empty, over :data:`MAX_FRAME_BYTES`, not JPEG, over :data:`MAX_SIDE_PX` a side, or
        not decodable.
    """
    import cv2

    if not data:
        raise StudioError("frame: empty (0 bytes); expected a JPEG image", token="frame")
    if len(data) > MAX_FRAME_BYTES:
        raise StudioError(
            f"frame: {len(data)} bytes is over the limit of {MAX_FRAME_BYTES} bytes",
            token="frame",
        )
    width, height = jpeg_size(data)
    if not (0 < width <= MAX_SIDE_PX and 0 < height <= MAX_SIDE_PX):
        raise StudioError(
            f"frame: {width}x{height} pixels; at most {MAX_SIDE_PX} a side and not 0",
            token="frame",
        )
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if image is None or image.shape[:2] != (height, width):
        raise StudioError(f"frame: a {width}x{height} JPEG that does not decode", token="frame")
    return image
