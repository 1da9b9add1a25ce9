"""Marker tracking over frames: search near last frame's markers, pose each marker, angles.

Speed comes from detecting in small crops around where markers were in the previous
frame (each crop grown by the marker's size and its last motion, shrunk so the marker is
about :data:`SEARCH_SIDE_PX` a side, all crops tiled into one small image for a single
detector call, corners refined at full resolution with ``cv2.cornerSubPix``) instead of
the whole image. The whole frame is searched again
every ``redetect_every`` frames (every :data:`REDETECT_WHILE_MISSING` frames while some
of the rig's markers are not tracked), and at once when a marker seen in the previous
frame is not found in its crop, so markers that appear are picked up within
``redetect_every`` frames and lost ones are searched for immediately.

Each detected marker gets both IPPE poses (:mod:`puppetcap.capture.ippe`). When their
reprojection errors do not decide, the rig does: a segment's joint placed by its own
marker must meet the joint placed by its parent's (and its children's) marker, and a
flipped solution misses it by centimetres. Markers with no decided neighbour fall back to
the pose closest to their previous frame's. Continuous input may be smoothed with
a One Euro filter per marker (:mod:`puppetcap.capture.filters`).

Joint angles and states come from the pose stage, which also recovers joints whose
markers are hidden: :class:`puppetcap.pose.tracker.PoseTracker` for continuous input,
:func:`puppetcap.pose.solve_pose` per frame for keyframes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from puppetcap.capture.camera import CameraModel
from puppetcap.capture.detect import (
    MarkerDetection,
    MarkerDetector,
    as_gray,
    tracking_parameters,
)
from puppetcap.capture.dictionaries import get_dictionary
from puppetcap.capture.filters import PoseFilter
from puppetcap.capture.ippe import (
    MarkerPose,
    choose_marker_pose,
    is_ambiguous,
    marker_object_points,
    marker_pose_candidates,
)
from puppetcap.pose import PoseFrame, solve_pose
from puppetcap.pose.tracker import PoseTracker
from puppetcap.rig.kinematics import invert_transform
from puppetcap.rig.model import Rig

FloatArray = NDArray[np.float64]

#: Two IPPE hypotheses whose joint gaps differ by less than this (metres) are not told
#: apart by the rig; the previous frame decides.
JOINT_GAP_DECISIVE_M = 0.004

#: While some of the rig's markers are not being tracked, search the whole frame at
#: least this often (frames); in between, the crops also cover where the pose stage
#: expects the missing markers, so a marker that reappears there is picked up at once.
REDETECT_WHILE_MISSING = 3

#: Crops are shrunk so the marker is about this many pixels a side before detection.
SEARCH_SIDE_PX = 28.0
_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.01)


def refine_corners_subpix(gray: NDArray[Any], corners: FloatArray) -> FloatArray:
    """OpenCV ``cornerSubPix`` on a marker's corners, window scaled to the marker."""
    side = float(np.linalg.norm(corners - np.roll(corners, -1, axis=0), axis=1).min())
    half = int(np.clip(side / 8, 2, 6))
    points = np.asarray(corners, np.float32).reshape(-1, 1, 2).copy()
    cv2.cornerSubPix(gray, points, (half, half), (-1, -1), _SUBPIX_CRITERIA)
    return points.reshape(4, 2).astype(np.float64)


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
    full_search : bool
        Whether the whole image was searched this frame.
    pose : PoseFrame or None
        The pose stage's result (:func:`puppetcap.pose.solve_pose`): segment poses, joint
        angles (radians, NaN where unknown) and joint states.
    """

    index: int
    observations: list[MarkerObservation]
    full_search: bool = False
    pose: PoseFrame | None = None

    @property
    def joint_angles(self) -> FloatArray:
        """Joint angles, shape (n_segments, 3), radians; NaN where unknown."""
        if self.pose is None:
            raise ValueError("frame has no pose")
        return self.pose.angles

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
    use_prior : bool
        Solve poses with the pose stage's :class:`~puppetcap.pose.tracker.PoseTracker`
        (continuous input: recent frames predict hidden joints); False solves every frame
        on its own with :func:`~puppetcap.pose.solve_pose` (keyframes).
    """

    def __init__(
        self,
        rig: Rig,
        camera: CameraModel,
        *,
        redetect_every: int = 15,
        smooth: bool = False,
        fps: float = 30.0,
        use_prior: bool = True,
    ) -> None:
        self.rig = rig
        self.use_prior = use_prior
        self._pose_tracker = PoseTracker(rig)
        self._last_pose: PoseFrame | None = None
        self.camera = camera
        self.redetect_every = max(1, int(redetect_every))
        self.smooth = smooth
        self.fps = fps
        self.detector = MarkerDetector(
            rig.marker_dictionary, refine="none", parameters=tracking_parameters()
        )
        self._previous: dict[int, MarkerDetection] = {}
        self._velocity: dict[int, FloatArray] = {}
        self._previous_pose: dict[int, FloatArray] = {}
        self._filters: dict[int, PoseFilter] = {}
        self._since_full = 0
        self._index = 0
        self._wanted = set(rig.marker_ids)
        self._mosaic_parameters = tracking_parameters()
        self._mosaic_parameters.adaptiveThreshWinSizeMax = 17
        self._mosaic = cv2.aruco.ArucoDetector(
            get_dictionary(rig.marker_dictionary), self._mosaic_parameters
        )
        self._segment_from_marker_inv = [
            invert_transform(seg.segment_from_marker) for seg in rig.segments
        ]
        self._children = [rig.children(s) for s in range(rig.n_segments)]

    def reset(self) -> None:
        """Forget all history (next frame is searched in full)."""
        self._previous.clear()
        self._velocity.clear()
        self._previous_pose.clear()
        self._filters.clear()
        self._since_full = 0
        self._pose_tracker.reset()
        self._last_pose = None

    def _search_window(
        self, det: MarkerDetection, velocity: FloatArray, width: int, height: int
    ) -> tuple[int, int, int, int]:
        corners = det.corners + velocity
        grow = 0.5 * det.side_px + 8.0 + float(np.abs(velocity).max())
        x0, y0 = corners.min(axis=0) - grow
        x1, y1 = corners.max(axis=0) + grow
        return (max(int(x0), 0), max(int(y0), 0), min(int(x1) + 1, width), min(int(y1) + 1, height))

    def _detect_near_all(self, gray: NDArray[Any]) -> dict[int, MarkerDetection] | None:
        """Look for every tracked marker near its predicted place, in one detector call.

        Each crop is shrunk so its marker is about :data:`SEARCH_SIDE_PX` a side and the
        crops are tiled side by side on a grey canvas (one OpenCV call instead of one per
        marker). A detection counts only for the marker its tile was cut for; corners are
        mapped back and refined with ``cornerSubPix`` at full resolution. Returns None as
        soon as a tracked marker is missing (the caller then searches the whole frame).
        """
        height, width = gray.shape
        tiles = []
        required = set(self._previous)
        places_to_look = dict(self._previous)
        places_to_look.update(
            {k: v for k, v in self._expected_missing(width, height).items() if k not in required}
        )
        for marker_id, previous in places_to_look.items():
            velocity = self._velocity.get(marker_id, np.zeros(2))
            x0, y0, x1, y1 = self._search_window(previous, velocity, width, height)
            if x1 - x0 < 8 or y1 - y0 < 8:
                if marker_id in required:
                    return None
                continue
            crop = gray[y0:y1, x0:x1]
            scale = min(1.0, SEARCH_SIDE_PX / max(previous.side_px, 1.0))
            if scale < 1.0:
                crop = cv2.resize(crop, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
            tiles.append((marker_id, crop, scale, x0, y0))
        gap = 6
        canvas_h = max(t[1].shape[0] for t in tiles) + 2 * gap
        canvas_w = sum(t[1].shape[1] + gap for t in tiles) + gap
        canvas = np.full((canvas_h, canvas_w), 128, np.uint8)
        places = []
        x = gap
        for _, crop, _, _, _ in tiles:
            canvas[gap : gap + crop.shape[0], x : x + crop.shape[1]] = crop
            places.append(x)
            x += crop.shape[1] + gap
        found: dict[int, MarkerDetection] = {}
        params = self._mosaic_parameters
        params.minMarkerPerimeterRate = 2.0 * SEARCH_SIDE_PX / max(canvas.shape)
        self._mosaic.setDetectorParameters(params)
        quads, ids, _ = self._mosaic.detectMarkers(canvas)
        detections = []
        if ids is not None:
            detections = [
                MarkerDetection(int(i), q.reshape(4, 2).astype(np.float64))
                for i, q in zip(ids.ravel(), quads, strict=True)
            ]
        for (marker_id, crop, scale, x0, y0), left in zip(tiles, places, strict=True):
            for det in detections:
                cx, cy = det.centre
                inside = left <= cx < left + crop.shape[1] and gap <= cy < gap + crop.shape[0]
                if det.marker_id != marker_id or not inside:
                    continue
                local = det.corners - np.array([left, gap], dtype=np.float64)
                corners = (local + 0.5) / scale - 0.5 + np.array([x0, y0], dtype=np.float64)
                found[marker_id] = MarkerDetection(marker_id, refine_corners_subpix(gray, corners))
                break
            else:
                if marker_id in required:
                    return None
        return found

    def _expected_missing(self, width: int, height: int) -> dict[int, MarkerDetection]:
        """Where the pose stage expects markers not tracked last frame (projected corners).

        Uses the last frame's segment poses (seen, inferred or predicted); markers that would
        be out of view, turned away or smaller than 10 px are left out.
        """
        pose = self._last_pose
        out: dict[int, MarkerDetection] = {}
        if pose is None:
            return out
        for s, seg in enumerate(self.rig.segments):
            if seg.marker_id in self._previous or not np.all(
                np.isfinite(pose.camera_from_segment[s])
            ):
                continue
            camera_from_marker = pose.camera_from_segment[s] @ seg.segment_from_marker
            toward = -camera_from_marker[:3, 3]
            depth = camera_from_marker[2, 3]
            if depth < 0.02 or camera_from_marker[:3, 2] @ toward < 0.2 * np.linalg.norm(toward):
                continue
            obj = marker_object_points(seg.marker_size)
            pixels, _ = cv2.projectPoints(
                obj,
                cv2.Rodrigues(camera_from_marker[:3, :3])[0],
                camera_from_marker[:3, 3],
                self.camera.camera_matrix,
                self.camera.distortion,
            )
            corners = pixels.reshape(4, 2).astype(np.float64)
            inside = (corners >= 0).all() and (corners[:, 0] < width).all()
            if inside and (corners[:, 1] < height).all():
                det = MarkerDetection(seg.marker_id, corners)
                if det.side_px >= 10:
                    out[seg.marker_id] = det
        return out

    def _detect(self, gray: NDArray[Any]) -> tuple[list[MarkerDetection], bool]:
        period = self.redetect_every
        if len(self._previous) < len(self._wanted):
            period = min(period, REDETECT_WHILE_MISSING)
        full = not self._previous or self._since_full >= period - 1
        found: dict[int, MarkerDetection] = {}
        if not full:
            near = self._detect_near_all(gray)
            if near is None:
                full = True
            else:
                found = near
        if full:
            found = {}
            for det in self.detector.detect(gray):
                if det.marker_id in self._wanted and det.marker_id not in found:
                    found[det.marker_id] = MarkerDetection(
                        det.marker_id, refine_corners_subpix(gray, det.corners)
                    )
            self._since_full = 0
        else:
            self._since_full += 1
        return sorted(found.values(), key=lambda d: d.marker_id), full

    def _segment_options(
        self, candidates: dict[int, list[MarkerPose]]
    ) -> dict[int, list[FloatArray]]:
        """``camera_from_segment`` of every hypothesis of every seen marker."""
        return {
            segment: [h.camera_from_marker @ self._segment_from_marker_inv[segment] for h in hyps]
            for segment, hyps in candidates.items()
        }

    def _pair_gap(
        self, camera_from_parent: FloatArray, child: int, camera_from_child: FloatArray
    ) -> float:
        """Distance (metres) between a child's joint placed by its marker and by its parent's."""
        joint = camera_from_parent[:3, :3] @ self.rig.segments[child].position
        return float(np.linalg.norm(joint + camera_from_parent[:3, 3] - camera_from_child[:3, 3]))

    def _joint_gap(
        self, segment: int, camera_from_segment: FloatArray, options: dict[int, list[FloatArray]]
    ) -> float:
        """Mean distance (metres) between joints placed by this segment pose and by neighbours.

        A segment's joint seen from its own marker must coincide with the joint its parent's
        marker places (``camera_from_parent @ segment.position``), likewise for its
        children; a flipped IPPE solution moves the joint by centimetres. ``options`` holds
        each neighbour's ``camera_from_segment``: the chosen one, or both hypotheses while
        it is undecided (the better fitting one counts).
        """
        gaps = []
        parent = self.rig.segments[segment].parent
        if parent >= 0 and parent in options:
            gaps.append(
                min(self._pair_gap(p, segment, camera_from_segment) for p in options[parent])
            )
        for child in self._children[segment]:
            if child in options:
                gaps.append(
                    min(self._pair_gap(camera_from_segment, child, c) for c in options[child])
                )
        return float(np.mean(gaps)) if gaps else float("nan")

    def _choose_poses(
        self, candidates: dict[int, list[MarkerPose]]
    ) -> dict[int, tuple[MarkerPose, bool]]:
        """Resolve each marker's IPPE ambiguity: errors, then rig joints, then last frame."""
        segment_poses = self._segment_options(candidates)
        options: dict[int, list[FloatArray]] = {}
        result: dict[int, tuple[MarkerPose, bool]] = {}
        pending = []
        for segment, hypotheses in candidates.items():
            if is_ambiguous(hypotheses):
                pending.append(segment)
                options[segment] = segment_poses[segment][:2]
            else:
                options[segment] = segment_poses[segment][:1]
                result[segment] = (hypotheses[0], False)
        for _ in range(3):
            still = []
            for segment in pending:
                gaps = [
                    self._joint_gap(segment, pose, options) for pose in segment_poses[segment][:2]
                ]
                if np.isnan(gaps).any() or abs(gaps[0] - gaps[1]) < JOINT_GAP_DECISIVE_M:
                    still.append(segment)
                    continue
                best = int(np.argmin(gaps))
                options[segment] = [segment_poses[segment][best]]
                result[segment] = (candidates[segment][best], True)
            if len(still) == len(pending):
                break
            pending = still
        for segment in pending:
            marker_id = self.rig.segments[segment].marker_id
            previous = self._previous_pose.get(marker_id)
            reference = previous[:3, :3] if previous is not None else None
            result[segment] = (choose_marker_pose(candidates[segment], reference), True)
        return result

    def process(self, image: NDArray[Any]) -> TrackedFrame:
        """Track one frame (BGR or grey)."""
        gray = as_gray(image)
        detections, full = self._detect(gray)
        rig = self.rig
        candidates: dict[int, list[MarkerPose]] = {}
        by_segment: dict[int, MarkerDetection] = {}
        for det in detections:
            segment = rig.segment_of_marker(det.marker_id)
            if segment is None:
                continue
            size = rig.segments[segment].marker_size
            candidates[segment] = marker_pose_candidates(det.corners, self.camera, size)
            by_segment[segment] = det
        result = self._choose_poses(candidates)
        observations = []
        new_previous: dict[int, MarkerDetection] = {}
        for segment in sorted(result):
            pose, ambiguous = result[segment]
            det = by_segment[segment]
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
                MarkerObservation(
                    det, segment, MarkerPose(transform, pose.reprojection_error), ambiguous
                )
            )
        for marker_id in set(self._previous_pose) - set(new_previous):
            self._previous_pose.pop(marker_id, None)
            self._velocity.pop(marker_id, None)
            if marker_id in self._filters:
                self._filters[marker_id].reset()
        self._previous = new_previous
        frame = TrackedFrame(self._index, observations, full_search=full)
        markers = {o.detection.marker_id: o.pose.camera_from_marker for o in observations}
        if self.use_prior:
            frame.pose = self._pose_tracker.update(markers)
        else:
            frame.pose = solve_pose(rig, markers)
        self._last_pose = frame.pose
        self._index += 1
        return frame
