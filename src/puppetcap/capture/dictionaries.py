"""Marker dictionaries by their OpenCV names (``4x4_50``, ``6x6_250``, ``apriltag_36h11``, ...).

A name is the suffix of an OpenCV ``cv2.aruco.DICT_*`` constant, case-insensitive:
``DICT_4X4_50`` is ``4x4_50``, ``DICT_APRILTAG_36h11`` is ``apriltag_36h11``.
"""

from __future__ import annotations

import functools

import cv2

from puppetcap.capture.errors import CaptureError


def dictionary_names() -> list[str]:
    """Every dictionary name OpenCV offers, lower case, e.g. ``["4x4_50", ...]``."""
    return sorted(
        name[len("DICT_") :].lower()
        for name in dir(cv2.aruco)
        if name.startswith("DICT_") and isinstance(getattr(cv2.aruco, name), int)
    )


def dictionary_constant(name: str) -> int:
    """Return the ``cv2.aruco.DICT_*`` constant for ``name``.

    Raises
    ------
    CaptureError
        If OpenCV has no dictionary of that name (the message lists the valid ones).
    """
    wanted = name.strip().lower().removeprefix("dict_")
    for attr in dir(cv2.aruco):
        if attr.startswith("DICT_") and attr[len("DICT_") :].lower() == wanted:
            value = getattr(cv2.aruco, attr)
            if isinstance(value, int):
                return value
    raise CaptureError(
        f"unknown marker dictionary {name!r}; expected one of {', '.join(dictionary_names())}",
        token=name,
    )


@functools.cache
def get_dictionary(name: str) -> cv2.aruco.Dictionary:
    """Return the OpenCV dictionary called ``name`` (cached; treat it as read-only)."""
    return cv2.aruco.getPredefinedDictionary(dictionary_constant(name))


def dictionary_size(name: str) -> int:
    """Return the number of markers in dictionary ``name``."""
    return int(get_dictionary(name).bytesList.shape[0])
