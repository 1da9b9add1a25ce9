"""Marker tracking over frames: search near last frame's markers, pose each marker, angles.

Speed comes from detecting in small crops around where markers were in the previous
frame (each crop grown by the marker's size and its last motion, shrunk so the marker is
about :data:`SEARCH_SIDE_PX` a side, all crops tiled into one small image for a single
detector call) instead of the whole image. A marker the tiled search misses is looked
for again in a wider crop with OpenCV's three threshold windows, then with the lighting
divided out (small markers seen at a grazing angle are often read with the 3 px window
only). The whole frame is searched again every ``redetect_every`` frames (every
:data:`REDETECT_WHILE_MISSING` frames while some of the rig's markers are not tracked),
and at once when a marker tracked for a while is lost from its crop; one lost again soon
after a whole-frame search (a marker that flickers in and out, as a side camera's
oblique markers do) is looked for at its last place until the next one. A frame whose
crops gave a marker corners no square fits (:data:`SUSPECT_REPROJECTION_PX`) is searched
in full too. Once the pose stage has told the tracker where the segments are
(:meth:`MarkerTracker.expect_segments`), "not tracked" means expected to show (in view,
facing the camera) but not found, or on a segment the pose stage cannot place: a
multi-face rig always has faces turned away, and searching the whole frame for them
every third frame cost more than all the rest. When a whole-frame search misses markers
it is repeated with the lighting divided out (:func:`illumination_normalised`: a hard
shadow edge across a marker makes OpenCV misread its bits, ``docs/measurements.md``):
over the whole frame without an expectation or for a marker the pose stage cannot
place, else only in the crops where it expects the missing markers
(``docs/multiview.md`` has the timings).

A marker tracked last frame that no detector pass finds (crops or whole frame) is
followed by its pattern (:func:`~puppetcap.capture.template_fit.follow_marker_by_template`):
a fast limb's marker is smeared by the exposure until the detector can no longer read its
code, but the marker's pattern, smeared along its last motion, still correlates with it.
It is looked for near last frame's corners moved by their motion (if it moved at least
:data:`FOLLOW_MIN_SPEED_PX` a frame: a slow marker the detector misses is not smeared),
and kept at a correlation of at least 0.9, for at most :data:`FOLLOW_MAX_FRAMES` frames
in a row; while followed, it skips the detector's second look. With the pose stage's
prediction for the next frame (:meth:`MarkerTracker.expect_segments`), the marker is also
looked for where that prediction projects it, and the fit with the higher correlation is
kept; a fast marker lost for up to :data:`FOLLOW_REACQUIRE_FRAMES` frames is looked for
so too. Followed corners are the marker in the middle of the exposure, as the detector's
are on a blurred marker (``docs/multiview.md``, "Following blurred markers").

Detected corners are refined at full resolution by line fits to each marker's
four outer edges (followed ones keep their alignment), all markers of the frame in one
compiled call
(:func:`puppetcap.capture.detect.refine_corners_by_edges_batch`, two passes). This
replaced ``cv2.cornerSubPix`` (still available as ``corner_refinement="subpix"``), whose
windows pick up neighbouring structure on markers seen nearly face-on (the pelvis of a
puppet facing the camera) and turned them 10-17 degrees; the comparison and its cost are in
``docs/measurements.md``.

Each detected marker gets both IPPE poses, all markers of a frame in one vectorised call
(:func:`puppetcap.capture.ippe.marker_pose_candidates_batch`). The choice between them is
made jointly for all markers of the frame (exactly, by dynamic programming over the rig's
tree), for every marker whether or not its errors look decisive, minimising a sum of
squared, noise-scaled terms:

- reprojection: each hypothesis' corner residuals at :data:`CORNER_SIGMA_PX`;
- rig consistency: for every joint whose two markers are seen, the distance between the
  joint placed by the parent's marker and by the child's marker, at
  :data:`JOINT_GAP_SIGMA_M` (a flipped solution misses it by centimetres);
- temporal consistency: the rotation from the marker's own chosen pose in the previous
  frame (if it was seen there), at :data:`TEMPORAL_SIGMA_RAD`;
- joint limits: for every joint whose two markers are seen and which has limits, how far
  the ``parent_from_child`` rotation of each pair of hypotheses lies outside them (hinge
  angle, or the Euler YXZ angles of a 3-DOF joint), at :data:`LIMIT_SIGMA_RAD` (a flipped
  solution often bends an elbow backwards; :func:`joint_limit_excess`, all joints of the
  frame in one vectorised call).

(Two other terms were tried and made the choice worse: ``docs/measurements.md``.)

The chosen poses are then refined together, held to the rig's joints
(:mod:`puppetcap.capture.rig_refine`, ``rig_refinement=True``): a marker's tilt is the least
certain part of its pose, and the joints it shares with its seen neighbours fix much of it
(``docs/multiview.md``, "Rig-held refinement").

A segment may carry several markers (a multi-face rig): the choice's tree then has one
node per seen marker; a segment's first seen marker hangs from its parent segment's first
seen marker as above, its other seen markers hang from that first one by a rigid edge
(the two markers' estimates of the segment's origin at :data:`JOINT_GAP_SIGMA_M`, of its
rotation at :data:`RIGID_SIGMA_RAD`).

Continuous input may be smoothed with a One Euro filter per marker
(:class:`puppetcap.capture.filters.PoseFilterBank`).

This module stops at the markers: each frame gives a :class:`MarkerFrame` of
:class:`TrackedMarker` (``camera_from_marker`` per seen marker). Joint angles and states are
the pose stage's; :class:`puppetcap.pipeline.PuppetPipeline` runs both in turn.

Every call of :meth:`MarkerTracker.process` adds its stage times (seconds) to
:attr:`MarkerTracker.stage_seconds`: ``detect`` (search and corner refinement), ``ippe``
(both poses and the choice), ``filter``.
"""

from __future__ import annotations

import time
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
    refine_corners_by_edges_batch,
    tracking_parameters,
)
from puppetcap.capture.dictionaries import get_dictionary
from puppetcap.capture.errors import CaptureError
from puppetcap.capture.filters import PoseFilterBank
from puppetcap.capture.ippe import (
    DECISIVE_ERROR_PX,
    DECISIVE_RATIO,
    MarkerPose,
    marker_object_points,
    marker_pose_candidates_batch,
)
from puppetcap.capture.rig_refine import RigEdges, refine_marker_poses
from puppetcap.capture.template_fit import follow_marker_by_template
from puppetcap.rig.kinematics import invert_transform
from puppetcap.rig.model import Rig

FloatArray = NDArray[np.float64]

