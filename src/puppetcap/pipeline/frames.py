"""From camera frames to joint angles: markers (capture), then angles and states (pose).

:class:`PuppetPipeline` runs the two stages in turn on each frame: the capture stage's
:class:`~puppetcap.capture.tracking.MarkerTracker` finds the rig's markers and poses them
(``camera_from_marker``), then the pose stage turns them into joint angles and states,
recovering joints whose markers are hidden: :class:`~puppetcap.pose.PoseTracker` for
continuous input (a prior from the recent frames), :func:`~puppetcap.pose.solve_pose` per
frame for keyframes. :func:`track_file_frame` and :func:`write_track_file` write the result
as the track file of :mod:`puppetcap.pose.trackfile`. ``puppetcap track``, the evaluations
and the virtual studio's queries all go through here.

Conventions: camera frame (OpenCV), metres, radians in arrays; ``t`` in seconds.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from puppetcap.capture.camera import CameraModel, camera_to_dict
from puppetcap.capture.tracking import MarkerFrame, MarkerTracker
from puppetcap.pose import PoseFrame, PoseTracker, solve_pose
from puppetcap.pose.trackfile import MarkerObservation, Track, TrackFrame, write_track
from puppetcap.rig.model import Rig

FloatArray = NDArray[np.float64]


@dataclass(eq=False)
class PuppetFrame:
    """One camera frame through the pipeline.

    Attributes
    ----------
    markers : MarkerFrame
        The capture stage's result: the rig's markers seen, with their poses.
    pose : PoseFrame
        The pose stage's result: segment poses, joint angles (radians, NaN where unknown)
        and joint states.
    """

    markers: MarkerFrame
    pose: PoseFrame

    @property
    def index(self) -> int:
        """Frame number since the pipeline was made."""
        return self.markers.index

    @property
    def joint_angles(self) -> FloatArray:
        """Joint angles, shape (n_segments, 3), radians; NaN where unknown."""
        return self.pose.angles


class PuppetPipeline:
    """Camera frames in, joint angles and states out (see the module docstring).

    Parameters
    ----------
    rig : Rig
    camera : CameraModel
    smooth : bool
        One Euro filter marker poses (continuous input); False for keyframes.
    fps : float
        Frame rate, for the filter.
    use_prior : bool
        Solve poses with :class:`~puppetcap.pose.PoseTracker` (continuous input: recent
        frames predict hidden joints); False solves every frame on its own with
        :func:`~puppetcap.pose.solve_pose` (keyframes).
    redetect_every : int
        Search the whole frame at least this often (frames).
    corner_refinement : {"edges", "subpix"}
        As :class:`~puppetcap.capture.tracking.MarkerTracker`.

    Attributes
    ----------
    markers : MarkerTracker
        The capture stage.
    stage_seconds : dict of str to float
        Time per stage over all frames so far, seconds: the marker tracker's ``detect``,
        ``ippe`` and ``filter``, and ``pose`` (the pose stage).
    """

    def __init__(
        self,
        rig: Rig,
        camera: CameraModel,
        *,
        smooth: bool = False,
        fps: float = 30.0,
        use_prior: bool = True,
        redetect_every: int = 15,
        corner_refinement: str = "edges",
    ) -> None:
        self.rig = rig
        self.camera = camera
        self.fps = fps
        self.use_prior = use_prior
        self.markers = MarkerTracker(
            rig,
            camera,
            redetect_every=redetect_every,
            smooth=smooth,
            fps=fps,
            corner_refinement=corner_refinement,
        )
        self._pose_tracker = PoseTracker(rig)
        self._pose_seconds = 0.0

    @property
    def stage_seconds(self) -> dict[str, float]:
        """Seconds per stage so far (``detect``, ``ippe``, ``filter``, ``pose``)."""
        return {**self.markers.stage_seconds, "pose": self._pose_seconds}

    def reset(self) -> None:
        """Forget all history (the next frame is searched in full, no prior)."""
        self.markers.reset()
        self._pose_tracker.reset()

    def process(self, image: NDArray[Any]) -> PuppetFrame:
        """Run one camera frame (BGR or grey) through both stages."""
        markers = self.markers.process(image)
        clock = time.perf_counter()
        camera_from_marker = markers.camera_from_marker()
        if self.use_prior:
            pose = self._pose_tracker.update(camera_from_marker)
        else:
            pose = solve_pose(self.rig, camera_from_marker)
        self.markers.expect_segments(pose.camera_from_segment)
        self._pose_seconds += time.perf_counter() - clock
        return PuppetFrame(markers, pose)


def track_file_frame(frame: PuppetFrame, t: float) -> TrackFrame:
    """Return the track-file frame of one pipeline frame at time ``t`` (seconds).

    Per marker the file holds ``id``, ``rotation``, ``translation`` (metres) and
    ``reprojection_error`` (pixels); per frame ``t``, ``angles_deg`` and ``states``.
    Detection details (corners, the IPPE ambiguity flag) are not written;
    ``puppetcap detect --json`` reports corners.
    """
    markers = tuple(
        MarkerObservation(
            obs.detection.marker_id, obs.pose.camera_from_marker, obs.pose.reprojection_error
        )
        for obs in frame.markers.observations
    )
    return TrackFrame(t, markers, frame.pose.angles, frame.pose.states)


def write_track_file(
    path: str | Path, rig: Rig, camera: CameraModel, fps: float, frames: list[TrackFrame]
) -> None:
    """Write ``frames`` (from :func:`track_file_frame`) as a track file, atomically.

    The camera (intrinsics, and whether they are the announced default) goes in the
    file's free-form ``camera`` object (:func:`~puppetcap.capture.camera.camera_to_dict`).
    """
    write_track(path, Track(rig.name, fps, tuple(frames), camera_to_dict(camera)))
