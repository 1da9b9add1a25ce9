"""From camera frames to joint angles: markers (capture), then angles and states (pose).

:class:`PuppetPipeline` runs the two stages in turn on each frame: the capture stage's
:class:`~puppetcap.capture.tracking.MarkerTracker` finds the rig's markers and poses them
(``camera_from_marker``), then the pose stage turns them into joint angles and states,
recovering joints whose markers are hidden: :class:`~puppetcap.pose.PoseTracker` for
continuous input (a prior from the recent frames), :func:`~puppetcap.pose.solve_pose` per
frame for keyframes. :func:`track_file_frame` and :func:`write_track_file` write the result
as the track file of :mod:`puppetcap.pose.trackfile`. ``puppetcap track``, the evaluations
and the virtual studio's queries all go through here.

Every seen marker goes to the pose stage with a weight
(:func:`~puppetcap.pose.fusion.marker_weight`: its size in pixels, viewing angle and
reprojection error), so a segment seen through several markers (a multi-face rig) gets
them fused. With more cameras (``more_cameras``: each with its pose
``camera0_from_camera``, from a stereo calibration) each camera has its own marker tracker;
frames taken at the same time (paired by timestamp by the caller, e.g.
:func:`pair_by_timestamp`) are tracked apart, every camera's markers are turned into the
first camera's frame and fused per segment there: the pose (and the root's angles) is in
camera 0's frame.

Conventions: camera frame (OpenCV), metres, radians in arrays; ``t`` in seconds.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from puppetcap.capture.camera import CameraModel, camera_to_dict
from puppetcap.capture.tracking import MarkerFrame, MarkerTracker
from puppetcap.pipeline.errors import PipelineError
from puppetcap.pose import PoseFrame, PoseTracker, solve_pose
from puppetcap.pose.fusion import MarkerSet, marker_weight
from puppetcap.pose.trackfile import MarkerObservation, Track, TrackFrame, write_track
from puppetcap.rig.kinematics import invert_transform
from puppetcap.rig.model import Rig

FloatArray = NDArray[np.float64]


@dataclass(eq=False)
class PuppetFrame:
    """One camera frame through the pipeline.

    Attributes
    ----------
    markers : MarkerFrame
        The capture stage's result (the first camera): the rig's markers seen, with their
        poses.
    pose : PoseFrame
        The pose stage's result: segment poses, joint angles (radians, NaN where unknown)
        and joint states.
    views : tuple of MarkerFrame
        Every camera's markers, the first camera's first (empty: one camera, ``markers``).
    """

    markers: MarkerFrame
    pose: PoseFrame
    views: tuple[MarkerFrame, ...] = ()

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
    more_cameras : tuple of (CameraModel, ndarray of shape (4, 4))
        Further cameras, each with ``camera0_from_camera`` (metres); :meth:`process` then
        takes one image per camera.
    parallel_cameras : bool
        Track the further cameras' images in threads beside the first camera's; False
        (default): one after the other (on a loaded 2-core machine the threads were
        slower, ``benchmarks/bench_multiview.py``).
    rig_refinement : bool
        Each tracker refines a frame's chosen marker poses together, held to the rig's
        joints (:mod:`puppetcap.capture.rig_refine`); False keeps each marker's own pose.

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
        more_cameras: tuple[tuple[CameraModel, FloatArray], ...] = (),
        parallel_cameras: bool = False,
        rig_refinement: bool = True,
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
            rig_refinement=rig_refinement,
        )
        self._more = [
            (
                MarkerTracker(
                    rig,
                    extra,
                    redetect_every=redetect_every,
                    smooth=smooth,
                    fps=fps,
                    corner_refinement=corner_refinement,
                    rig_refinement=rig_refinement,
                ),
                np.asarray(camera0_from_camera, dtype=np.float64),
            )
            for extra, camera0_from_camera in more_cameras
        ]
        self._threads = (
            ThreadPoolExecutor(max_workers=len(self._more))
            if self._more and parallel_cameras
            else None
        )
        self._pose_tracker = PoseTracker(rig)
        self._pose_seconds = 0.0

    @property
    def n_cameras(self) -> int:
        """Number of cameras (images per :meth:`process` call)."""
        return 1 + len(self._more)

    @property
    def stage_seconds(self) -> dict[str, float]:
        """Seconds per stage so far (``detect``, ``ippe``, ``filter``: all cameras; ``pose``)."""
        out = dict(self.markers.stage_seconds)
        for tracker, _ in self._more:
            for key, value in tracker.stage_seconds.items():
                out[key] = out.get(key, 0.0) + value
        return {**out, "pose": self._pose_seconds}

    def reset(self) -> None:
        """Forget all history (the next frame is searched in full, no prior)."""
        self.markers.reset()
        for tracker, _ in self._more:
            tracker.reset()
        self._pose_tracker.reset()

    @property
    def rig_refinement(self) -> bool:
        """Whether the trackers hold each frame's marker poses to the rig's joints."""
        return self.markers.rig_refinement

    @rig_refinement.setter
    def rig_refinement(self, on: bool) -> None:
        for tracker in (self.markers, *(tracker for tracker, _ in self._more)):
            tracker.rig_refinement = on

    def process(self, image: NDArray[Any], *more_images: NDArray[Any]) -> PuppetFrame:
        """Run one frame per camera (BGR or grey, taken at the same time) through both stages.

        Raises
        ------
        PipelineError
            If the number of images is not the number of cameras.
        """
        if len(more_images) != len(self._more):
            raise PipelineError(
                f"expected {self.n_cameras} images (one per camera), got {1 + len(more_images)}"
            )
        if self._threads is not None:
            # the other cameras' trackers run beside the first one (OpenCV's detector
            # releases the GIL): each tracker keeps its own state
            futures = [
                self._threads.submit(tracker.process, extra)
                for (tracker, _), extra in zip(self._more, more_images, strict=True)
            ]
            markers = self.markers.process(image)
            views = [markers] + [f.result() for f in futures]
        else:
            markers = self.markers.process(image)
            views = [markers] + [
                tracker.process(extra)
                for (tracker, _), extra in zip(self._more, more_images, strict=True)
            ]
        clock = time.perf_counter()
        sets = [marker_set(markers)]
        for (_, camera0_from_camera), view in zip(self._more, views[1:], strict=True):
            sets.append(marker_set(view).transformed(camera0_from_camera))
        observed = sets[0] if len(sets) == 1 else MarkerSet.concatenate(sets)
        if self.use_prior:
            pose = self._pose_tracker.update(observed)
        else:
            pose = solve_pose(self.rig, observed)
        # the pose stage's prior for the next frame: where to follow blurred markers from
        prior = self._pose_tracker.predict() if self.use_prior else None
        predicted = None if prior is None else prior.camera_from_segment
        self.markers.expect_segments(pose.camera_from_segment, predicted)
        for tracker, camera0_from_camera in self._more:
            camera_from_camera0 = invert_transform(camera0_from_camera)
            tracker.expect_segments(
                camera_from_camera0 @ pose.camera_from_segment,
                None if predicted is None else camera_from_camera0 @ predicted,
            )
        self._pose_seconds += time.perf_counter() - clock
        return PuppetFrame(markers, pose, tuple(views) if self._more else ())


def marker_set(frame: MarkerFrame) -> MarkerSet:
    """Return the pose stage's weighted input of one camera's markers (in that camera's frame).

    Weights by :func:`~puppetcap.pose.fusion.marker_weight` (side in pixels, viewing
    angle, reprojection error).
    """
    obs = frame.observations
    if not obs:
        return MarkerSet(np.zeros(0, np.int64), np.zeros((0, 4, 4)), np.zeros(0))
    ids = np.array([o.detection.marker_id for o in obs], dtype=np.int64)
    poses = np.stack([o.pose.camera_from_marker for o in obs])
    corners = np.stack([o.detection.corners for o in obs])
    side = np.linalg.norm(corners - np.roll(corners, -1, axis=1), axis=2).mean(axis=1)
    errors = np.array([o.pose.reprojection_error for o in obs])
    return MarkerSet(ids, poses, marker_weight(poses, side, errors))


def pair_by_timestamp(
    times_a: FloatArray, times_b: FloatArray, tolerance: float
) -> list[tuple[int, int]]:
    """Pair frames of two cameras by timestamp: each frame of ``a`` with the nearest of ``b``.

    Parameters
    ----------
    times_a, times_b : ndarray, shape (n,) and (m,), seconds, ascending
    tolerance : float, seconds
        Frames farther apart than this are not paired (``a``'s frame is dropped).

    Returns
    -------
    list of (int, int)
        Indices into ``a`` and ``b``, ``a``'s ascending; a ``b`` frame is used at most once.
    """
    a = np.asarray(times_a, dtype=np.float64)
    b = np.asarray(times_b, dtype=np.float64)
    pairs: list[tuple[int, int]] = []
    if not len(a) or not len(b):
        return pairs
    right = np.clip(np.searchsorted(b, a), 0, len(b) - 1)
    left = np.clip(right - 1, 0, len(b) - 1)
    nearest = np.where(np.abs(b[left] - a) <= np.abs(b[right] - a), left, right)
    used = -1
    for i, j in enumerate(nearest.tolist()):
        if abs(b[j] - a[i]) <= tolerance and j > used:
            pairs.append((i, j))
            used = j
    return pairs


def track_file_frame(frame: PuppetFrame, t: float) -> TrackFrame:
    """Return the track-file frame of one pipeline frame at time ``t`` (seconds).

    Per marker the file holds ``id``, ``rotation``, ``translation`` (metres),
    ``reprojection_error`` and the detected ``corners`` (pixels, for ``rig calibrate``'s
    corner fit); per frame ``t``, ``angles_deg`` and ``states``. The IPPE ambiguity flag is
    not written.
    """
    markers = tuple(
        MarkerObservation(
            obs.detection.marker_id,
            obs.pose.camera_from_marker,
            obs.pose.reprojection_error,
            np.asarray(obs.detection.corners, dtype=np.float64).reshape(4, 2),
        )
        for obs in frame.markers.observations
    )
    return TrackFrame(t, markers, frame.pose.angles, frame.pose.states)


def write_track_file(
    path: str | Path,
    rig: Rig,
    camera: CameraModel,
    fps: float,
    frames: list[TrackFrame],
    more_cameras: tuple[tuple[CameraModel, FloatArray], ...] = (),
) -> None:
    """Write ``frames`` (from :func:`track_file_frame`) as a track file, atomically.

    The camera (intrinsics, and whether they are the announced default) goes in the
    file's free-form ``camera`` object (:func:`~puppetcap.capture.camera.camera_to_dict`);
    further cameras in its ``more_cameras`` list, each with ``camera0_from_camera``.
    """
    info = camera_to_dict(camera)
    if more_cameras:
        info["more_cameras"] = [
            {**camera_to_dict(extra), "camera0_from_camera": np.round(pose, 9).tolist()}
            for extra, pose in more_cameras
        ]
    write_track(path, Track(rig.name, fps, tuple(frames), info))


def pair_streams(
    frames_a: Iterator[NDArray[Any]],
    fps_a: float,
    frames_b: Iterator[NDArray[Any]],
    fps_b: float,
) -> Iterator[tuple[NDArray[Any], NDArray[Any]]]:
    """Pair two cameras' frame streams by timestamp (frame ``k`` at ``k / fps``, seconds).

    Each frame of ``a`` is paired with the frame of ``b`` nearest in time, if that is
    within half a frame interval of the slower stream (else ``a``'s frame is dropped);
    ``b``'s frames are used at most once, in order (:func:`pair_by_timestamp` on lists).

    Yields
    ------
    (ndarray, ndarray)
        A frame of ``a`` and its partner in ``b``.
    """
    tolerance = 0.5 / min(fps_a, fps_b)
    current = next(frames_b, None)
    j = 0
    upcoming = next(frames_b, None)
    for i, image in enumerate(frames_a):
        t = i / fps_a
        while upcoming is not None and abs((j + 1) / fps_b - t) <= abs(j / fps_b - t):
            current, upcoming, j = upcoming, next(frames_b, None), j + 1
        if current is None:
            return
        if abs(j / fps_b - t) <= tolerance:
            yield image, current
            current, upcoming, j = upcoming, next(frames_b, None), j + 1
