"""Marker detection by the AprilTag 3 library (``pupil-apriltags``), beside OpenCV's.

The library finds quads by segmenting the thresholded image into black/white boundary
clusters and fitting lines to whole edges (gradient-weighted), decodes them with its own
error correction, and refines each edge along its normal in the full-resolution image
(``refine_edges``). :class:`AprilTag3Detector` wraps it for the AprilTag dictionaries
(``apriltag_16h5``, ``apriltag_25h9``, ``apriltag_36h11``: the same codes and ids as
OpenCV's; the library binding has no 36h10), returns
:class:`~puppetcap.capture.detect.MarkerDetection` in puppetcap's conventions and can
refine the library's corners with puppetcap's edge fit
(:func:`~puppetcap.capture.detect.refine_corners_by_edges_batch`).

Conventions: the library numbers corners counter-clockwise from the tag's bottom-left and
puts pixel *corners* at integer coordinates; puppetcap (OpenCV) goes clockwise from the
top-left with pixel *centres* at integers (see :mod:`puppetcap.capture`). So corners are
reversed, rotated by two and shifted by -0.5 px (:func:`corners_from_library`).
"""

from __future__ import annotations

import functools
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from puppetcap.capture.detect import MarkerDetection, as_gray, refine_corners_by_edges_batch
from puppetcap.capture.errors import CaptureError

FloatArray = NDArray[np.float64]

#: puppetcap (OpenCV) dictionary name -> AprilTag 3 family name.
FAMILIES = {
    "apriltag_16h5": "tag16h5",
    "apriltag_25h9": "tag25h9",
    "apriltag_36h11": "tag36h11",
}


def library_family(dictionary_name: str) -> str:
    """Return the AprilTag 3 family of an OpenCV dictionary name.

    Raises
    ------
    CaptureError
        If the dictionary is not an AprilTag family.
    """
    wanted = dictionary_name.strip().lower().removeprefix("dict_")
    if wanted not in FAMILIES:
        raise CaptureError(
            f"the AprilTag 3 detector reads only {', '.join(FAMILIES)}, not {dictionary_name!r}",
            token=dictionary_name,
        )
    return FAMILIES[wanted]


def corners_from_library(corners: NDArray[Any]) -> FloatArray:
    """AprilTag 3 corners (4, 2) to puppetcap's order and pixel convention (4, 2)."""
    quad = np.asarray(corners, np.float64).reshape(4, 2)
    return np.roll(quad[::-1], 2, axis=0) - 0.5


@functools.cache
def library_detector(family: str, quad_decimate: float = 2.0) -> Any:
    """Return the library's detector for ``family`` (one per setting, kept for the process).

    Its other settings are the library's defaults (one thread, ``refine_edges``,
    ``decode_sharpening`` 0.25). ``pupil_apriltags.Detector`` frees its tag family before
    its detector, which then reads the freed family: deleting a detector corrupts the heap
    (pupil-labs/apriltags pull request 65). The one returned here frees them in the right
    order, and is cached, so it is not deleted before the process ends.

    Parameters
    ----------
    family : str
        Library family name, e.g. ``"tag36h11"``.
    quad_decimate : float
        2.0 is the library's default.
    """
    from pupil_apriltags import Detector

    class _Detector(Detector):
        def __del__(self) -> None:
            detector: Any = getattr(self, "tag_detector_ptr", None)
            if detector is None:
                return
            self.libc.apriltag_detector_destroy.restype = None
            self.libc.apriltag_detector_destroy(detector)
            self.tag_detector_ptr = None
            for name, pointer in self.tag_families.items():
                destroy = getattr(self.libc, f"{name}_destroy")
                destroy.restype = None
                destroy(pointer)

    return _Detector(families=family, nthreads=1, quad_decimate=quad_decimate)


class AprilTag3Detector:
    """Find AprilTag markers with the AprilTag 3 library.

    Parameters
    ----------
    dictionary_name : str
        An AprilTag dictionary (see :data:`FAMILIES`).
    refine : {"edges", "none"}
        ``"edges"`` refines the library's corners with puppetcap's edge fit
        (:func:`~puppetcap.capture.detect.refine_corners_by_edges_batch`); ``"none"``
        keeps the library's own.
    quad_decimate : float
        The library's quad-detection decimation (its default 2.0: faster, finds fewer
        small tags; 1.0 searches at full resolution).
    upsample : int
        Detect on the image enlarged this many times (cubic); corners are mapped back and
        (with ``refine="edges"``) refined at the original resolution.
    max_hamming : int
        Detections that needed more corrected bits than this are dropped.
    """

    def __init__(
        self,
        dictionary_name: str,
        *,
        refine: str = "edges",
        quad_decimate: float = 1.0,
        upsample: int = 1,
        max_hamming: int = 1,
    ) -> None:
        if refine not in ("edges", "none"):
            raise CaptureError(
                f"corner refinement must be edges or none, got {refine!r}", token=refine
            )
        if upsample < 1:
            raise CaptureError(f"upsample must be >= 1, got {upsample}", token=str(upsample))
        self.dictionary_name = dictionary_name
        self.family = library_family(dictionary_name)
        self.refine = refine
        self.quad_decimate = float(quad_decimate)
        self.upsample = int(upsample)
        self.max_hamming = int(max_hamming)

    def detect(
        self, image: NDArray[Any], *, offset: tuple[int, int] = (0, 0)
    ) -> list[MarkerDetection]:
        """Markers found in ``image`` (grey or BGR, uint8), sorted by id, then by x.

        ``offset`` (x, y) pixels is added to every corner.
        """
        gray = np.ascontiguousarray(as_gray(image))
        search = gray
        if self.upsample > 1:
            search = cv2.resize(
                gray, None, fx=self.upsample, fy=self.upsample, interpolation=cv2.INTER_CUBIC
            )
        library = library_detector(self.family, self.quad_decimate)
        found = [d for d in library.detect(search) if int(d.hamming) <= self.max_hamming]
        if not found:
            return []
        ids = np.array([int(d.tag_id) for d in found])
        corners = np.stack([corners_from_library(d.corners) for d in found])
        if self.upsample > 1:
            corners = (corners + 0.5) / self.upsample - 0.5
        if self.refine == "edges":
            corners = refine_corners_by_edges_batch(gray, corners)
        corners += np.asarray(offset, float)
        out = [MarkerDetection(int(i), c.copy()) for i, c in zip(ids, corners, strict=True)]
        out.sort(key=lambda d: (d.marker_id, float(d.corners[:, 0].mean())))
        return out