#: Corner noise (pixels, 1 sigma) that scales the reprojection term of the IPPE choice.
CORNER_SIGMA_PX = 0.2
#: Joint placement disagreement (metres, 1 sigma) between a parent's and a child's marker.
JOINT_GAP_SIGMA_M = 0.006
#: Joint gap (metres, 1 sigma) of the rig-held refinement of the chosen poses
#: (:mod:`puppetcap.capture.rig_refine`).
REFINE_GAP_SIGMA_M = 0.003
#: Rotation of a marker from its own chosen pose in the previous frame (radians, 1 sigma).
TEMPORAL_SIGMA_RAD = 0.35
#: Excess of a joint's angles over its limits (radians, 1 sigma).
LIMIT_SIGMA_RAD = 0.15
#: Disagreement of two markers of one segment on the segment's rotation (radians, 1 sigma).
RIGID_SIGMA_RAD = 0.1

#: While some of the rig's markers are not being tracked, search the whole frame at
#: least this often (frames); in between, the crops also cover where the pose stage
#: expects the missing markers, so a marker that reappears there is picked up at once.
REDETECT_WHILE_MISSING = 3

#: A marker found in a crop whose best pose reprojects its corners worse than this
#: (pixels, RMS; and worse than 3 times its error in the previous frame) has corners no
#: square fits: the frame is searched in full instead.
SUSPECT_REPROJECTION_PX = 1.0

#: A marker tracked last frame that no detector pass finds is followed by aligning its
#: pattern near its predicted place (:func:`~puppetcap.capture.template_fit.
#: follow_marker_by_template`: a motion-blurred marker) for at most this many frames in a
#: row; then the detector must find it again.
FOLLOW_MAX_FRAMES = 8
#: Only a marker moving at least this fast (pixels a frame) is followed: one the detector
#: misses while it moves slowly is covered, turned away or too small, not smeared, and
#: following its pattern there gave corners 1-1.5 px off on a 17 px side (a side camera's
#: oblique thigh, dance 60_01 at seed 3 with 2 hidden), enough to tilt the pose stage's
#: inferred pelvis by 40-90 degrees (joint error p95 9.1 -> 59 deg; at 1 px a frame, 11.4).
FOLLOW_MIN_SPEED_PX = 2.0
#: A marker lost for at most this many frames (after moving at least
#: :data:`FOLLOW_MIN_SPEED_PX` a frame) is looked for by its pattern too, where the pose
#: stage's prediction puts it (:meth:`MarkerTracker.expect_segments`); within
#: :data:`FOLLOW_EXTRAPOLATE_FRAMES`, also where its last corners moved on by their motion
#: put it.
FOLLOW_REACQUIRE_FRAMES = 10
#: See :data:`FOLLOW_REACQUIRE_FRAMES`.
FOLLOW_EXTRAPOLATE_FRAMES = 2

#: A followed marker's pattern is smeared by this fraction of its last motion per frame.
#: The exposure is not known; on the studio's half-frame exposure a whole frame's smear
#: posed followed markers best (median rotation error 4.5 deg on the swinging arms of
#: ``tests/test_follow.py``; 7.5 with a half frame's smear, or with the better of both
#: chosen by NCC).
FOLLOW_SMEAR_FRACTION = 1.0

#: Crops are shrunk so the marker is about this many pixels a side before detection.
SEARCH_SIDE_PX = 28.0
#: The tiled crops are thresholded once, with this adaptive window (pixels): the markers
#: there are all about :data:`SEARCH_SIDE_PX` a side, so OpenCV's default scan over
#: window sizes (3 to 23) only costs time.
MOSAIC_THRESHOLD_WINDOW_PX = 13
#: Scale (pixels, Gaussian sigma) of the lighting divided out for the second full-frame
#: search: a few marker cells, so a shadow edge across a marker is flattened but the
#: marker's own black and white are kept.
ILLUMINATION_SIGMA_PX = 8.0
_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.01)
_TILE_GAP = 6


def _side_lengths(corners: FloatArray) -> FloatArray:
    """Side lengths, shape (n, 4), pixels, of quads ``corners`` (n, 4, 2)."""
    return np.linalg.norm(corners - np.roll(corners, -1, axis=1), axis=2)


def illumination_normalised(gray: NDArray[Any]) -> NDArray[np.uint8]:
    """``gray`` divided by its Gaussian blur (:data:`ILLUMINATION_SIGMA_PX`), mid-grey 128.

    Parameters
    ----------
    gray : ndarray, shape (height, width), uint8

    Returns
    -------
    ndarray, shape (height, width), uint8
    """
    image = gray.astype(np.float32)
    lighting = cv2.GaussianBlur(image, (0, 0), ILLUMINATION_SIGMA_PX)
    return np.clip(image / np.maximum(lighting, 1.0) * 128.0, 0, 255).astype(np.uint8)


def refine_corners_subpix(gray: NDArray[Any], corners: FloatArray) -> FloatArray:
    """OpenCV ``cornerSubPix`` on markers' corners, each window scaled to its marker.

    Parameters
    ----------
    gray : ndarray, shape (height, width), uint8
    corners : ndarray, shape (4, 2) or (n, 4, 2), pixels

    Returns
    -------
    ndarray, same shape as ``corners``, pixels
        One ``cornerSubPix`` call per distinct window size.
    """
    corners = np.asarray(corners, np.float64)
    quads = corners.reshape(-1, 4, 2)
    halves = np.clip(_side_lengths(quads).min(axis=1) / 8, 2, 6).astype(int)
    out = np.empty_like(quads)
    for half in np.unique(halves):
        rows = np.flatnonzero(halves == half)
        points = quads[rows].astype(np.float32).reshape(-1, 1, 2)
        cv2.cornerSubPix(gray, points, (int(half), int(half)), (-1, -1), _SUBPIX_CRITERIA)
        out[rows] = points.reshape(-1, 4, 2)
    return out.reshape(corners.shape)


@dataclass(frozen=True, eq=False)
class TrackedMarker:
    """A detected marker with its chosen pose.

    Attributes
    ----------
    detection : MarkerDetection
    segment : int
        Rig segment carrying the marker.
    pose : MarkerPose
        ``camera_from_marker`` (after smoothing, if any) and reprojection error.
    ambiguous : bool
        True when the two IPPE solutions' reprojection errors did not decide on their own.
    unsmoothed : ndarray, shape (4, 4), metres, or None
        ``camera_from_marker`` of this frame alone, before smoothing (None: not smoothed,
        ``pose`` is it). Calibrations want it: a filter's lag differs between markers.
    """

    detection: MarkerDetection
    segment: int
    pose: MarkerPose
    ambiguous: bool
    unsmoothed: NDArray[np.float64] | None = None


