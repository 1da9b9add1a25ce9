"""Calibrate a rig from a capture: joint positions, bone lengths, marker placements.

Conventions: see :mod:`puppetcap.rig.model` (metres, radians, column vectors,
``a_from_b``; at the rest pose every segment frame is parallel to the root's).

Input: marker poses ``camera_from_marker`` over frames, the first frames showing the puppet
held still in its **rest pose** (any position and orientation in front of the camera),
optionally followed by frames where the puppet is moved through other poses.

1. **Marker orientations** (rest frames). At rest, segment frames are parallel to the
   root's, so ``root_marker_from_marker_s`` gives ``segment_from_marker_s`` rotations once
   the root's own marker orientation is fixed (taken from the rig file: it defines the
   root frame). Averaged over the rest frames (chordal quaternion mean).
2. **Joint centres** (moved frames). The joint between parent ``p`` and child ``s`` is the
   point fixed in both markers' frames: ``camera_from_marker_p @ x_p = camera_from_marker_s
   @ x_s`` in every frame, a linear least-squares problem in ``(x_p, x_s)`` (the
   "functional joint centre"), solved robustly (Cauchy-reweighted, so that a flipped or
   depth-jittered marker pose barely pulls it). A hinge leaves the position along its
   axis free: it keeps the rig file's value there (a weak pull toward the rig file's value
   steadies the solve). A joint that turned by less than :data:`MIN_JOINT_TURN` over the
   moved frames keeps the rig file's position (its centre is not determined).
3. From these: ``segment_from_marker_s`` translation puts the joint at the segment origin;
   the joint position in the parent's frame is ``segment_from_marker_p @ x_p``; a bone's
   length is the distance along ``direction`` to the child joint that continues it (within
   15 degrees of ``direction``); other segments keep their length. A hinge joint's
   position along its axis does not change any marker pose, so it cannot be measured; it
   stays near the rig file's value (and any value on the axis gives the same poses).
   Hinge axes are re-estimated as the mean rotation axis of the joint over moved frames,
   when it turned by at least 10 degrees.
   The root marker keeps its placement (it defines the root frame).

Without moved frames only step 1 runs, plus marker translations from the rest pose with
the rig file's joint positions (a marker's offset and its joint's position cannot be told
apart from a single pose).

4. **Extra markers** (a multi-face rig): each extra marker's placement on its segment from
   every frame (rest or moved) in which it and its segment's primary marker are both seen:
   ``segment_from_extra = segment_from_primary @ inv(camera_from_primary) @
   camera_from_extra``, averaged (chordal mean of the rotations, mean of the
   translations). A few views suffice (the two markers are rigidly joined); an extra
   marker never seen with its primary keeps the rig file's placement
   (``CalibrationReport.extra_unseen``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike

from puppetcap.rig.errors import RigError
from puppetcap.rig.kinematics import invert_transform, rest_pose
from puppetcap.rig.model import Rig, Segment
from puppetcap.skeleton.model import FloatArray
from puppetcap.skeleton.rotations import (
    axis_angle_from_quaternion,
    matrix_angle,
    matrix_from_quaternion,
    quaternion_from_matrix,
)

#: Weight of the pull toward the rig file's joint position (per frame, relative).
PRIOR_WEIGHT = 1e-4
#: Reweighting rounds of the robust joint-centre fit.
JOINT_FIT_ITERATIONS = 15
#: A child joint within this angle (degrees) of a bone's direction continues the bone.
BONE_CHILD_ANGLE = 15.0
#: Minimum joint rotation (radians) over moved frames to re-estimate a hinge axis.
MIN_HINGE_TURN = np.radians(10.0)
#: Minimum joint rotation (radians) over moved frames to measure a joint centre at all.
MIN_JOINT_TURN = np.radians(10.0)
#: A rest-pose marker orientation this far (radians) from the others' is a flipped pose.
REST_OUTLIER = np.radians(10.0)
#: A marker turned by more than this (radians) relative to the root marker since the first
#: frames has left the rest pose (:func:`still_frames`).
REST_TOLERANCE = np.radians(5.0)
#: Frames this close (seconds) before the puppet was seen moving are not rest frames.
REST_MARGIN_S = 0.1
#: The rest pose's reference is the mean of the first frames (at most five) within this many
#: seconds of the first (at 30 fps five frames, at a few frames a second one or two).
REST_REFERENCE_S = 0.2
#: Shortest rest pose (seconds, first to last rest frame): a pause of two frames that came
#: together (a busy machine answers in bursts) is not a rest pose.
MIN_REST_S = 0.5
#: Fewest rest-pose frames of a calibration recording (the markers' orientations on their
#: segments; the corner fit refines them from every frame: one or two rest frames of the
#: studio's test recording, at 1.5-2 frames a second, gave every bone within 2.7 %).
MIN_REST_FRAMES = 2
#: Fewest moved frames of a calibration recording (the joint centres).
MIN_MOVED_FRAMES = 30
#: Moved frames in which a joint has turned, for the studio to count it as moved (under a
#: second at 30 fps). The studio's browser test recorded at 2-9 frames a second: with 4-12
#: such frames a joint a knee bending towards the camera left its thigh 8-19 % off; with
#: two or three such recordings together (20 or more) every bone was within 3.7 %.
MIN_TURNED_FRAMES = 20


@dataclass(frozen=True, eq=False)
class CalibrationReport:
    """What calibration changed.

    Attributes
    ----------
    rig : Rig
        The calibrated rig.
    n_rest_frames, n_moved_frames : int
        Frames used for each step.
    joint_residual : ndarray, shape (n_segments,), metres
        RMS distance between the joint centre seen from the parent and from the child over
        moved frames (NaN for the root or without moved frames).
    rest_residual : ndarray, shape (n_segments,), radians
        RMS spread of each marker's rest orientation around the mean.
    extra_views : ndarray, shape (n_markers - n_segments,), int
        Frames each extra marker was seen with its primary (``Rig.markers`` order).
    extra_residual : ndarray, shape (n_markers - n_segments,), radians
        RMS spread of each extra marker's orientation on its segment (NaN if unseen).
    extra_unseen : tuple of int
        Ids of extra markers never seen with their primary (placement kept).
    rest_alternatives : dict of int to ndarray, shape (3, 3)
        Segments whose marker showed two orientations at rest (the planar IPPE ambiguity
        flipped some frames' poses): the other one's ``segment_from_marker`` rotation.
    """

    rig: Rig
    n_rest_frames: int
    n_moved_frames: int
    joint_residual: FloatArray
    rest_residual: FloatArray
    extra_views: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    extra_residual: FloatArray = field(default_factory=lambda: np.zeros(0))
    extra_unseen: tuple[int, ...] = ()
    rest_alternatives: dict[int, FloatArray] = field(default_factory=dict)


def _mean_rotation(rotations: FloatArray) -> FloatArray:
    q = quaternion_from_matrix(rotations)
    q = np.where((q @ q[0])[:, None] < 0, -q, q)
    _, vecs = np.linalg.eigh(q.T @ q)
    return matrix_from_quaternion(vecs[:, -1])


def _rotation_clusters(rotations: FloatArray) -> list[FloatArray]:
    """Return the means of the two largest clusters of rotations (the second if >= 2).

    A cluster is the rotations within :data:`REST_OUTLIER` of the one with the most such
    neighbours. A marker pose flipped by the planar (IPPE) ambiguity is tens of degrees
    off; in the mean it would pull by a share of that.
    """
    out: list[FloatArray] = []
    left = rotations
    while len(left) and len(out) < 2:
        counts = [int(np.count_nonzero(matrix_angle(r[None], left) < REST_OUTLIER)) for r in left]
        seed = left[int(np.argmax(counts))]
        near = matrix_angle(seed[None], left) < REST_OUTLIER
        if out and np.count_nonzero(near) < 2:
            break
        out.append(_mean_rotation(left[near]))
        left = left[~near]
    return out


def _joint_centre(
    parent: FloatArray, child: FloatArray, x_parent: FloatArray, x_child: FloatArray
) -> tuple[FloatArray, FloatArray, float]:
    """Robust least-squares common point of two marker frames over frames (see step 2).

    Iteratively reweighted: each frame's weight is Cauchy's ``1 / (1 + (r / 2s)^2)`` of its
    residual ``r`` (metres), with ``s`` the residuals' robust spread (1.4826 x their median),
    for :data:`JOINT_FIT_ITERATIONS` rounds. A marker pose flipped by the planar ambiguity,
    or one far off in depth, then barely pulls the joint centre.
    """
    rel = invert_transform(parent) @ child  # parent_marker_from_child_marker
    n = rel.shape[0]
    weights = np.ones(n)
    x = np.concatenate([x_parent, x_child])
    residual = np.zeros(n)
    for _ in range(JOINT_FIT_ITERATIONS):
        row_weight = np.repeat(np.sqrt(weights), 3)
        a = np.zeros((3 * n + 6, 6))
        b = np.zeros(3 * n + 6)
        a[: 3 * n, :3] = np.tile(np.eye(3), (n, 1)) * row_weight[:, None]
        a[: 3 * n, 3:] = -rel[:, :3, :3].reshape(3 * n, 3) * row_weight[:, None]
        b[: 3 * n] = rel[:, :3, 3].reshape(3 * n) * row_weight
        w = np.sqrt(PRIOR_WEIGHT * float(weights.sum()))
        a[3 * n :, :] = w * np.eye(6)
        b[3 * n :] = w * np.concatenate([x_parent, x_child])
        x = np.asarray(np.linalg.lstsq(a, b, rcond=None)[0], dtype=np.float64)
        residual = np.linalg.norm(x[:3] - rel[:, :3, :3] @ x[3:] - rel[:, :3, 3], axis=1)
        spread = 1.4826 * float(np.median(residual)) + 1e-9
        weights = 1.0 / (1.0 + (residual / (2.0 * spread)) ** 2)
    return x[:3], x[3:], float(np.sqrt(np.mean(residual**2)))


def hinge_axes(rig: Rig, parent_from_child: FloatArray, axes: list[FloatArray]) -> list[FloatArray]:
    """Re-estimate each hinge's axis as its mean rotation axis over frames (step 3).

    Parameters
    ----------
    rig : Rig
    parent_from_child : ndarray, shape (n_frames, n_segments, 3, 3)
        Joint rotations over the moved frames; NaN where not known.
    axes : list of ndarray, shape (3,)
        The axes so far (kept for a hinge that turned by less than
        :data:`MIN_HINGE_TURN` in fewer than two frames).

    Returns
    -------
    list of ndarray, shape (3,), unit for the hinges
    """
    out = [a.copy() for a in axes]
    for s, seg in enumerate(rig.segments):
        if seg.dof != 1:
            continue
        rel = parent_from_child[:, s]
        rel = rel[np.all(np.isfinite(rel), axis=(1, 2))]
        if not len(rel):
            continue
        axis, angle = axis_angle_from_quaternion(quaternion_from_matrix(rel))
        big = angle > MIN_HINGE_TURN
        if np.count_nonzero(big) >= 2:
            signed = np.where((axis[big] @ seg.axis)[:, None] < 0, -axis[big], axis[big])
            mean = signed.mean(axis=0)
            out[s] = mean / np.linalg.norm(mean)
    return out


def calibrated_rig(
    rig: Rig,
    positions: list[FloatArray],
    axes: list[FloatArray],
    segment_from_marker: FloatArray,
    name: str | None = None,
    reference: Rig | None = None,
) -> Rig:
    """Return ``rig`` with these joint positions, hinge axes and primary marker placements.

    A bone's length becomes the distance along ``direction`` to the child joint that
    continues it: the child within :data:`BONE_CHILD_ANGLE` of ``direction`` in
    ``reference`` (default: the new positions themselves); other segments keep their
    length. Extra markers keep their placements.

    Parameters
    ----------
    rig : Rig
    positions : list of ndarray, shape (3,), metres
        Each joint's position in its parent's frame (segment order).
    axes : list of ndarray, shape (3,)
        Hinge axes (segment order; ignored unless ``dof == 1``).
    segment_from_marker : ndarray, shape (n_segments, 4, 4), metres
        Primary marker placements.
    name : str, optional
        Name of the result (default: ``rig``'s).
    reference : Rig, optional
        The rig whose child joints tell which child continues a bone (the nominal rig,
        when the new positions are less sure across the bone than along it).
    """
    segments: list[Segment] = []
    for s, seg in enumerate(rig.segments):
        length = seg.length
        for c in rig.children(s):
            pos = positions[c] if reference is None else reference.segments[c].position
            if float(pos @ seg.direction) > np.cos(np.radians(BONE_CHILD_ANGLE)) * float(
                np.linalg.norm(pos)
            ):
                length = float(positions[c] @ seg.direction)
        segments.append(
            replace(
                seg,
                position=np.asarray(positions[s], dtype=np.float64).copy(),
                axis=np.asarray(axes[s], dtype=np.float64).copy(),
                length=length,
                segment_from_marker=np.asarray(segment_from_marker[s], dtype=np.float64).copy(),
            )
        )
    return rig.with_segments(tuple(segments), name=name)


def still_frames(
    camera_from_marker: ArrayLike, n_frames: int, times: ArrayLike | None = None
) -> int:
    """How many of the first ``n_frames`` frames show the puppet still in its first pose.

    The rest pose ends before the first of two frames in a row in which at least two
    markers have turned by more than :data:`REST_TOLERANCE` apart from the whole puppet
    since the first frames (:func:`_moving`: so one flipped marker pose, the root's
    too, does not end it, nor the puppet swaying in a hand): the first five frames, or
    with ``times`` those of them within :data:`REST_REFERENCE_S`.
    A limb starting to move is not taken for the rest pose: the frames less than
    :data:`REST_MARGIN_S` before that frame are left out too (at 30 fps two frames; at a
    few frames a second, when the machine is busy, none), or two frames without ``times``.

    Parameters
    ----------
    camera_from_marker : array_like, shape (n, n_segments, 4, 4), metres
        Marker poses in segment order, NaN where not seen.
    n_frames : int
        The most frames that may be rest frames (e.g. from the time the user held still).
    times : array_like, shape (n,), seconds, optional
        The frames' times.

    Returns
    -------
    int
        Between 1 and ``n_frames`` (or 0 if ``n_frames`` is 0).
    """
    first_moving = _first_moving_frame(camera_from_marker, n_frames, times)
    cfm = np.asarray(camera_from_marker, dtype=np.float64)[:n_frames]
    if len(cfm) <= 1 or first_moving is None:
        return len(cfm)
    if times is None:
        return max(1, first_moving - 2)
    t = np.asarray(times, dtype=np.float64)
    before = int(np.searchsorted(t[:first_moving], t[first_moving] - REST_MARGIN_S, side="right"))
    return max(1, before)


def _moving(reference: FloatArray, rotations: FloatArray) -> bool:
    """Whether a frame has left the rest pose: two markers turned apart from the puppet.

    ``reference`` and ``rotations`` (n_segments, 3, 3), camera frame, NaN where unseen.
    Each marker's turn since the reference, less the whole puppet's turn (the robust mean
    of every marker's: a hand-held puppet sways as a whole; one marker's pose flipped by
    the IPPE ambiguity, the root's too, is an outlier of that mean): at least two markers
    turned by more than :data:`REST_TOLERANCE` (one flipped pose does not end the rest).
    """
    seen = np.isfinite(reference[:, 0, 0]) & np.isfinite(rotations[:, 0, 0])
    if np.count_nonzero(seen) < 2:
        return False
    turns = rotations[seen] @ np.swapaxes(reference[seen], -1, -2)  # camera-frame turn
    near = matrix_angle(turns[:, None], turns[None]) < 3 * REST_TOLERANCE
    medoid = int(np.argmax(near.sum(axis=1)))  # the turn most others agree with
    common = _mean_rotation(turns[near[medoid]])
    return int(np.count_nonzero(matrix_angle(common[None], turns) > REST_TOLERANCE)) >= 2


def _n_reference(times: Sequence[float]) -> int:
    """Return how many of the first frames make the rest pose's reference."""
    window = [t for t in times[:5] if t <= times[0] + REST_REFERENCE_S] if len(times) else []
    return max(1, len(window)) if len(times) else 0


def _first_moving_frame(
    camera_from_marker: ArrayLike, n_frames: int, times: ArrayLike | None = None
) -> int | None:
    """Return the first of :func:`still_frames`' two moving frames in a row (None: none)."""
    cfm = np.asarray(camera_from_marker, dtype=np.float64)[:n_frames]
    if len(cfm) <= 1:
        return None
    rotations = cfm[:, :, :3, :3]
    n_ref = (
        min(5, len(cfm))
        if times is None
        else _n_reference(list(np.asarray(times, dtype=np.float64)[: len(cfm)]))
    )
    reference = np.stack(
        [_mean_rotation_or_nan(rotations[:n_ref, s]) for s in range(rotations.shape[1])]
    )
    moving = np.array([_moving(reference, r) for r in rotations], dtype=bool)
    both = moving[1:] & moving[:-1]
    if not np.any(both):
        return None
    return int(np.argmax(both))


@dataclass(frozen=True)
class RecordingProgress:
    """How far a puppet calibration recording has come (:func:`recording_progress`).

    Attributes
    ----------
    n_rest_frames : int
        Frames of the rest pose (all frames so far while the puppet has not moved).
    rest_s : float, seconds
        From the first to the last rest frame.
    rest_ended : bool
        The puppet has left the rest pose (the moves have begun).
    n_moved_frames : int
        Frames after the rest pose.
    turned_frames : tuple of int
        Per segment (the root's is 0): moved frames in which its joint (child marker
        relative to parent marker) has turned by at least :data:`MIN_JOINT_TURN` from rest.
    """

    n_rest_frames: int
    rest_ended: bool
    n_moved_frames: int
    turned_frames: tuple[int, ...]
    rest_s: float = 0.0

    @property
    def rest_long_enough(self) -> bool:
        """At least :data:`MIN_REST_FRAMES` rest frames over :data:`MIN_REST_S` seconds."""
        return self.n_rest_frames >= MIN_REST_FRAMES and self.rest_s >= MIN_REST_S

    @property
    def rest_too_short(self) -> bool:
        """The puppet moved before its rest pose was long enough (:attr:`rest_long_enough`)."""
        return self.rest_ended and not self.rest_long_enough

    @property
    def ready(self) -> bool:
        """Enough rest and moved frames for a calibration (the minimums below)."""
        return self.rest_ended and self.rest_long_enough and self.n_moved_frames >= MIN_MOVED_FRAMES


class RecordingSplitter:
    """Split a puppet calibration recording frame by frame, as it comes: rest, then moves.

    The same split as :func:`still_frames` with times and without a cap (the rest pose is
    every frame until the puppet moves, less :data:`REST_MARGIN_S`), so it counts frames:
    at a low frame rate the user holds the rest pose until :data:`MIN_REST_FRAMES` were
    seen (over at least :data:`MIN_REST_S`). Each frame costs the same however long the
    recording is.

    Parameters
    ----------
    parents : sequence of int
        Each segment's parent (-1 for the root, segment 0).
    """

    def __init__(self, parents: Sequence[int]) -> None:
        self.parents = list(parents)
        self.times: list[float] = []
        self._rotations: list[FloatArray] = []  # (n_segments, 3, 3), NaN where not seen
        self._moving: list[bool] = []
        self._n_reference = 0
        self._reference: FloatArray | None = None
        self._reference_of: list[int] = []
        self._first_moving: int | None = None
        self._n_rest = 0
        self._joint_rest: list[FloatArray | None] = []
        self._turned = [0] * len(self.parents)

    def add(self, t: float, camera_from_marker: ArrayLike) -> None:
        """Add a frame at ``t`` seconds: marker poses (n_segments, 4, 4), NaN where unseen."""
        cfm = np.asarray(camera_from_marker, dtype=np.float64)
        self.times.append(float(t))
        self._rotations.append(cfm[:, :3, :3].copy())
        if self._first_moving is None:
            n = len(self._rotations)
            n_reference = _n_reference(self.times)
            if n_reference != self._n_reference:  # the reference is still growing
                self._n_reference = n_reference
                self._moving = [self._is_moving(k) for k in range(n)]
            else:
                self._moving.append(self._is_moving(n - 1))
            if n >= 2 and self._moving[-1] and self._moving[-2]:
                self._end_rest(n - 2)
        else:
            self._count_turns(len(self._rotations) - 1)

    def _is_moving(self, k: int) -> bool:
        if self._reference is None or len(self._reference_of) != self._n_reference:
            first = np.stack(self._rotations[: self._n_reference])
            self._reference = np.stack(
                [_mean_rotation_or_nan(first[:, s]) for s in range(first.shape[1])]
            )
            self._reference_of = list(range(self._n_reference))
        return _moving(self._reference, self._rotations[k])

    def _end_rest(self, first_moving: int) -> None:
        self._first_moving = first_moving
        t = np.asarray(self.times)
        before = int(np.searchsorted(t[:first_moving], t[first_moving] - REST_MARGIN_S, "right"))
        self._n_rest = max(1, before)
        rest = np.stack(self._rotations[: self._n_rest])
        self._joint_rest = [None]
        for s in range(1, len(self.parents)):
            p = self.parents[s]
            both = np.isfinite(rest[:, p, 0, 0]) & np.isfinite(rest[:, s, 0, 0])
            self._joint_rest.append(
                _mean_rotation(np.swapaxes(rest[both, p], -1, -2) @ rest[both, s])
                if np.any(both)
                else None
            )
        for k in range(self._n_rest, len(self._rotations)):
            self._count_turns(k)

    def _count_turns(self, k: int) -> None:
        rotations = self._rotations[k]
        for s in range(1, len(self.parents)):
            reference = self._joint_rest[s]
            p = self.parents[s]
            if reference is None or not (
                np.isfinite(rotations[p, 0, 0]) and np.isfinite(rotations[s, 0, 0])
            ):
                continue
            if matrix_angle(reference, rotations[p].T @ rotations[s]) >= MIN_JOINT_TURN:
                self._turned[s] += 1

    @property
    def progress(self) -> RecordingProgress:
        """The split of the frames so far."""
        n = len(self._rotations)
        if self._first_moving is None:
            span = self.times[-1] - self.times[0] if n else 0.0
            return RecordingProgress(n, False, 0, (0,) * len(self.parents), span)
        span = self.times[self._n_rest - 1] - self.times[0]
        return RecordingProgress(self._n_rest, True, n - self._n_rest, tuple(self._turned), span)


def recording_progress(
    camera_from_marker: ArrayLike, times: ArrayLike, parents: Sequence[int]
) -> RecordingProgress:
    """Split a whole puppet calibration recording (:class:`RecordingSplitter`).

    Parameters
    ----------
    camera_from_marker : array_like, shape (n, n_segments, 4, 4), metres
        Marker poses in segment order, NaN where not seen; the first frame shows the root.
    times : array_like, shape (n,), seconds
    parents : sequence of int
        Each segment's parent (-1 for the root).

    Returns
    -------
    RecordingProgress
    """
    splitter = RecordingSplitter(parents)
    for t, cfm in zip(
        np.asarray(times, dtype=np.float64), np.asarray(camera_from_marker), strict=True
    ):
        splitter.add(float(t), cfm)
    return splitter.progress


def _mean_rotation_or_nan(rotations: FloatArray) -> FloatArray:
    finite = rotations[np.all(np.isfinite(rotations), axis=(1, 2))]
    return _mean_rotation(finite) if len(finite) else np.full((3, 3), np.nan)


def calibrate_rig(
    rig: Rig,
    camera_from_marker: ArrayLike,
    n_rest_frames: int,
    name: str | None = None,
    extra_camera_from_marker: ArrayLike | None = None,
) -> CalibrationReport:
    """Estimate joint positions, bone lengths and marker placements (module docstring).

    Parameters
    ----------
    rig : Rig
        The nominal rig (topology, DOFs, marker ids and first guesses).
    camera_from_marker : array_like, shape (n_frames, n_segments, 4, 4), metres
        Marker poses in segment order; NaN where a marker was not seen.
    n_rest_frames : int
        The first ``n_rest_frames`` frames show the rest pose; the others are moved poses.
    name : str, optional
        Name of the calibrated rig (default: the nominal name).
    extra_camera_from_marker : array_like, shape (n_frames, n_markers - n_segments, 4, 4)
        The extra markers' poses (``Rig.markers`` order after the primaries); NaN where
        not seen. Step 4 of the module docstring.

    Returns
    -------
    CalibrationReport

    Raises
    ------
    RigError
        If a marker is never seen together with the root marker in the rest frames.
    """
    cfm = np.asarray(camera_from_marker, dtype=np.float64)
    n = rig.n_segments
    if cfm.ndim != 4 or cfm.shape[1:] != (n, 4, 4):
        raise RigError(f"marker poses: expected shape (n_frames, {n}, 4, 4), found {cfm.shape}")
    seen = np.all(np.isfinite(cfm), axis=(2, 3))
    rest = cfm[:n_rest_frames]
    moved = cfm[n_rest_frames:]
    nominal_sfm = rig.segment_from_marker
    rest_world = rest_pose(rig)
    segment_from_marker = nominal_sfm.copy()
    rest_spread = np.full(n, np.nan)
    alternatives: dict[int, FloatArray] = {}
    root_segment_from_camera = np.einsum(
        "ij,fjk->fik", nominal_sfm[0], invert_transform(np.nan_to_num(rest[:, 0]))
    )
    for s in range(1, n):
        both = seen[:n_rest_frames, 0] & seen[:n_rest_frames, s]
        if not np.any(both):
            raise RigError(
                f"rest frames: marker {rig.segments[s].marker_id} ({rig.segments[s].name}) "
                f"is never seen together with the root marker {rig.segments[0].marker_id}"
            )
        # root segment frame = this segment's frame at rest (parallel axes)
        rel = root_segment_from_camera[both] @ rest[both, s]
        clusters = _rotation_clusters(rel[:, :3, :3])
        mean = clusters[0]
        if len(clusters) > 1:
            alternatives[s] = clusters[1]
        rest_spread[s] = float(np.sqrt(np.mean(matrix_angle(mean, rel[:, :3, :3]) ** 2)))
        segment_from_marker[s, :3, :3] = mean
        # translation from the rest pose with the nominal joint positions (refined below)
        offset = rel[:, :3, 3].mean(axis=0) - rest_world[s, :3, 3] + rest_world[0, :3, 3]
        segment_from_marker[s, :3, 3] = offset
    joint_residual = np.full(n, np.nan)
    positions = [seg.position.copy() for seg in rig.segments]
    axes = [seg.axis.copy() for seg in rig.segments]
    if moved.shape[0] >= 2:
        # parents come first, so a parent's placement is final when its children need it
        for s in range(1, n):
            p = rig.segments[s].parent
            both = seen[n_rest_frames:, p] & seen[n_rest_frames:, s]
            if np.count_nonzero(both) < 2:
                continue
            marker_from_segment = invert_transform(segment_from_marker)
            # first guesses of the joint centre in each marker's frame
            guess_parent = (
                marker_from_segment[p, :3, :3] @ rig.segments[s].position
                + (marker_from_segment[p, :3, 3])
            )
            guess_child = marker_from_segment[s, :3, 3]
            rel = invert_transform(moved[both, p]) @ moved[both, s]
            if float(np.max(matrix_angle(rel[:1, :3, :3], rel[:, :3, :3]))) < MIN_JOINT_TURN:
                continue  # the joint never turned: its centre cannot be measured
            x_p, x_s, res = _joint_centre(moved[both, p], moved[both, s], guess_parent, guess_child)
            if rig.segments[s].dof == 1:
                # along a hinge's axis no marker pose tells where the joint is: keep the guess
                for x, guess, frame in ((x_p, guess_parent, p), (x_s, guess_child, s)):
                    axis = marker_from_segment[frame, :3, :3] @ rig.segments[s].axis
                    x -= float((x - guess) @ axis) * axis
            joint_residual[s] = res
            # segment origin at the joint: 0 = R x_s + t
            segment_from_marker[s, :3, 3] = -segment_from_marker[s, :3, :3] @ x_s
            positions[s] = segment_from_marker[p, :3, :3] @ x_p + segment_from_marker[p, :3, 3]
        cfs = moved @ invert_transform(segment_from_marker)
        parents = [max(seg.parent, 0) for seg in rig.segments]
        parent_from_child = np.swapaxes(cfs[:, parents, :3, :3], -1, -2) @ cfs[:, :, :3, :3]
        axes = hinge_axes(rig, parent_from_child, axes)
    segments = list(calibrated_rig(rig, positions, axes, segment_from_marker).segments)
    extra = rig.markers[n:]
    views = np.zeros(len(extra), dtype=np.int64)
    spread = np.full(len(extra), np.nan)
    unseen: list[int] = []
    placed: dict[int, FloatArray] = {}
    if extra:
        ecfm = (
            np.full((cfm.shape[0], len(extra), 4, 4), np.nan)
            if extra_camera_from_marker is None
            else np.asarray(extra_camera_from_marker, dtype=np.float64)
        )
        if ecfm.shape != (cfm.shape[0], len(extra), 4, 4):
            raise RigError(
                f"extra marker poses: expected shape ({cfm.shape[0]}, {len(extra)}, 4, 4), "
                f"found {ecfm.shape}"
            )
        extra_seen = np.all(np.isfinite(ecfm), axis=(2, 3))
        for k, (s, marker) in enumerate(extra):
            both = seen[:, s] & extra_seen[:, k]
            views[k] = int(np.count_nonzero(both))
            if not views[k]:
                unseen.append(marker.marker_id)
                continue
            rel = segment_from_marker[s] @ invert_transform(cfm[both, s]) @ ecfm[both, k]
            mean = _mean_rotation(rel[:, :3, :3])
            spread[k] = float(np.sqrt(np.mean(matrix_angle(mean, rel[:, :3, :3]) ** 2)))
            pose = np.eye(4)
            pose[:3, :3] = mean
            pose[:3, 3] = rel[:, :3, 3].mean(axis=0)
            placed[marker.marker_id] = pose
    segments = [
        replace(
            seg,
            extra_markers=tuple(
                replace(m, segment_from_marker=placed.get(m.marker_id, m.segment_from_marker))
                for m in seg.extra_markers
            ),
        )
        for seg in segments
    ]
    calibrated = rig.with_segments(tuple(segments), name=name)
    return CalibrationReport(
        calibrated,
        int(min(n_rest_frames, cfm.shape[0])),
        int(moved.shape[0]),
        joint_residual,
        rest_spread,
        views,
        spread,
        tuple(unseen),
        alternatives,
    )
