"""The studio's camera calibration: views of the ChArUco board captured from the live camera.

The page posts a JPEG of the live video for each view; :class:`CameraCalibration` finds the
board's corners (:func:`puppetcap.capture.calibration.detect_charuco`), keeps the view and
answers with its corners, the image coverage so far (a :data:`COVERAGE_GRID` grid of cells
that some view's corner falls in) and each view's reprojection error under a calibration
from all views so far. A view can be dropped. Solving checks the result
(:func:`~puppetcap.capture.calibration.calibrate_from_views`) and gives a verdict: ``good``
(RMS below :data:`GOOD_RMS_PX`), ``usable`` (below the refusal limit, or coverage under
:data:`GOOD_COVERAGE`), or ``redo`` with the reason. A good or usable calibration is saved
as OpenCV YAML (``PROJECT/camera.yaml``). Pixels, the image's top-left pixel centre at 0.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any

import numpy as np

from puppetcap.capture.calibration import (
    MAX_RMS_PX,
    MIN_VIEWS,
    CalibrationResult,
    CharucoView,
    calibrate_from_views,
    detect_charuco,
    provisional_view_errors,
)
from puppetcap.capture.errors import CalibrationRefusedError
from puppetcap.studio.errors import StudioError
from puppetcap.studio.frames import decode_frame

#: Coverage cells (columns, rows) over the image.
COVERAGE_GRID = (8, 6)
#: A calibration with an RMS reprojection error below this is "good", pixels.
GOOD_RMS_PX = 0.5
#: Share of the coverage cells a "good" calibration's corners reach.
GOOD_COVERAGE = 0.6
#: Most views kept.
MAX_VIEWS = 40


@dataclass(frozen=True, eq=False)
class CapturedView:
    """A view with the board found in it."""

    view_id: int
    view: CharucoView


class CameraCalibration:
    """The views captured so far and the last solve (one per studio)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.views: list[CapturedView] = []
        self._next_id = 1
        self.result: CalibrationResult | None = None

    def add(self, jpeg: bytes) -> dict[str, Any]:
        """Find the board in one JPEG and keep the view; the state (:meth:`state`).

        Raises
        ------
        StudioError
            A frame that is not a JPEG, a board that is not found, or too many views.
        """
        image = decode_frame(jpeg)
        view = detect_charuco(image)
        if view is None:
            raise StudioError(
                "no ChArUco board in this view: hold the whole board in the picture, "
                "flat and lit, and capture again"
            )
        with self._lock:
            if self.views and self.views[0].view.size != view.size:
                first = self.views[0].view.size
                raise StudioError(
                    f"this view is {view.size[0]}x{view.size[1]}, the others "
                    f"{first[0]}x{first[1]}: drop them or keep the camera's resolution"
                )
            if len(self.views) >= MAX_VIEWS:
                raise StudioError(f"{MAX_VIEWS} views are plenty: solve, or drop some")
            captured = CapturedView(self._next_id, view)
            self._next_id += 1
            self.views.append(captured)
            return self._state(captured.view_id)

    def drop(self, view_id: int) -> dict[str, Any]:
        """Drop a view; KeyError if there is no such view."""
        with self._lock:
            kept = [v for v in self.views if v.view_id != view_id]
            if len(kept) == len(self.views):
                raise KeyError(str(view_id))
            self.views = kept
            return self._state(None)

    def clear(self) -> dict[str, Any]:
        """Drop every view."""
        with self._lock:
            self.views = []
            self.result = None
            return self._state(None)

    def state(self) -> dict[str, Any]:
        """Return the views (id, corners, error), coverage and what a solve needs."""
        with self._lock:
            return self._state(None)

    def _coverage(self) -> tuple[list[list[bool]], float]:
        cols, rows = COVERAGE_GRID
        cells = np.zeros((rows, cols), dtype=bool)
        for captured in self.views:
            width, height = captured.view.size
            points = captured.view.image_points
            c = np.clip((points[:, 0] / width * cols).astype(int), 0, cols - 1)
            r = np.clip((points[:, 1] / height * rows).astype(int), 0, rows - 1)
            cells[r, c] = True
        return cells.tolist(), float(cells.mean())

    def _state(self, added: int | None) -> dict[str, Any]:
        errors = provisional_view_errors([v.view for v in self.views])
        cells, covered = self._coverage()
        views = []
        for k, captured in enumerate(self.views):
            views.append(
                {
                    "id": captured.view_id,
                    "n_corners": len(captured.view.corner_ids),
                    "corners": np.round(captured.view.image_points, 2).tolist(),
                    "error_px": None if errors is None else round(errors[k], 4),
                }
            )
        size = self.views[0].view.size if self.views else None
        return {
            "views": views,
            "added": added,
            "size": list(size) if size else None,
            "coverage": {"grid": list(COVERAGE_GRID), "cells": cells, "fraction": covered},
            "min_views": MIN_VIEWS,
            "ready": len(self.views) >= MIN_VIEWS,
        }

    def solve(self) -> tuple[dict[str, Any], CalibrationResult | None]:
        """Calibrate from the views; the answer and the result (None for ``redo``)."""
        with self._lock:
            views = [v.view for v in self.views]
            _, covered = self._coverage()
        try:
            result = calibrate_from_views(views)
        except CalibrationRefusedError as exc:
            return {"verdict": "redo", "reason": str(exc), "rms_px": None}, None
        if result.rms_px < GOOD_RMS_PX and covered >= GOOD_COVERAGE:
            verdict, reason = "good", "sharp views over most of the image"
        elif result.rms_px < GOOD_RMS_PX:
            verdict = "usable"
            reason = (
                f"the board reached {100 * covered:.0f} % of the image: add views near the "
                "edges and corners for a better lens model"
            )
        else:
            verdict = "usable"
            reason = (
                f"reprojection error {result.rms_px:.2f} px (good is below {GOOD_RMS_PX} px, "
                f"refused above {MAX_RMS_PX} px): drop the views with the largest errors"
            )
        camera = result.camera
        with self._lock:
            self.result = result
        return {
            "verdict": verdict,
            "reason": reason,
            "rms_px": round(result.rms_px, 4),
            "views_used": result.views_used,
            "max_tilt_deg": round(result.max_tilt_deg, 1),
            "coverage": round(covered, 3),
            "camera": {
                "width": camera.width,
                "height": camera.height,
                "focal_length": [round(float(f), 3) for f in camera.focal_length],
                "principal_point": [round(float(c), 3) for c in camera.principal_point],
                "distortion": [round(float(d), 6) for d in camera.distortion],
            },
        }, result