@dataclass(eq=False)
class MarkerFrame:
    """One frame's tracked markers.

    Attributes
    ----------
    index : int
        Frame number since the tracker was made (or reset).
    observations : list of TrackedMarker
        The rig's markers seen in this frame, by marker id.
    full_search : bool
        Whether the whole image was searched this frame.
    """

    index: int
    observations: list[TrackedMarker]
    full_search: bool = False

    def camera_from_marker(self) -> dict[int, FloatArray]:
        """Marker id -> ``camera_from_marker``, shape (4, 4), metres: the pose stage's input."""
        return {obs.detection.marker_id: obs.pose.camera_from_marker for obs in self.observations}

    def camera_from_segment(self, rig: Rig) -> FloatArray:
        """Segment poses, shape (n_segments, 4, 4), NaN where no marker was seen.

        From each segment's first observed marker (the pose stage fuses all of them).
        """
        out = np.full((rig.n_segments, 4, 4), np.nan)
        for obs in self.observations:
            marker = rig.marker(obs.detection.marker_id)
            if marker is None or np.isfinite(out[obs.segment, 0, 0]):
                continue
            out[obs.segment] = obs.pose.camera_from_marker @ invert_transform(
                marker.segment_from_marker
            )
        return out


def joint_limit_bounds(rig: Rig) -> tuple[FloatArray, NDArray[np.bool_], FloatArray]:
    """Every segment's joint limits in the form :func:`joint_limit_excess` takes.

    Returns
    -------
    axes : ndarray, shape (n_segments, 3)
        Hinge axes (zeros for other joints).
    is_hinge : ndarray, shape (n_segments,), bool
    bounds : ndarray, shape (n_segments, 3, 2), radians
        Lower and upper limit of the hinge angle (row 0) or of the Euler YXZ angles of a
        3-DOF joint; infinite where there is no limit.
    """
    n = rig.n_segments
    axes = np.zeros((n, 3))
    is_hinge = np.zeros(n, dtype=bool)
    bounds = np.tile(np.array([-np.inf, np.inf]), (n, 3, 1))
    for s, seg in enumerate(rig.segments):
        if seg.limits is None or seg.dof not in (1, 3):
            continue
        limits = np.asarray(seg.limits, np.float64)
        if seg.dof == 1:
            axes[s] = seg.axis
            is_hinge[s] = True
            bounds[s, 0] = limits[0]
        else:
            bounds[s] = limits[:3]
    return axes, is_hinge, bounds


def joint_limit_excess(
    parent_from_child: FloatArray,
    axes: FloatArray,
    is_hinge: NDArray[np.bool_],
    bounds: FloatArray,
) -> FloatArray:
    """How far joint rotations lie outside their joints' limits (vectorised).

    A hinge's angle is the rotation's turn about its axis (``atan2`` of the axis component
    of the rotation's skew part and the cosine in the plane normal to the axis; exact for a
    rotation about the axis); a 3-DOF joint's angles are its Euler YXZ angles.

    Parameters
    ----------
    parent_from_child : ndarray, shape (..., 3, 3)
    axes : ndarray, shape (..., 3)
        Hinge axes (ignored for 3-DOF joints).
    is_hinge : ndarray, shape (...), bool
    bounds : ndarray, shape (..., 3, 2), radians
        As :func:`joint_limit_bounds` gives them.

    Returns
    -------
    ndarray, shape (...), radians
        Root-sum-square of the excess over each limited angle; 0 inside the limits.
    """
    r = np.asarray(parent_from_child, np.float64)
    skew = np.stack(
        [r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]],
        axis=-1,
    )
    sin = 0.5 * np.einsum("...i,...i->...", axes, skew)
    along = np.einsum("...i,...ij,...j->...", axes, r, axes)
    cos = 0.5 * (np.trace(r, axis1=-2, axis2=-1) - along)
    hinge = np.arctan2(sin, cos)
    yxz = np.stack(
        [
            np.arctan2(r[..., 0, 2], r[..., 2, 2]),
            np.arcsin(np.clip(-r[..., 1, 2], -1.0, 1.0)),
            np.arctan2(r[..., 1, 0], r[..., 1, 1]),
        ],
        axis=-1,
    )
    zero = np.zeros_like(hinge)
    angles = np.where(is_hinge[..., None], np.stack([hinge, zero, zero], axis=-1), yxz)
    excess = np.maximum(np.maximum(bounds[..., 0] - angles, angles - bounds[..., 1]), 0.0)
    out: FloatArray = np.sqrt((excess**2).sum(axis=-1))
    return out


