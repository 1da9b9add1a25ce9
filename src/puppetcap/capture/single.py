"""Markers and their poses in one image: what ``puppetcap detect`` does, detector by name.

Detectors (``--detector``):

- ``opencv``: OpenCV's contour pipeline, corners from OpenCV's AprilTag quad fit on crops
  and puppetcap's edge fit (:class:`~puppetcap.capture.detect.MarkerDetector`); every
  dictionary;
- ``apriltag3``: the AprilTag 3 library's quads, corners refined by puppetcap's edge fit
  (:class:`~puppetcap.capture.apriltag3.AprilTag3Detector`); AprilTag dictionaries only;
- ``apriltag3-raw``: the library's own corners;
- ``both``: ``apriltag3``, plus the markers only ``opencv`` finds (a marker counts once:
  an OpenCV detection of the same id within half a side of a library one is dropped);
- ``auto`` (the default): :data:`DEFAULT_APRILTAG_DETECTOR` for the AprilTag dictionaries,
  ``opencv`` for the others. The choice is measured by ``benchmarks/bench_detect.py``
  (rendered views with webcam effects and the real photos): each finder alone misses
  markers the other finds (on the NASA photos the library 2 of 47 reference tags, OpenCV
  1; on the virtual webcam OpenCV more of the steepest views), together they miss fewest,
  with no false detections on either set.

The detector's corners are then aligned to the marker's known pattern
(:func:`puppetcap.capture.template_fit.refine_corners_by_template`, unless ``template`` is
off): on real, blurred, gamma-encoded images this removes the edge fits' bias and halves
the rotation error on the virtual webcam.

Each marker's pose: :func:`puppetcap.capture.marker_pose.estimate_marker_pose` (both IPPE
solutions refined by Levenberg-Marquardt, the better chosen, ``ambiguous`` when the corner
noise cannot tell them apart). Conventions: :mod:`puppetcap.capture`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from puppetcap.capture.apriltag3 import FAMILIES, AprilTag3Detector
from puppetcap.capture.camera import CameraModel
from puppetcap.capture.detect import MarkerDetection, MarkerDetector
from puppetcap.capture.errors import CaptureError
from puppetcap.capture.marker_pose import MarkerPoseEstimate, estimate_marker_pose
from puppetcap.capture.template_fit import refine_corners_by_template

DETECTORS = ("auto", "opencv", "apriltag3", "apriltag3-raw", "both")
#: What ``auto`` uses for AprilTag dictionaries (by ``benchmarks/bench_detect.py``).
DEFAULT_APRILTAG_DETECTOR = "both"


class Detector(Protocol):
    """Anything with ``detect(image) -> list[MarkerDetection]``."""

    def detect(self, image: NDArray[Any]) -> list[MarkerDetection]:
        """Markers found in ``image``."""
        ...


def resolve_detector_name(name: str | None, dictionary_name: str) -> str:
    """Return the concrete detector ``name`` (``auto``, None) means for ``dictionary_name``."""
    name = name or "auto"
    if name not in DETECTORS:
        raise CaptureError(
            f"--detector must be one of {', '.join(DETECTORS)}, got {name!r}", token=name
        )
    is_apriltag = dictionary_name.strip().lower().removeprefix("dict_") in FAMILIES
    if name == "auto":
        return DEFAULT_APRILTAG_DETECTOR if is_apriltag else "opencv"
    if name != "opencv" and not is_apriltag:
        raise CaptureError(
            f"--detector {name} reads only AprilTag dictionaries ({', '.join(FAMILIES)}), "
            f"not {dictionary_name!r}",
            token=name,
        )
    return name


class CombinedDetector:
    """A primary detector's markers plus those only a secondary one finds.

    Parameters
    ----------
    primary, secondary : Detector
    """

    def __init__(self, primary: Detector, secondary: Detector) -> None:
        self.primary = primary
        self.secondary = secondary

    def detect(self, image: NDArray[Any]) -> list[MarkerDetection]:
        """Markers in ``image``, sorted by id, then by x."""
        found = list(self.primary.detect(image))
        for extra in self.secondary.detect(image):
            duplicate = any(
                d.marker_id == extra.marker_id
                and float(np.linalg.norm(d.centre - extra.centre)) < 0.5 * d.side_px
                for d in found
            )
            if not duplicate:
                found.append(extra)
        found.sort(key=lambda d: (d.marker_id, float(d.corners[:, 0].mean())))
        return found


def make_detector(
    name: str | None, dictionary_name: str, *, width: int, upsample: int | None = None
) -> Detector:
    """Build the detector called ``name`` for images ``width`` pixels wide.

    ``upsample`` enlarges the image before the search, for small markers and steep views
    (below about 20 px across). None: :func:`default_upsample`.
    """
    concrete = resolve_detector_name(name, dictionary_name)
    opencv = upsample if upsample is not None else default_upsample("opencv", width)
    library = upsample if upsample is not None else default_upsample("apriltag3", width)
    if concrete == "opencv":
        return MarkerDetector(dictionary_name, upsample=opencv)
    if concrete == "both":
        return CombinedDetector(
            AprilTag3Detector(dictionary_name, upsample=library),
            MarkerDetector(dictionary_name, upsample=opencv),
        )
    return AprilTag3Detector(
        dictionary_name,
        refine="none" if concrete == "apriltag3-raw" else "edges",
        upsample=library,
    )


def default_upsample(finder: str, width: int) -> int:
    """How many times an image ``width`` pixels wide is enlarged before ``finder`` searches it.

    OpenCV's contours (``"opencv"``): 2 below 1000 px, else 1. The AprilTag 3 library
    (``"apriltag3"``): 3 below 800 px, 2 below 1600 px, else 1; on the virtual webcam's
    640x480 views this finds the 80 px marker turned 75 deg (21 px across, blurred), which
    2 times misses (``benchmarks/bench_detect.py``).
    """
    if finder == "opencv":
        return 2 if width < 1000 else 1
    return 3 if width < 800 else 2 if width < 1600 else 1


def detect_markers(
    image: NDArray[Any],
    dictionary_name: str,
    *,
    detector: str | None = None,
    upsample: int | None = None,
    template: bool = True,
) -> list[MarkerDetection]:
    """Markers in ``image``, corners aligned to their patterns (``template``).

    Parameters
    ----------
    image : ndarray, shape (height, width) or (height, width, 3), uint8
    dictionary_name : str
    detector : str, optional
        One of :data:`DETECTORS` (default ``auto``).
    upsample : int, optional
        See :func:`make_detector`.
    template : bool
        Refine corners with :func:`~puppetcap.capture.template_fit.refine_corners_by_template`.

    Returns
    -------
    list of MarkerDetection
        Sorted by marker id, then by x.
    """
    found = make_detector(
        detector, dictionary_name, width=image.shape[1], upsample=upsample
    ).detect(image)
    if not template:
        return found
    return [
        MarkerDetection(
            d.marker_id,
            refine_corners_by_template(image, d.corners, dictionary_name, d.marker_id)[0],
        )
        for d in found
    ]


@dataclass(frozen=True, eq=False)
class MarkerWithPose:
    """A detected marker and its pose estimate."""

    detection: MarkerDetection
    pose: MarkerPoseEstimate


def detect_with_poses(
    image: NDArray[Any],
    dictionary_name: str,
    camera: CameraModel,
    size: float,
    *,
    detector: str | None = None,
    upsample: int | None = None,
    template: bool = True,
) -> list[MarkerWithPose]:
    """Markers in ``image`` with their poses.

    Parameters
    ----------
    image : ndarray, shape (height, width) or (height, width, 3), uint8
    dictionary_name : str
    camera : CameraModel
        Intrinsics for ``image``'s size.
    size : float, metres
        Side of the black square.
    detector : str, optional
        One of :data:`DETECTORS` (default ``auto``).
    upsample : int, optional
        See :func:`make_detector`.
    template : bool
        See :func:`detect_markers`.

    Returns
    -------
    list of MarkerWithPose
    """
    found = detect_markers(
        image, dictionary_name, detector=detector, upsample=upsample, template=template
    )
    return [MarkerWithPose(d, estimate_marker_pose(d.corners, camera, size)) for d in found]
