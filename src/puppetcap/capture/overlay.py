"""Drawing over camera frames: marker outlines and ids."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from puppetcap.capture.detect import MarkerDetection


def draw_detections(image: NDArray[Any], detections: list[MarkerDetection]) -> None:
    """Outline each marker (first corner marked) and write its id, in place (BGR)."""
    for det in detections:
        points = np.round(det.corners * 4).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(image, [points], True, (0, 255, 0), 1, cv2.LINE_AA, shift=2)
        first = tuple(int(v) for v in np.round(det.corners[0]))
        cv2.circle(image, first, 3, (0, 0, 255), -1, cv2.LINE_AA)
        centre = tuple(int(v) for v in np.round(det.centre))
        cv2.putText(
            image,
            str(det.marker_id),
            centre,
            cv2.FONT_HERSHEY_SIMPLEX,
            0.45,
            (255, 0, 255),
            1,
            cv2.LINE_AA,
        )
