"""The track file written by ``puppetcap track``: :mod:`puppetcap.pose.track`'s, unchanged.

``puppetcap track`` converts its :class:`~puppetcap.capture.tracking.TrackedFrame` results
to :class:`puppetcap.pose.track.TrackFrame` and writes them with
:func:`puppetcap.pose.track.write_track`, so the layout (and its validation by
``read_track``) has one owner. Per marker the file holds ``id``, ``rotation``,
``translation`` (metres) and ``reprojection_error`` (pixels); per frame ``t`` (seconds,
frame index / fps), ``angles_deg`` and ``states``; the camera (intrinsics, and whether
they are the announced default) goes in the free-form ``camera`` object. Detection
details (corners, the IPPE ambiguity flag) are not written; ``puppetcap detect --json``
reports corners.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from puppetcap.capture.camera import CameraModel
from puppetcap.capture.tracking import TrackedFrame
from puppetcap.pose.track import MarkerObservation, Track, TrackFrame, write_track
from puppetcap.rig.model import Rig


def camera_to_dict(camera: CameraModel) -> dict[str, Any]:
    """The JSON form of a camera model (the track file's ``camera`` object)."""
    return {
        "camera_matrix": camera.camera_matrix.tolist(),
        "distortion_coefficients": camera.distortion.tolist(),
        "image_width": camera.width,
        "image_height": camera.height,
        "default": camera.is_default,
    }


def track_frame(frame: TrackedFrame, t: float) -> TrackFrame:
    """The pose stage's track-file frame of one tracked frame at time ``t`` (seconds)."""
    markers = tuple(
        MarkerObservation(
            obs.detection.marker_id, obs.pose.camera_from_marker, obs.pose.reprojection_error
        )
        for obs in frame.observations
    )
    if frame.pose is None:
        return TrackFrame(t, markers)
    return TrackFrame(t, markers, frame.pose.angles, frame.pose.states)


def write_tracked(
    path: str | Path, rig: Rig, camera: CameraModel, fps: float, frames: list[TrackFrame]
) -> None:
    """Write ``frames`` (from :func:`track_frame`) with :func:`puppetcap.pose.track.write_track`."""
    write_track(path, Track(rig.name, fps, tuple(frames), camera_to_dict(camera)))