def choose_hypotheses(
    parents: NDArray[np.int64],
    unary: FloatArray,
    pair_cost: dict[tuple[int, int], FloatArray],
) -> NDArray[np.intp]:
    """Return the labelling of two-hypothesis nodes on a forest with the least total cost.

    Parameters
    ----------
    parents : ndarray, shape (n,), int
        Parent node per node, ``-1`` for roots; parents must come before their children.
    unary : ndarray, shape (n, 2)
        Cost of each node's hypothesis 0 and 1.
    pair_cost : dict
        ``(parent, child) -> ndarray, shape (2, 2)``, cost of ``(parent's, child's)``
        hypotheses, for every edge of the forest.

    Returns
    -------
    ndarray, shape (n,), int
        The chosen hypothesis (0 or 1) of every node (exact min-sum by dynamic programming).
    """
    n = len(parents)
    subtree = np.array(unary, dtype=np.float64)
    best_child: dict[int, NDArray[np.intp]] = {}
    for child in range(n - 1, -1, -1):
        parent = int(parents[child])
        if parent < 0:
            continue
        table = pair_cost[(parent, child)] + subtree[child][None, :]
        best_child[child] = np.argmin(table, axis=1)
        subtree[parent] += table.min(axis=1)
    choice = np.zeros(n, dtype=np.intp)
    for node in range(n):
        parent = int(parents[node])
        if parent < 0:
            choice[node] = int(np.argmin(subtree[node]))
        else:
            choice[node] = best_child[node][choice[parent]]
    return choice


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
    corner_refinement : {"edges", "subpix"}
        How detected corners are refined at full resolution:
        :func:`~puppetcap.capture.detect.refine_corners_by_edges_batch` (line fits to the
        markers' edges) or :func:`refine_corners_subpix` (OpenCV ``cornerSubPix``; faster,
        less accurate on markers seen face-on; see the module docstring).
    rig_refinement : bool
        Refine each frame's chosen marker poses together, held to the rig's joints
        (:func:`puppetcap.capture.rig_refine.refine_marker_poses`); False keeps each
        marker's own IPPE pose.

    Attributes
    ----------
    stage_seconds : dict of str to float
        Time spent per stage over all frames so far (``detect``, ``ippe``, ``filter``),
        seconds.
    """

    def __init__(
        self,
        rig: Rig,
        camera: CameraModel,
        *,
        redetect_every: int = 15,
        smooth: bool = False,
        fps: float = 30.0,
        corner_refinement: str = "edges",
        rig_refinement: bool = True,
    ) -> None:
        refiners = {"edges": refine_corners_by_edges_batch, "subpix": refine_corners_subpix}
        if corner_refinement not in refiners:
            raise CaptureError(
                f"corner refinement must be edges or subpix, got {corner_refinement!r}",
                token=corner_refinement,
            )
        self._refine_corners = refiners[corner_refinement]
        self.rig_refinement = rig_refinement
        self.rig = rig
        self._expected_camera_from_segment: FloatArray | None = None
        self.camera = camera
        self.redetect_every = max(1, int(redetect_every))
        self.smooth = smooth
        self.fps = fps
        self.detector = MarkerDetector(
            rig.marker_dictionary, refine="none", parameters=tracking_parameters()
        )
        self._previous: dict[int, FloatArray] = {}
        self._previous_centre: dict[int, FloatArray] = {}
        self._previous_rotation: dict[int, FloatArray] = {}
        self._previous_error: dict[int, float] = {}
        self._velocity: dict[int, FloatArray] = {}
        # one slot per marker, segment by segment (a segment's primary first)
        order = sorted(range(rig.n_markers), key=lambda k: (int(rig.marker_segments[k]), k))
        markers = [rig.markers[k] for k in order]
        self._filters = PoseFilterBank(rig.n_markers)
        self._since_full = 0
        self._index = 0
        self._wanted = set(rig.all_marker_ids)
        self._mosaic_parameters = tracking_parameters()
        self._mosaic_parameters.adaptiveThreshWinSizeMin = MOSAIC_THRESHOLD_WINDOW_PX
        self._mosaic_parameters.adaptiveThreshWinSizeMax = MOSAIC_THRESHOLD_WINDOW_PX
        self._mosaic = cv2.aruco.ArucoDetector(
            get_dictionary(rig.marker_dictionary), self._mosaic_parameters
        )
        self._retry_parameters = tracking_parameters()
        self._retry = cv2.aruco.ArucoDetector(
            get_dictionary(rig.marker_dictionary), self._retry_parameters
        )
        # markers lost from their crops since the last whole-frame search: last corners
        self._lost: dict[int, FloatArray] = {}
        # markers followed by their pattern alone: frames in a row; those of this frame
        self._followed_frames: dict[int, int] = {}
        self._followed_now: set[int] = set()
        # markers lost recently: frame last tracked, its corners and motion, frames followed
        self._recent: dict[int, tuple[int, FloatArray, FloatArray, int]] = {}
        self._predicted_camera_from_segment: FloatArray | None = None
        self._slot_of = {m.marker_id: k for k, (_, m) in enumerate(markers)}
        self._slot_segment = np.array([s for s, _ in markers], dtype=np.intp)
        self._slot_markers = [m for _, m in markers]
        self._parents = rig.parents
        self._sizes = np.array([m.size for _, m in markers])
        self._marker_from_segment = np.stack(
            [invert_transform(m.segment_from_marker) for _, m in markers]
        )
        self._joint_position = np.stack([np.asarray(seg.position, float) for seg in rig.segments])
        self._limits = joint_limit_bounds(rig)
        self._limited: NDArray[np.bool_] = np.asarray(
            np.isfinite(self._limits[2]).any(axis=(1, 2)), dtype=bool
        )
        self.stage_seconds = {"detect": 0.0, "ippe": 0.0, "filter": 0.0}

    @property
    def followed_ids(self) -> frozenset[int]:
        """Markers of the last frame found by following their pattern, not by detection."""
        return frozenset(self._followed_now)

    def reset(self) -> None:
        """Forget all history (next frame is searched in full)."""
        self._previous.clear()
        self._previous_centre.clear()
        self._previous_rotation.clear()
        self._previous_error.clear()
        self._velocity.clear()
        self._lost.clear()
        self._followed_frames.clear()
        self._followed_now = set()
        self._recent.clear()
        self._filters.reset()
        self._since_full = 0
        self._expected_camera_from_segment = None
        self._predicted_camera_from_segment = None

    def expect_segments(
        self,
        camera_from_segment: FloatArray | None,
        predicted_camera_from_segment: FloatArray | None = None,
    ) -> None:
        """Tell the tracker where the rig's segments are expected in the next frame.

        Parameters
        ----------
        camera_from_segment : ndarray, shape (n_segments, 4, 4), metres, or None
            Segment poses in the camera frame, NaN where unknown: the pose stage's last
            frame (:class:`puppetcap.pipeline.PuppetPipeline` passes them after every
            frame). A whole-frame search that misses markers looks again where these put
            them. None forgets them.
        predicted_camera_from_segment : ndarray, shape (n_segments, 4, 4), metres, optional
            The pose stage's prediction for the next frame (its prior, extrapolated from
            the last frames), NaN where unknown: a second place, with its own shape, to
            follow a blurred marker from (:meth:`_follow`). None: only the image's own
            extrapolation.
        """
        self._expected_camera_from_segment = camera_from_segment
        self._predicted_camera_from_segment = predicted_camera_from_segment

    def _search_tiles(
        self,
        gray: NDArray[Any],
        predicted: FloatArray,
        velocity: FloatArray,
        detector: cv2.aruco.ArucoDetector,
        parameters: cv2.aruco.DetectorParameters,
        ids: NDArray[np.int64],
        *,
        margin_sides: float = 0.5,
        normalise: bool = False,
    ) -> tuple[FloatArray, NDArray[np.bool_]]:
        """Look for markers ``ids`` near their predicted corners, in one detector call.

        Each crop (the predicted quad grown by ``margin_sides`` of its side, 8 px and its
        motion) is shrunk so its marker is about :data:`SEARCH_SIDE_PX` a side (with the
        lighting divided out if ``normalise``) and the crops are tiled side by side on a
        grey canvas. A detection counts only for the marker its tile was cut for.

        Parameters
        ----------
        gray : ndarray, shape (height, width), uint8
        predicted : ndarray, shape (n, 4, 2), pixels
        velocity : ndarray, shape (n, 2), pixels per frame
        detector, parameters
            The OpenCV detector and its parameters (the smallest perimeter is set here).
        ids : ndarray, shape (n,), int

        Returns
        -------
        corners : ndarray, shape (n, 4, 2), pixels
            Unrefined, NaN where not found.
        usable : ndarray, shape (n,), bool
            False where the crop is too small (the marker is leaving the image).
        """
        height, width = gray.shape
        side = _side_lengths(predicted).mean(axis=1)
        grow = margin_sides * side + 8.0 + np.abs(velocity).max(axis=1)
        low = np.maximum((predicted.min(axis=1) - grow[:, None]).astype(int), 0)
        high = np.minimum(
            (predicted.max(axis=1) + grow[:, None]).astype(int) + 1, np.array([width, height])
        )
        usable = ((high - low) >= 8).all(axis=1)
        corners = np.full((len(ids), 4, 2), np.nan)
        keep = np.flatnonzero(usable)
        if not len(keep):
            return corners, usable
        scale = np.minimum(1.0, SEARCH_SIDE_PX / np.maximum(side, 1.0))
        crops = []
        for k in keep:
            crop = gray[low[k, 1] : high[k, 1], low[k, 0] : high[k, 0]]
            if scale[k] < 1.0:
                crop = cv2.resize(
                    crop, None, fx=scale[k], fy=scale[k], interpolation=cv2.INTER_AREA
                )
            crops.append(illumination_normalised(crop) if normalise else crop)
        widths = np.array([c.shape[1] for c in crops])
        lefts = _TILE_GAP + np.concatenate([[0], np.cumsum(widths + _TILE_GAP)[:-1]])
        canvas = np.full(
            (
                max(c.shape[0] for c in crops) + 2 * _TILE_GAP,
                int(lefts[-1] + widths[-1]) + _TILE_GAP,
            ),
            128,
            np.uint8,
        )
        for crop, left in zip(crops, lefts, strict=True):
            canvas[_TILE_GAP : _TILE_GAP + crop.shape[0], left : left + crop.shape[1]] = crop
        # the smallest marker looked for, shrunk, with a quarter to spare
        smallest = 0.75 * 4.0 * float(np.min(side[keep] * scale[keep]))
        parameters.minMarkerPerimeterRate = min(2.0 * SEARCH_SIDE_PX, smallest) / max(canvas.shape)
        detector.setDetectorParameters(parameters)
        quads, found_ids, _ = detector.detectMarkers(canvas)
        if found_ids is None:
            return corners, usable
        found_quads = np.asarray(quads, np.float64).reshape(-1, 4, 2)
        centres = found_quads.mean(axis=1)
        tile = np.searchsorted(lefts, centres[:, 0], side="right") - 1
        for quad, centre, place, found_id in zip(
            found_quads, centres, tile, found_ids.ravel(), strict=True
        ):
            k = keep[place] if place >= 0 else -1
            if k < 0 or ids[k] != found_id or not np.isnan(corners[k, 0, 0]):
                continue
            inside_x = centre[0] < lefts[place] + crops[place].shape[1]
            inside_y = _TILE_GAP <= centre[1] < _TILE_GAP + crops[place].shape[0]
            if inside_x and inside_y:
                local = quad - np.array([lefts[place], _TILE_GAP], dtype=np.float64)
                corners[k] = (local + 0.5) / scale[k] - 0.5 + low[k]
        return corners, usable

    def _search_again(
        self,
        gray: NDArray[Any],
        predicted: FloatArray,
        velocity: FloatArray,
        ids: NDArray[np.int64],
    ) -> FloatArray:
        """Look again for markers the tiled search missed: wider crops, more thresholds.

        First with OpenCV's three threshold windows (:func:`tracking_parameters`: a small
        marker seen at a grazing angle, with thin black borders, is often read with the
        3 px window only), then, for those still missing, with the lighting divided out
        (:func:`illumination_normalised`: a shadow edge across the marker). Both on the
        missing markers' crops only. Returns corners (n, 4, 2), NaN where not found.
        """
        corners, _ = self._search_tiles(
            gray, predicted, velocity, self._retry, self._retry_parameters, ids, margin_sides=1.0
        )
        still = np.isnan(corners[:, 0, 0])
        if still.any():
            again, _ = self._search_tiles(
                gray,
                predicted[still],
                velocity[still],
                self._retry,
                self._retry_parameters,
                ids[still],
                margin_sides=1.0,
                normalise=True,
            )
            corners[still] = again
        return corners

    def _detect_near_all(
        self, gray: NDArray[Any], expected_missing: dict[int, FloatArray]
    ) -> tuple[NDArray[np.int64], FloatArray, bool] | None:
        """Look for every tracked marker near its predicted place.

        One tiled detector call (:meth:`_search_tiles`) for the markers tracked last
        frame, the markers lost since the last whole-frame search (at their last place)
        and ``expected_missing`` (where the pose stage expects them); the ones it misses
        are looked for again in wider crops with more thresholds and the lighting divided
        out (:meth:`_search_again`). Corners are refined at full resolution
        (``corner_refinement``).

        Returns
        -------
        (ids, corners, lost) or None
            ``lost``: a marker tracked last frame was not found. None when a tracked
            marker's crop is unusable (it is leaving the image).
        """
        places = dict(self._previous)
        for marker_id, corners in expected_missing.items():
            places.setdefault(marker_id, corners)
        for marker_id, corners in self._lost.items():
            places.setdefault(marker_id, corners)
        ids = np.array(list(places), dtype=np.int64)
        required = np.array([i in self._previous for i in places])
        zero = np.zeros(2)
        velocity = np.stack([self._velocity.get(int(i), zero) for i in ids])
        predicted = np.stack(list(places.values())) + velocity[:, None, :]
        corners, usable = self._search_tiles(
            gray, predicted, velocity, self._mosaic, self._mosaic_parameters, ids
        )
        if (required & ~usable).any():
            return None
        # a marker followed last frame is smeared: the detector's second look would only
        # cost time, it goes straight to following
        smeared = np.array([int(i) in self._followed_frames for i in ids], dtype=bool)
        missed = np.flatnonzero(usable & np.isnan(corners[:, 0, 0]) & ~smeared)
        if len(missed):
            corners[missed] = self._search_again(
                gray, predicted[missed], velocity[missed], ids[missed]
            )
        wanted = np.flatnonzero(usable & required & np.isnan(corners[:, 0, 0]))
        followed = np.zeros(len(ids), dtype=bool)
        if len(wanted):
            found = self._follow(gray, ids[wanted])
            hit = ~np.isnan(found[:, 0, 0])
            corners[wanted[hit]] = found[hit]
            followed[wanted[hit]] = True
        seen = ~np.isnan(corners[:, 0, 0])
        lost = bool((required & ~seen).any())
        detected = seen & ~followed
        if detected.any():
            # followed markers keep ECC's corners: an edge fit on a smear would move them
            corners[detected] = self._refine_corners(gray, corners[detected])
        self._followed_now = set(ids[followed].tolist())
        ids, corners = ids[seen], corners[seen]
        again = np.array(self._reacquirable(set(ids.tolist())), dtype=np.int64)
        if len(again):
            found = self._follow(gray, again)
            hit = ~np.isnan(found[:, 0, 0])
            ids = np.concatenate([ids, again[hit]])
            corners = np.concatenate([corners, found[hit]])
            self._followed_now |= set(again[hit].tolist())
        return ids, corners, lost

    def _follow(self, gray: NDArray[Any], ids: NDArray[np.int64]) -> FloatArray:
        """Follow markers no detector pass found by their pattern near their predictions.

        Each marker, tracked last frame or lost for at most :data:`FOLLOW_REACQUIRE_FRAMES`
        frames, is aligned with
        :func:`~puppetcap.capture.template_fit.follow_marker_by_template` from up to two
        predictions: its last corners moved on by their last motion (once per frame since),
        and the corners the pose stage's prediction projects (:meth:`expect_segments`),
        which also turn and foreshorten like the segment. The fit with the higher
        correlation is kept. A marker is not followed if it moved slower than
        :data:`FOLLOW_MIN_SPEED_PX` or has been followed so for :data:`FOLLOW_MAX_FRAMES`
        frames in a row.

        Parameters
        ----------
        gray : ndarray, shape (height, width), uint8
        ids : ndarray, shape (n,), int
            Markers tracked last frame or lost recently.

        Returns
        -------
        ndarray, shape (n, 4, 2), pixels
            Corners, NaN where not found.
        """
        out = np.full((len(ids), 4, 2), np.nan)
        if not len(ids):
            return out
        height, width = gray.shape
        wanted = set(ids.tolist())
        projected = self._project_visible(
            self._predicted_camera_from_segment,
            width,
            height,
            {i for i in self._wanted if i not in wanted},
        )
        for k, marker_id in enumerate(ids.tolist()):
            if marker_id in self._previous:
                last, frames_since = self._previous[marker_id], 1
                velocity = self._velocity.get(marker_id, np.zeros(2))
                followed = self._followed_frames.get(marker_id, 0)
            elif marker_id in self._recent:
                seen_at, last, velocity, followed = self._recent[marker_id]
                frames_since = self._index - seen_at
            else:
                continue
            if followed >= FOLLOW_MAX_FRAMES:
                continue
            if float(np.linalg.norm(velocity)) < FOLLOW_MIN_SPEED_PX:
                continue
            starts = (
                [last + frames_since * velocity]
                if frames_since <= FOLLOW_EXTRAPOLATE_FRAMES
                else []
            )
            if marker_id in projected:
                starts.append(projected[marker_id])
            best = 0.0
            for start in starts:
                side = float(_side_lengths(start[None]).mean())
                fitted, correlation = follow_marker_by_template(
                    gray,
                    start,
                    self.rig.marker_dictionary,
                    marker_id,
                    reach_px=side + float(np.abs(velocity).max()),
                    smear_px=FOLLOW_SMEAR_FRACTION * velocity,
                )
                if fitted is not None and correlation > best:
                    out[k], best = fitted, correlation
        return out

    def _reacquirable(self, found: set[int]) -> list[int]:
        """Markers lost for at most :data:`FOLLOW_REACQUIRE_FRAMES` frames, not in ``found``."""
        return [
            i
            for i, (seen_at, _, _, _) in self._recent.items()
            if i not in found
            and i not in self._previous
            and self._index - seen_at <= FOLLOW_REACQUIRE_FRAMES
        ]

    def _expected_missing(self, width: int, height: int) -> dict[int, FloatArray]:
        """Where the pose stage expects markers not tracked last frame (projected corners).

        Uses the segment poses given to :meth:`expect_segments` (the pose stage's last
        frame: seen, inferred or predicted); markers that would be out of view, turned
        away or smaller than 10 px are left out.
        """
        if len(self._previous) == len(self._wanted):
            return {}
        return self._expected_visible(width, height, set(self._previous))

    def _expected_visible(self, width: int, height: int, skip: set[int]) -> dict[int, FloatArray]:
        """Projected corners of the markers (ids not in ``skip``) expected to show.

        See :meth:`_expected_missing`; empty without an expectation.
        """
        return self._project_visible(self._expected_camera_from_segment, width, height, skip)

    def _project_visible(
        self, expected: FloatArray | None, width: int, height: int, skip: set[int]
    ) -> dict[int, FloatArray]:
        """Projected corners of the markers (ids not in ``skip``) that poses put in view.

        ``expected`` (n_segments, 4, 4) ``camera_from_segment``; markers out of view,
        turned away or smaller than 10 px are left out.
        """
        out: dict[int, FloatArray] = {}
        if expected is None:
            return out
        for s, seg in zip(self._slot_segment.tolist(), self._slot_markers, strict=True):
            if seg.marker_id in skip or not np.all(np.isfinite(expected[s])):
                continue
            camera_from_marker = expected[s] @ seg.segment_from_marker
            toward = -camera_from_marker[:3, 3]
            depth = camera_from_marker[2, 3]
            if depth < 0.02 or camera_from_marker[:3, 2] @ toward < 0.2 * np.linalg.norm(toward):
                continue
            pixels, _ = cv2.projectPoints(
                marker_object_points(seg.size),
                cv2.Rodrigues(camera_from_marker[:3, :3])[0],
                camera_from_marker[:3, 3],
                self.camera.camera_matrix,
                self.camera.distortion,
            )
            corners = pixels.reshape(4, 2).astype(np.float64)
            inside = (corners >= 0).all() and (corners[:, 0] < width).all()
            if (
                inside
                and (corners[:, 1] < height).all()
                and _side_lengths(corners[None]).mean() >= 10
            ):
                out[seg.marker_id] = corners
        return out

    def _unlocated(self, tracked: set[int]) -> bool:
        """Whether a marker not in ``tracked`` is on a segment the pose stage cannot place.

        Such a marker (its segment's pose unknown: NaN in the expectation) cannot be looked
        for in a crop, only over the whole frame. False without an expectation.
        """
        expected = self._expected_camera_from_segment
        if expected is None:
            return False
        unknown = ~np.isfinite(expected[:, 0, 0])
        if not unknown.any():
            return False
        return any(
            unknown[s] and m.marker_id not in tracked
            for s, m in zip(self._slot_segment.tolist(), self._slot_markers, strict=True)
        )

    def _add_detections(self, found: dict[int, FloatArray], image: NDArray[Any]) -> None:
        """Add the rig's markers detected in the whole ``image`` to ``found``.

        ``found`` maps marker id -> corners; markers already there are kept.
        """
        for det in self.detector.detect(image):
            if det.marker_id in self._wanted and det.marker_id not in found:
                found[det.marker_id] = det.corners

    def _detect(
        self, gray: NDArray[Any], force_full: bool = False
    ) -> tuple[NDArray[np.int64], FloatArray, bool]:
        height, width = gray.shape
        period = self.redetect_every
        expected_missing = self._expected_missing(width, height)
        # with the pose stage's expectation, only markers it expects to show count as
        # missing (a multi-face rig always has faces turned away); without it, any
        unexpected = self._expected_camera_from_segment is None
        if (
            expected_missing
            or self._lost
            or self._unlocated(set(self._previous))
            or (unexpected and len(self._previous) < len(self._wanted))
        ):
            period = min(period, REDETECT_WHILE_MISSING)
        full = force_full or not self._previous or self._since_full >= period - 1
        near = None if full else self._detect_near_all(gray, expected_missing)
        if near is not None and near[2] and self._since_full >= REDETECT_WHILE_MISSING - 1:
            # a marker tracked for a while was lost from its crop: search the whole frame
            # at once (one lost again soon after a whole-frame search, a marker that
            # flickers, waits for the next one and is looked for at its last place)
            near = None
        if near is None:
            full = True
            found: dict[int, FloatArray] = {}
            self._add_detections(found, gray)
            if unexpected or self._unlocated(set(found)):
                if len(found) < len(self._wanted):
                    # a shadow edge across a marker spoils its bits: look again with the
                    # lighting divided out
                    self._add_detections(found, illumination_normalised(gray))
            else:
                missing = self._expected_visible(width, height, set(found))
                if missing:
                    # the same, where the pose stage expects the markers not found
                    missing_ids = np.array(list(missing), dtype=np.int64)
                    again, _ = self._search_tiles(
                        gray,
                        np.stack(list(missing.values())),
                        np.zeros((len(missing_ids), 2)),
                        self._retry,
                        self._retry_parameters,
                        missing_ids,
                        margin_sides=1.0,
                        normalise=True,
                    )
                    for marker_id, quad in zip(missing_ids.tolist(), again, strict=True):
                        if not np.isnan(quad[0, 0]):
                            found[marker_id] = quad
            if found:
                refined = self._refine_corners(gray, np.stack(list(found.values())))
                found = dict(zip(found, refined, strict=True))
            # markers tracked last frame that the whole-frame search missed: follow them
            gone = np.array(
                [i for i in self._previous if i not in found] + self._reacquirable(set(found)),
                dtype=np.int64,
            )
            self._followed_now = set()
            if len(gone):
                followed = self._follow(gray, gone)
                for marker_id, quad in zip(gone.tolist(), followed, strict=True):
                    if not np.isnan(quad[0, 0]):
                        found[marker_id] = quad
                        self._followed_now.add(marker_id)
            ids = np.array(list(found), dtype=np.int64)
            corners = np.stack(list(found.values())) if found else np.zeros((0, 4, 2))
            self._since_full = 0
            self._lost = {}
        else:
            ids, corners, _ = near
            self._since_full += 1
            now_seen = set(ids.tolist())
            for marker_id, quad in self._previous.items():
                if marker_id not in now_seen:
                    self._lost[marker_id] = quad
            for marker_id in now_seen:
                self._lost.pop(marker_id, None)
        order = np.argsort(ids, kind="stable")
        return ids[order], corners[order], full

    def _choose(
        self, slots: NDArray[np.intp], poses: FloatArray, errors: FloatArray
    ) -> NDArray[np.intp]:
        """Index (0 or 1) of the chosen IPPE hypothesis of each seen marker.

        ``slots`` (m,) ascending (segment by segment); ``poses`` (m, 2, 4, 4)
        ``camera_from_marker``; ``errors`` (m, 2) RMS reprojection errors, pixels. See the
        module docstring.
        """
        m = len(slots)
        if m == 0:
            return np.zeros(0, dtype=np.intp)
        segments = self._slot_segment[slots]
        camera_from_segment = poses @ self._marker_from_segment[slots][:, None]
        unary = 8.0 * (errors / CORNER_SIGMA_PX) ** 2
        for k, slot in enumerate(slots.tolist()):
            previous = self._previous_rotation.get(slot)
            if previous is not None:
                cos = 0.5 * (np.einsum("ij,hij->h", previous, poses[k, :, :3, :3]) - 1.0)
                unary[k] += (np.arccos(np.clip(cos, -1.0, 1.0)) / TEMPORAL_SIGMA_RAD) ** 2
        parent_node, rigid = self._marker_tree(segments)
        pair_cost: dict[tuple[int, int], FloatArray] = {}
        joints = np.flatnonzero((parent_node >= 0) & ~rigid)
        if len(joints):
            parent_pose = camera_from_segment[parent_node[joints]]
            joint = (
                np.einsum(
                    "ehij,ej->ehi",
                    parent_pose[..., :3, :3],
                    self._joint_position[segments[joints]],
                )
                + parent_pose[..., :3, 3]
            )
            gap = np.linalg.norm(
                joint[:, :, None, :] - camera_from_segment[joints][:, None, :, :3, 3], axis=-1
            )
            cost = (gap / JOINT_GAP_SIGMA_M) ** 2
            limited = segments[joints][self._limited[segments[joints]]]
            if len(limited):
                rows = np.flatnonzero(self._limited[segments[joints]])
                relative = np.einsum(
                    "ehji,ekjl->ehkil",
                    parent_pose[rows][..., :3, :3],
                    camera_from_segment[joints[rows]][..., :3, :3],
                )
                axes, is_hinge, bounds = self._limits
                excess = joint_limit_excess(
                    relative,
                    axes[limited][:, None, None],
                    is_hinge[limited][:, None, None],
                    bounds[limited][:, None, None],
                )
                cost[rows] += (excess / LIMIT_SIGMA_RAD) ** 2
            for e, child in enumerate(joints):
                pair_cost[(int(parent_node[child]), int(child))] = cost[e]
        for child in np.flatnonzero(rigid):
            first = camera_from_segment[parent_node[child]]
            own = camera_from_segment[child]
            gap = np.linalg.norm(first[:, None, :3, 3] - own[None, :, :3, 3], axis=-1)
            cos = 0.5 * (np.einsum("hji,kji->hk", first[:, :3, :3], own[:, :3, :3]) - 1.0)
            turn = np.arccos(np.clip(cos, -1.0, 1.0))
            pair_cost[(int(parent_node[child]), int(child))] = (gap / JOINT_GAP_SIGMA_M) ** 2 + (
                turn / RIGID_SIGMA_RAD
            ) ** 2
        return choose_hypotheses(parent_node, unary, pair_cost)

    def _marker_tree(
        self, segments: NDArray[np.intp]
    ) -> tuple[NDArray[np.intp], NDArray[np.bool_]]:
        """Return the tree over one frame's seen markers (``segments`` ascending).

        A segment's first seen marker hangs from its parent segment's first seen marker
        (-1 if none is seen), its other seen markers from its first (``rigid``).
        """
        first_of: dict[int, int] = {}
        for k, s in enumerate(segments.tolist()):
            first_of.setdefault(s, k)
        rigid = np.array([first_of[s] != k for k, s in enumerate(segments.tolist())], dtype=bool)
        parent_node = np.array(
            [
                first_of[s] if rigid[k] else first_of.get(int(self._parents[s]), -1)
                for k, s in enumerate(segments.tolist())
            ],
            dtype=np.intp,
        )
        return parent_node, rigid

    def _rig_edges(self, slots: NDArray[np.intp]) -> RigEdges:
        """Return the joints and rigid pairs between seen markers (``slots`` ascending).

        The edges of :meth:`_marker_tree`, as :meth:`_choose` uses them.
        """
        segments = self._slot_segment[slots]
        parent_node, rigid = self._marker_tree(segments)
        children = np.arange(len(slots))
        joint = (parent_node >= 0) & ~rigid
        jp = np.stack([parent_node[joint], children[joint]], axis=1).reshape(-1, 2)
        rp = np.stack([parent_node[rigid], children[rigid]], axis=1).reshape(-1, 2)
        mfs = self._marker_from_segment[slots]
        parent_mfs = mfs[jp[:, 0]]
        return RigEdges(
            joint_pairs=jp,
            joint_in_parent_marker=np.einsum(
                "jab,jb->ja", parent_mfs[:, :3, :3], self._joint_position[segments[jp[:, 1]]]
            )
            + parent_mfs[:, :3, 3],
            origin_in_child_marker=mfs[jp[:, 1], :3, 3],
            rigid_pairs=rp,
            origin_in_first=mfs[rp[:, 0], :3, 3],
            origin_in_other=mfs[rp[:, 1], :3, 3],
            other_from_first=mfs[rp[:, 1], :3, :3] @ np.swapaxes(mfs[rp[:, 0], :3, :3], 1, 2),
        )

    def _detect_in_slot_order(
        self, gray: NDArray[Any], force_full: bool = False
    ) -> tuple[NDArray[np.int64], FloatArray, NDArray[np.intp], bool]:
        """Detect (:meth:`_detect`); ids, corners and their tracker slots sorted by slot."""
        ids, corners, full = self._detect(gray, force_full=force_full)
        slots = np.array([self._slot_of[int(i)] for i in ids], dtype=np.intp)
        order = np.argsort(slots, kind="stable")
        return ids[order], corners[order], slots[order], full

    def process(self, image: NDArray[Any]) -> MarkerFrame:
        """Track one frame (BGR or grey)."""
        clock = time.perf_counter()
        gray = as_gray(image)
        ids, corners, slots, full = self._detect_in_slot_order(gray)
        now = time.perf_counter()
        self.stage_seconds["detect"] += now - clock
        clock = now
        poses, errors = marker_pose_candidates_batch(corners, self.camera, self._sizes[slots])
        if not full and len(ids):
            before = np.array([self._previous_error.get(int(i), 0.0) for i in ids])
            if (errors[:, 0] > np.maximum(SUSPECT_REPROJECTION_PX, 3.0 * before)).any():
                # a crop gave a marker corners no square fits (a bad first guess that the
                # edge fit could not mend): search the whole frame instead
                now = time.perf_counter()
                self.stage_seconds["ippe"] += now - clock
                clock = now
                ids, corners, slots, full = self._detect_in_slot_order(gray, force_full=True)
                now = time.perf_counter()
                self.stage_seconds["detect"] += now - clock
                clock = now
                poses, errors = marker_pose_candidates_batch(
                    corners, self.camera, self._sizes[slots]
                )
        segments = self._slot_segment[slots]
        rows = np.arange(len(ids))
        ambiguous = ~(
            (errors[:, 1] > DECISIVE_ERROR_PX)
            & (errors[:, 1] > DECISIVE_RATIO * np.maximum(errors[:, 0], 1e-9))
        )
        choice = self._choose(slots, poses, errors)
        chosen, chosen_error = poses[rows, choice], errors[rows, choice]
        if self.rig_refinement and len(ids):
            chosen, chosen_error = refine_marker_poses(
                chosen,
                corners,
                self._sizes[slots],
                self.camera,
                self._rig_edges(slots),
                corner_sigma_px=CORNER_SIGMA_PX,
                gap_sigma_m=REFINE_GAP_SIGMA_M,
                rigid_sigma_rad=RIGID_SIGMA_RAD,
            )
        self._previous_rotation = dict(zip(slots.tolist(), chosen[:, :3, :3], strict=True))
        self._previous_error = dict(zip(ids.tolist(), chosen_error.tolist(), strict=True))
        now = time.perf_counter()
        self.stage_seconds["ippe"] += now - clock
        clock = now
        lost = [self._slot_of[i] for i in self._previous.keys() - set(ids.tolist())]
        if lost:
            self._filters.reset(np.array(lost, dtype=np.intp))
        reported = chosen
        if self.smooth and len(ids):
            reported = self._filters(slots, chosen, 1.0 / self.fps)
        centres = corners.mean(axis=1)
        self._velocity = {
            i: centre - self._previous_centre[i]
            for i, centre in zip(ids.tolist(), centres, strict=True)
            if i in self._previous_centre
        }
        # a marker found again by following goes on counting where it stopped
        counts = {i: entry[3] for i, entry in self._recent.items()} | self._followed_frames
        self._followed_frames = {i: counts.get(i, 0) + 1 for i in self._followed_now}
        for i, quad in zip(ids.tolist(), corners, strict=True):
            self._recent[i] = (
                self._index,
                quad,
                self._velocity.get(i, np.zeros(2)),
                self._followed_frames.get(i, 0),
            )
        self._recent = {
            i: entry
            for i, entry in self._recent.items()
            if self._index - entry[0] < FOLLOW_REACQUIRE_FRAMES
        }
        self._previous = dict(zip(ids.tolist(), corners, strict=True))
        self._previous_centre = dict(zip(ids.tolist(), centres, strict=True))
        observations = [
            TrackedMarker(
                MarkerDetection(int(ids[k]), corners[k]),
                int(segments[k]),
                MarkerPose(reported[k], float(chosen_error[k])),
                bool(ambiguous[k]),
                chosen[k] if reported is not chosen else None,
            )
            for k in range(len(ids))
        ]
        frame = MarkerFrame(self._index, observations, full_search=full)
        self._index += 1
        self.stage_seconds["filter"] += time.perf_counter() - clock
        return frame
