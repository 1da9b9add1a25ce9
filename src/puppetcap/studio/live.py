"""One live connection: JPEG frames in, pose messages out; key poses and continuous takes.

Each frame goes through the frames-to-angles pipeline (:class:`puppetcap.pipeline.
PuppetPipeline`: marker detection, IPPE and One Euro smoothing in the capture stage, then
the pose stage with occlusion recovery and its :class:`~puppetcap.pose.PoseTracker`
prior) and the retarget stage (:class:`puppetcap.retarget.live.LiveRetargeter`), which gives the
character's local bone rotations. :meth:`LiveSession.process` is plain blocking work; the
server runs it in a worker thread, one frame at a time per connection.

A key pose (``keyframe``) averages the marker poses of the next :data:`KEYFRAME_FRAMES`
frames captured after the key was pressed (each frame's own marker poses, before the One
Euro smoothing, whose lag would carry the frames before the key in; markers seen in at
least half of the frames; rotations by the normalised quaternion mean, translations by the
mean) and solves the pose of that
average on its own (:func:`puppetcap.pose.solve_pose`, no prior), as ``puppetcap track
--keyframes`` does. A continuous take keeps every processed frame between ``record_start``
and ``record_stop``, timed by when the frame arrived. A key pose, a take and the puppet
calibration's recording all leave out the frames captured before their message was sent
(:class:`puppetcap.studio.pairing.CaptureTime`: frames on their way when the key or Start
was pressed, which show the puppet before it).

Two cameras (:meth:`LiveSession.set_cameras`): each call of :meth:`LiveSession.process`
takes one JPEG per camera, taken at about the same time (paired by the server,
:mod:`puppetcap.studio.pairing`); the pipeline tracks each camera's markers, turns them into
camera 0's frame with the stereo calibration (``camera0_from_camera1``) and fuses them per
segment, so the pose is camera 0's. The message then also carries each camera's markers
(``views``). Key poses average every camera's marker poses in camera 0's frame.

Joint quaternions in messages are ``(w, x, y, z)`` (``null`` when unknown); bone
rotations ``[x, y, z, w]`` (three.js order). A joint that is not known in a frame keeps
the character's bone where it last was (the rest pose before the first sighting).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from puppetcap.capture.camera import CameraModel, camera_to_dict, default_camera
from puppetcap.pipeline.frames import PuppetFrame, PuppetPipeline, track_file_frame
from puppetcap.pose import JointState, solve_pose
from puppetcap.pose.trackfile import MarkerObservation, TrackFrame
from puppetcap.retarget.live import LiveRetargeter
from puppetcap.rig.calibrate import (
    MIN_MOVED_FRAMES,
    MIN_REST_FRAMES,
    MIN_REST_S,
    MIN_TURNED_FRAMES,
    RecordingProgress,
    RecordingSplitter,
)
from puppetcap.rig.model import Rig
from puppetcap.skeleton.rotations import (
    matrix_from_quaternion,
    quaternion_from_matrix,
    quaternion_normalize,
)
from puppetcap.studio.errors import StudioError
from puppetcap.studio.frames import decode_frame
from puppetcap.studio.pairing import CaptureTime

#: Frames averaged into one key pose.
KEYFRAME_FRAMES = 5
#: Longest continuous take, frames (about 5 minutes at 30 fps); recording stops there.
MAX_TAKE_FRAMES = 9000
#: Longest puppet calibration recording, frames (a minute at 30 fps).
MAX_PUPPET_FRAMES = 1800
#: Frame rate assumed for the tracker's filter before frames have been timed.
NOMINAL_FPS = 30.0

STATE_NAMES = tuple(s.name.lower() for s in JointState)


@dataclass
class Recording:
    """A continuous take being recorded.

    Attributes
    ----------
    started : float
        When it started, seconds (server's monotonic clock): the frames' times count
        from it.
    frames : list of TrackFrame
    since : CaptureTime or None
        When ``record_start`` was sent: frames captured before are left out (None: none).
    """

    started: float
    frames: list[TrackFrame] = field(default_factory=list)
    since: CaptureTime | None = None


@dataclass(frozen=True, eq=False)
class FinishedTake:
    """Frames of a take ready to be saved.

    Attributes
    ----------
    mode : {"keyframe", "continuous"}
    frames : list of TrackFrame
    fps : float
        Frames per second (measured for continuous takes, nominal for key poses).
    camera : dict
        The camera model of the frames, as the track file holds it.
    """

    mode: str
    frames: list[TrackFrame]
    fps: float
    camera: dict[str, Any]


class LiveSession:
    """The tracking state of one browser connection.

    Parameters
    ----------
    rig : Rig
    retargeter : LiveRetargeter
    camera_for : callable
        ``camera_for(width, height) -> CameraModel``: the calibration for a frame size
        (default: :func:`puppetcap.capture.camera.default_camera`).
    second_camera_for : callable, optional
        ``second_camera_for(width, height) -> (CameraModel, camera0_from_camera1)``: the
        second camera's calibration for a frame size and its pose in camera 0's frame
        (shape (4, 4), metres); None: one camera only.
    """

    def __init__(
        self,
        rig: Rig,
        retargeter: LiveRetargeter,
        camera_for: Any = default_camera,
        second_camera_for: Any = None,
    ) -> None:
        self.rig = rig
        self.retargeter = retargeter
        self._camera_for = camera_for
        self._second_camera_for = second_camera_for
        #: Cameras per processed frame (1 or 2, :meth:`set_cameras`).
        self.n_cameras = 1
        #: False once the connection has closed.
        self.open = True
        self._size: tuple[tuple[int, int], ...] | None = None
        self.camera: CameraModel | None = None
        #: The further cameras in use, each with ``camera0_from_camera`` (metres).
        self.more_cameras: tuple[tuple[CameraModel, np.ndarray], ...] = ()
        self._tracker: PuppetPipeline | None = None
        self.frames = 0
        self.started = time.monotonic()
        self._last_quaternions = np.tile([np.nan, np.nan, np.nan, np.nan], (rig.n_segments, 1))
        self.recording: Recording | None = None
        self.keyframes: list[TrackFrame] = []
        self._keyframe_wanted = 0
        self._keyframe_frames: list[PuppetFrame] = []
        self._keyframe_since: CaptureTime | None = None
        self.keyframe_camera: CameraModel | None = None
        #: Puppet calibration being recorded, per frame: seconds since the start,
        #: camera_from_marker in segment order (shape (n_segments, 4, 4), metres) and the
        #: markers' detected corners (shape (n_segments, 4, 2), pixels), NaN where not seen.
        self.puppet_frames: list[tuple[float, np.ndarray, np.ndarray]] | None = None
        self.puppet_started = 0.0
        #: Times the recording started again for a rest pose too short.
        self.puppet_restarts = 0
        self._puppet_splitter: RecordingSplitter | None = None
        self._puppet_since: CaptureTime | None = None

    def start_puppet(self, since: CaptureTime | None = None) -> None:
        """Record marker poses for a puppet calibration (rest pose first, then moves).

        While it records, the tracker keeps each marker's own pose: its rig-held refinement
        would pull the poses towards the nominal rig the calibration is to correct. Frames
        captured before ``since`` (when ``puppet_start`` was sent) are not recorded: they
        show the puppet before the user held it at rest, and would start the rest pose
        from there (and the recording again once the rest pose differs).
        """
        if self._tracker is not None:
            self._tracker.rig_refinement = False
        self.puppet_frames = []
        self.puppet_started = time.monotonic()
        self.puppet_restarts = 0
        self._puppet_splitter = None
        self._puppet_since = since

    def puppet_progress(self) -> dict[str, Any]:
        """How far the puppet calibration recording has come (the ``puppet`` field of a pose).

        Counted in frames (:class:`puppetcap.rig.calibrate.RecordingSplitter`, from the
        first frame showing the root marker): the rest pose lasts until the puppet moves;
        when it moves before :data:`~puppetcap.rig.calibrate.MIN_REST_FRAMES` rest frames
        over :data:`~puppetcap.rig.calibrate.MIN_REST_S` were seen (a low frame rate, or an
        early move), the recording starts again from the next frame showing the root marker
        and ``restarts`` counts up, so the page asks for the rest pose again.
        """
        splitter = self._puppet_splitter
        progress = (
            splitter.progress
            if splitter is not None
            else RecordingProgress(0, False, 0, (0,) * self.rig.n_segments)
        )
        names = [seg.name for seg in self.rig.segments]
        return {
            "rest_frames": progress.n_rest_frames,
            "rest_s": round(progress.rest_s, 2),
            "min_rest_s": MIN_REST_S,
            "rest_ended": progress.rest_ended,
            "moved_frames": progress.n_moved_frames,
            "min_rest_frames": MIN_REST_FRAMES,
            "min_moved_frames": MIN_MOVED_FRAMES,
            "turned": dict(zip(names[1:], progress.turned_frames[1:], strict=True)),
            "min_turned_frames": MIN_TURNED_FRAMES,
            "ready": progress.ready,
            "restarts": self.puppet_restarts,
        }

    def _add_puppet_frame(
        self, t: float, camera_from_marker: np.ndarray, corners: np.ndarray
    ) -> None:
        """Record one frame of the puppet calibration (see :meth:`puppet_progress`)."""
        if self.puppet_frames is None or len(self.puppet_frames) >= MAX_PUPPET_FRAMES:
            return
        if self._puppet_splitter is None:
            if not np.all(np.isfinite(camera_from_marker[0])):
                return  # the recording starts where the root marker is first seen
            self._puppet_splitter = RecordingSplitter([seg.parent for seg in self.rig.segments])
        self.puppet_frames.append((t, camera_from_marker, corners))
        self._puppet_splitter.add(t, camera_from_marker)
        if self._puppet_splitter.progress.rest_too_short:
            self.puppet_frames = []  # moved too early: the rest pose again
            self._puppet_splitter = None
            self.puppet_restarts += 1

    def stop_puppet(self) -> list[tuple[float, np.ndarray, np.ndarray]]:
        """End the puppet calibration recording; its frames (empty if none)."""
        frames, self.puppet_frames = self.puppet_frames or [], None
        self._puppet_splitter = None
        if self._tracker is not None:
            self._tracker.rig_refinement = True
        return frames

    def set_cameras(self, n_cameras: int) -> None:
        """Track with ``n_cameras`` (1 or 2) from the next frame on (the tracker restarts).

        Raises
        ------
        StudioError
            Two cameras without a two-camera calibration, or a count other than 1 or 2.
        """
        if n_cameras not in (1, 2):
            raise StudioError(f"cameras: expected 1 or 2, got {n_cameras!r}", token="count")
        if n_cameras == 2 and self._second_camera_for is None:
            raise StudioError("two cameras need a two-camera calibration", token="count")
        if self.recording is not None:
            raise StudioError("cameras: stop the recording first", token="count")
        self.n_cameras = n_cameras
        self._size = None

    def _ensure_tracker(self, sizes: tuple[tuple[int, int], ...]) -> PuppetPipeline:
        if self._tracker is None or self._size != sizes:
            self._size = sizes
            self.camera = self._camera_for(*sizes[0])
            self.more_cameras = tuple(self._second_camera_for(*size) for size in sizes[1:])
            self._tracker = PuppetPipeline(
                self.rig,
                self.camera,
                smooth=True,
                fps=NOMINAL_FPS,
                use_prior=True,
                more_cameras=self.more_cameras,
                rig_refinement=self.puppet_frames is None,
            )
            self._keyframe_frames.clear()
        return self._tracker

    def camera_info(self, camera: CameraModel) -> dict[str, Any]:
        """Return the camera models of the frames, as a take's track file holds them."""
        info = camera_to_dict(camera)
        if self.more_cameras:
            info["more_cameras"] = [
                {**camera_to_dict(extra), "camera0_from_camera": np.round(pose, 9).tolist()}
                for extra, pose in self.more_cameras
            ]
        return info

    def reset_camera(self) -> None:
        """Take the camera (a new calibration) again at the next frame; restarts the tracker."""
        self._size = None

    def request_keyframe(self, since: CaptureTime | None = None) -> None:
        """Average the next :data:`KEYFRAME_FRAMES` frames into a key pose.

        Frames captured before ``since`` (when ``keyframe`` was sent) are not averaged:
        they show the puppet before the key was pressed. None: every frame processed from
        now on counts.
        """
        self._keyframe_wanted = KEYFRAME_FRAMES
        self._keyframe_frames = []
        self._keyframe_since = since

    def start_recording(self, since: CaptureTime | None = None) -> None:
        """Start a continuous take (frames from the next one captured after ``since`` on)."""
        self.recording = Recording(time.monotonic(), since=since)

    def stop_recording(self) -> FinishedTake | None:
        """End the continuous take; None when nothing was recorded (or no take running)."""
        recording, self.recording = self.recording, None
        if recording is None or not recording.frames or self.camera is None:
            return None
        frames = recording.frames
        span = frames[-1].t - frames[0].t
        fps = (len(frames) - 1) / span if len(frames) > 1 and span > 0 else NOMINAL_FPS
        return FinishedTake("continuous", frames, float(fps), self.camera_info(self.camera))

    def finish_keyframes(self) -> FinishedTake | None:
        """Return the key poses so far as a take (and start a new set); None if there are none."""
        frames, self.keyframes = self.keyframes, []
        camera = self.keyframe_camera or self.camera
        if not frames or camera is None:
            return None
        return FinishedTake("keyframe", frames, NOMINAL_FPS, self.camera_info(camera))

    def process(
        self, data: bytes, *more: bytes, captured: CaptureTime | None = None
    ) -> dict[str, Any]:
        """Decode, track, solve and retarget one JPEG frame (one per camera).

        Parameters
        ----------
        data : bytes
            The JPEG (camera 0).
        *more : bytes
            With two cameras: camera 1's JPEG, taken at about the same time.
        captured : CaptureTime, optional
            When it was captured: a frame captured before a recording started, or before
            the key pose being gathered was asked for, is tracked and answered but neither
            recorded nor averaged. None: it counts as captured now.

        Returns
        -------
        dict
            The ``pose`` message (see ``docs/studio.md``); ``"keyframe_added"`` holds the
            number of key poses when this frame completed one.

        Raises
        ------
        StudioError
            For a frame that is refused (:func:`puppetcap.studio.frames.decode_frame`), or
            not one JPEG per camera.
        """
        clock = time.perf_counter()
        if 1 + len(more) != self.n_cameras:
            raise StudioError(
                f"frame: expected {self.n_cameras} JPEG(s), one per camera, got {1 + len(more)}"
            )
        images = [decode_frame(data)]
        for c, extra in enumerate(more, start=1):
            try:
                images.append(decode_frame(extra))
            except StudioError as exc:
                raise StudioError(f"camera {c}: {exc}", token="frame") from None
        height, width = images[0].shape[:2]
        sizes = tuple((int(i.shape[1]), int(i.shape[0])) for i in images)
        tracker = self._ensure_tracker(sizes)
        decoded = time.perf_counter()
        before = dict(tracker.stage_seconds)
        frame = tracker.process(images[0], *images[1:])
        stages = {k: tracker.stage_seconds[k] - before[k] for k in before}
        now = time.monotonic()
        pose = frame.pose
        quaternions = np.asarray(pose.quaternions, dtype=np.float64)
        known = np.all(np.isfinite(quaternions), axis=1)
        self._last_quaternions[known] = quaternions[known]
        retarget_start = time.perf_counter()
        bones = self.retargeter.bone_rotations(self._last_quaternions)
        retargeted = time.perf_counter()
        states = pose.states
        joints = [
            {
                "name": seg.name,
                "state": STATE_NAMES[int(states[s])],
                "quaternion": ([round(float(v), 5) for v in quaternions[s]] if known[s] else None),
            }
            for s, seg in enumerate(self.rig.segments)
        ]
        views = frame.views or (frame.markers,)
        view_markers = [
            [
                {
                    "id": obs.detection.marker_id,
                    "segment": self.rig.segments[obs.segment].name,
                    "corners": np.round(obs.detection.corners, 2).tolist(),
                    "position_m": np.round(obs.pose.camera_from_marker[:3, 3], 4).tolist(),
                }
                for obs in view.observations
            ]
            for view in views
        ]
        markers = view_markers[0]
        progress: dict[str, Any] | None = None
        if self.puppet_frames is not None and not _before(captured, self._puppet_since):
            camera_from_marker = np.full((self.rig.n_segments, 4, 4), np.nan)
            corners = np.full((self.rig.n_segments, 4, 2), np.nan)
            primary = set(self.rig.marker_ids)
            for obs in frame.markers.observations:
                if obs.detection.marker_id not in primary:
                    continue
                unsmoothed = obs.unsmoothed
                camera_from_marker[obs.segment] = (
                    obs.pose.camera_from_marker if unsmoothed is None else unsmoothed
                )
                corners[obs.segment] = obs.detection.corners
            self._add_puppet_frame(now - self.puppet_started, camera_from_marker, corners)
        if self.puppet_frames is not None:
            progress = self.puppet_progress()
        self.frames += 1
        message: dict[str, Any] = {
            "type": "pose",
            "frame": self.frames,
            "t": round(now - self.started, 4),
            "size": [width, height],
            "markers": markers,
            "joints": joints,
            "bones": bones,
            "recording": self.recording is not None,
            "metric": self.camera is not None and not self.camera.is_default,
            "cameras": self.n_cameras,
        }
        if progress is not None:
            message["puppet"] = progress
        if self.n_cameras > 1:
            message["views"] = [
                {"camera": c, "size": list(size), "markers": seen}
                for c, (size, seen) in enumerate(zip(sizes, view_markers, strict=True))
            ]
        if self.recording is not None and not _before(captured, self.recording.since):
            self.recording.frames.append(track_file_frame(frame, now - self.recording.started))
            if len(self.recording.frames) >= MAX_TAKE_FRAMES:
                message["recording_full"] = True
        if self._keyframe_wanted > 0 and not _before(captured, self._keyframe_since):
            self._keyframe_frames.append(frame)
            self._keyframe_wanted -= 1
            if self._keyframe_wanted == 0:
                key = self._average_keyframe(len(self.keyframes))
                if key is not None:
                    self.keyframes.append(key)
                    self.keyframe_camera = self.camera
                    message["keyframe_added"] = len(self.keyframes)
                else:
                    message["keyframe_failed"] = "no markers seen during the key pose"
        done = time.perf_counter()
        message["timings_ms"] = {
            "decode": round(1e3 * (decoded - clock), 2),
            "track": round(1e3 * (stages["detect"] + stages["ippe"] + stages["filter"]), 2),
            "pose": round(1e3 * stages["pose"], 2),
            "retarget": round(1e3 * (retargeted - retarget_start), 2),
            "total": round(1e3 * (done - clock), 2),
        }
        return message

    def _average_keyframe(self, index: int) -> TrackFrame | None:
        """Average the frames gathered for a key pose (see the module docstring)."""
        frames, self._keyframe_frames = self._keyframe_frames, []
        poses: dict[int, list[np.ndarray]] = {}
        camera0_from = [np.eye(4)] + [pose for _, pose in self.more_cameras]
        for frame in frames:
            for c, view in enumerate(frame.views or (frame.markers,)):
                for obs in view.observations:
                    # the frame's own pose: the smoothed one lags, towards the frames
                    # before the key was pressed
                    camera_from_marker = (
                        obs.pose.camera_from_marker if obs.unsmoothed is None else obs.unsmoothed
                    )
                    poses.setdefault(obs.detection.marker_id, []).append(
                        camera0_from[c] @ camera_from_marker
                    )
        markers: dict[int, np.ndarray] = {}
        for marker_id, seen in poses.items():
            if 2 * len(seen) < len(frames):
                continue
            stack = np.stack(seen)
            q = quaternion_from_matrix(stack[:, :3, :3])
            q = np.where((q @ q[0])[:, None] < 0, -q, q)
            mean = np.eye(4)
            mean[:3, :3] = matrix_from_quaternion(quaternion_normalize(q.mean(axis=0)))
            mean[:3, 3] = stack[:, :3, 3].mean(axis=0)
            markers[marker_id] = mean
        if not markers:
            return None
        pose = solve_pose(self.rig, markers)
        observed = tuple(MarkerObservation(i, m) for i, m in sorted(markers.items()))
        return TrackFrame(float(index), observed, pose.angles, pose.states)


def _before(captured: CaptureTime | None, start: CaptureTime | None) -> bool:
    """Whether a frame captured at ``captured`` came before ``start`` (a recording, a key)."""
    return captured is not None and start is not None and captured.before(start)
