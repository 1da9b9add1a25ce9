"""Marker tracking over frames: search near last frame's markers, pose each marker, angles.

Speed comes from detecting in small crops around where markers were in the previous
frame (each crop grown by the marker's size and its last motion) instead of the whole
image. The whole frame is searched again every ``redetect_every`` frames, and at once
when a marker seen in the previous frame is not found in its crop, so markers that
appear are picked up within ``redetect_every`` frames and lost ones are searched for
immediately.

Each detected marker gets both IPPE poses; the ambiguity is resolved with the marker's
previous pose, else the pose predicted from a detected parent or child segment at the
rig's rest angles (:mod:`puppetcap.capture.ippe`). Continuous input may be smoothed with
a One Euro filter per marker (:mod:`puppetcap.capture.filters`).

Joint angles: ``camera_from_segment = camera_from_marker @ inverse(segment_from_marker)``
and the rig's joint-angle layout (:mod:`puppetcap.rig.kinematics`); a joint is known when
its segment's and its parent's markers are both seen (the root when its own marker is).
Unknown joints are NaN with state ``"missing"``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from puppetcap.capture.camera import CameraModel
from puppetcap.capture.detect import MarkerDetection, MarkerDetector, as_gray
from puppetcap.capture.filters import PoseFilter
from puppetcap.capture.ippe import MarkerPose, choose_marker_pose, marker_pose_candidates
from puppetcap.rig.kinematics import (
    invert_transform,
    joint_angles_from_rotations,
    joint_rotations_from_poses,
)
from puppetcap.rig.model import Rig

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class MarkerObservation:
    """A detected marker with its chosen pose.

    Attributes
    ----------
    detection : MarkerDetection
    segment : int
        Rig segment carrying the marker.
    pose : MarkerPose
        ``camera_from_marker`` (after smoothing, if any) and reprojection error.
    ambiguous : bool
        True when the two IPPE solutions fitted about equally well.
    """

    detection: MarkerDetection
    segment: int
    pose: MarkerPose
    ambiguous: bool


@dataclass(eq=False)
class TrackedFrame:
    """One frame's tracking result.

    Attributes
    ----------
    index : int
    observations : list of MarkerObservation
    joint_angles : ndarray, shape (n_segments, 3), radians
        NaN where unknown.
    states : list of str
        Per segment: ``"tracked"`` or ``"missing"``.
    full_search : bool
        Whether the whole image was searched this frame.
    """

    index: int
    observations: list[MarkerObservation]
    joint_angles: FloatArray
    states: list[str] = field(default_factory=list)
    full_search: bool = False

    def camera_from_segment(self, rig: Rig) -> FloatArray:
        """Segment poses, shape (n_segments, 4, 4), NaN where the marker was not seen."""
        out = np.full((rig.n_segments, 4, 4), np.nan)
        for obs in self.observations:
            seg = rig.segments[obs.segment]
            out[obs.segment] = obs.pose.camera_from_marker @ invert_transform(
                seg.segment_from_marker
            )
        return out


class MarkerTracker:
    """Track a rig's markers through a frame sequence.

    Parameters
    ----------
    rig : Rig
    camera : CameraModel
    redetect_every : int
        Search the whole frame at least this often (frames).
    smooth : bool
        One Euro filter marker poses (continuous input); False for keyframes.
    fps : float
        Frame rate, for the filter.
    """

    def __init__(
        self,
        rig: Rig,
        camera: CameraModel,
        *,
        redetect_every: int = 15,
        smooth: bool = False,
        fps: float = 30.0,
    ) -> None:
        self.rig = rig
        self.camera = camera
        self.redetect_every = max(1, int(redetect_every))
        self.smooth = smooth
        self.fps = fps
        self.detector = MarkerDetector(rig.marker_dictionary, refine="edges")
        self._previous: dict[int, MarkerDetection] = {}
        self._velocity: dict[int, FloatArray] = {}
        self._previous_pose: dict[int, FloatArray] = {}
        self._filters: dict[int, PoseFilter] = {}
        self._since_full = 0
        self._index = 0
        self._wanted = set(rig.marker_ids)

    def reset(self) -> None:
        """Forget all history (next frame is searched in full)."""
        self._previous.clear()
        self._velocity.clear()
        self._previous_pose.clear()
        self._filters.clear()
        self._since_full = 0

    def _search_windows(self, width: int, height: int) -> list[tuple[int, int, int, int]]:
        boxes = []
        for marker_id, det in self._previous.items():
            velocity = self._velocity.get(marker_id, np.zeros(2))
            corners = det.corners + velocity
            grow = 0.6 * det.side_px + 4.0 + float(np.abs(velocity).max())
            x0, y0 = corners.min(axis=0) - grow
            x1, y1 = corners.max(axis=0) + grow
            boxes.append([max(int(x0), 0), max(int(y0), 0), min(int(x1) + 1, width),
                          min(int(y1) + 1, height)])
        merged: list[list[int]] = []
        for box in sorted(boxes):
            for other in merged:
                if box[0] <= other[2] and other[0] <= box[2] and box[1] <= other[3] and other[1] <= box[3]:
                    other[0], other[1] = min(other[0], box[0]), min(other[1], box[1])
                    other[2], other[3] = max(other[2], box[2]), max(other[3], box[3])
                    break
            else:
                merged.append(list(box))
        return [(a, b, c, d) for a, b, c, d in merged if c - a > 8 and d - b > 8]

    def _detect(self, gray: NDArray[np.uint8]) -> tuple[list[MarkerDetection], bool]:
        height, width = gray.shape
        full = not self._previous or self._since_full >= self.redetect_every - 1
        found: dict[int, MarkerDetection] = {}
        if not full:
            for x0, y0, x1, y1 in self._search_windows(width, height):
                for det in self.detector.detect(gray[y0:y1, x0:x1], offset=(x0, y0)):
                    if det.marker_id in self._wanted:
                        found.setdefault(det.marker_id, det)
            if any(marker_id not in found for marker_id in self._previous):
                full = True
        if full:
            found = {}
            for det in self.detector.detect(gray):
                if det.marker_id in self._wanted:
                    found.setdefault(det.marker_id, det)
            self._since_full = 0
        else:
            self._since_full += 1
        return sorted(found.values(), key=lambda d: d.marker_id), full

    def _reference_rotation(
        self, segment: int, chosen: dict[int, FloatArray]
    ) -> FloatArray | None:
        marker_id = self.rig.segments[segment].marker_id
        if marker_id in self._previous_pose:
            return self._previous_pose[marker_id][:3, :3]
        rig = self.rig
        neighbours = [rig.segments[segment].parent, *rig.children(segment)]
        for other in neighbours:
            if other < 0 or other not in chosen:
                continue
            other_seg = rig.segments[other]
            camera_from_other = chosen[other] @ invert_transform(other_seg.segment_from_marker)
            predicted = camera_from_other[:3, :3] @ rig.segments[segment].segment_from_marker[:3, :3]
            return predicted
        return None

    def process(self, image: NDArray[np.uint8]) -> TrackedFrame:
        """Track one frame (BGR or grey)."""
        gray = as_gray(image)
        detections, full = self._detect(gray)
        rig = self.rig
        candidates: dict[int, list[MarkerPose]] = {}
        for det in detections:
            segment = rig.segment_of_marker(det.marker_id)
            if segment is None:
                continue
            size = rig.segments[segment].marker_size
            candidates[segment] = marker_pose_candidates(det.corners, self.camera, size)
        chosen: dict[int, FloatArray] = {}
        from puppetcap.capture.ippe import is_ambiguous

        order = sorted(candidates, key=lambda s: (is_ambiguous(candidates[s]), s))
        result: dict[int, tuple[MarkerPose, bool]] = {}
        for segment in order:
            options = candidates[segment]
            pose = choose_marker_pose(options, self._reference_rotation(segment, chosen))
            chosen[segment] = pose.camera_from_marker
            result[segment] = (pose, is_ambiguous(options))
        observations = []
        by_segment = {rig.segment_of_marker(d.marker_id): d for d in detections}
        new_previous: dict[int, MarkerDetection] = {}
        for segment in sorted(result):
            pose, ambiguous = result[segment]
            det = by_segment[segment]
            assert det is not None
            marker_id = det.marker_id
            transform = pose.camera_from_marker
            if self.smooth:
                filt = self._filters.setdefault(marker_id, PoseFilter())
                transform = filt(transform, 1.0 / self.fps)
            self._previous_pose[marker_id] = pose.camera_from_marker
            if marker_id in self._previous:
                self._velocity[marker_id] = det.centre - self._previous[marker_id].centre
            new_previous[marker_id] = det
            observations.append(
                MarkerObservation(det, segment, MarkerPose(transform, pose.reprojection_error),
                                  ambiguous)
            )
        for marker_id in set(self._previous_pose) - set(new_previous):
            self._previous_pose.pop(marker_id, None)
            self._velocity.pop(marker_id, None)
            if marker_id in self._filters:
                self._filters[marker_id].reset()
        self._previous = new_previous
        frame = TrackedFrame(self._index, observations, np.empty((0, 3)), full_search=full)
        frame.joint_angles = joint_angles_from_observations(rig, frame)
        frame.states = ["missing" if np.isnan(a).any() else "tracked" for a in frame.joint_angles]
        self._index += 1
        return frame


def joint_angles_from_observations(rig: Rig, frame: TrackedFrame) -> FloatArray:
    """Joint angles (rig layout, root relative to the camera) from one frame's markers.

    Returns
    -------
    ndarray, shape (n_segments, 3), radians
        NaN for joints whose segment or parent segment marker was not seen.
    """
    poses = frame.camera_from_segment(rig)
    return joint_angles_from_rotations(rig, joint_rotations_from_poses(rig, poses))
