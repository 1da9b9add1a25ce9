"""Segment poses and joint angles from marker observations, with occlusion recovery.

Conventions (see :mod:`puppetcap.rig.kinematics`): metres, radians, column vectors,
``a_from_b``. Observations and results are in the camera frame. A marker gives a full
6-DOF pose, so a seen segment is ``camera_from_segment = camera_from_marker @
inv(segment_from_marker)``. A segment with several seen markers (a multi-face rig, or two
cameras) gets their estimates fused, weighted by how well each is seen
(:mod:`puppetcap.pose.fusion`); it is then seen as with one marker.

Segments whose marker is not seen are grouped into connected **components** of the rig
tree. Each component hangs from a seen parent (or contains the root) and is constrained
by its seen children (the component's *anchors*): an anchor's joint position must be
where the component's bones put it, and a hinge anchor's orientation must be its parent's
rotated about the hinge axis. What that determines:

- a hinge between a seen parent and a seen child: its angle (the child's joint lies on a
  circle about the hinge axis) -- paper Eq. 7;
- a 3-DOF segment with a seen hinge child: fully (the child's orientation fixes all but
  the hinge angle, the child's joint position fixes that) -- paper Eq. 8;
- a 3-DOF segment whose only seen children are 3-DOF: the bone direction to each child's
  joint; one child leaves the twist about that direction undetermined, two or more
  non-collinear children fix it (e.g. the chest from both upper arms);
- the root from three or more child joints (chest, both thighs: rigid point registration),
  or from the chest and one thigh with the paper's minimal-rotation assumption (Eq. 9-10);
- nothing at all for a component without anchors (e.g. a hidden forearm): predicted from
  the prior (recent frames), or unknown.

``method="general"`` solves every component by Levenberg-Marquardt over its unknown
degrees of freedom (joint rotations as local rotation vectors, hinge angles clamped to the
rig's limits, the root's position; anchors' hinge angles as extra unknowns). Residuals:
anchor joint positions (weighted by ``1 / position_sigma``) and hinge anchors'
orientations (``1 / rotation_sigma``). Starts: a one-segment component starts from the
closed form above (plus, for a 3-DOF segment with two or more ball-joint children, the
rotation best mapping their offsets onto the seen directions) and needs one run; larger
components start from the prior (or the rest pose), from each segment turned like its
nearest seen descendant, and (with the root) from the root pitched +-23 degrees, and the
best fit wins, with the ball joints' Euler YXZ limits (``limits_deg`` in the rig file) as a
soft tie-break (this removes the mirror-like solutions of a hidden pelvis and chest). The
damping pulls toward the start, not toward a prior pose, so exact data give exact angles.
A segment the data do not determine (a null direction of the Jacobian touches it) or
determine only poorly (1-sigma rotation uncertainty from the fit's covariance
``(J^T J)^-1`` above :data:`puppetcap.pose.kernel.MAX_INFERRED_SIGMA` = 0.05 rad, about 3
degrees, at the stated marker noise -- e.g. a hidden pelvis with one hidden thigh, whose
remaining joints lie within 3 cm of it) keeps the prior and is reported as predicted
(with a prior) or unknown, never as inferred. ``method="paper"`` uses the
closed forms of Eq. 7-10 where they apply (``PoseFrame.paper_applied``) and the general
solver for the other components. The work is done by :mod:`puppetcap.pose.kernel`
(numba).
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from puppetcap.pose import kernel
from puppetcap.pose.errors import PoseError
from puppetcap.pose.fusion import MarkerSet, fuse_segment_poses
from puppetcap.pose.states import PoseFrame
from puppetcap.rig.kinematics import invert_transform
from puppetcap.rig.model import Rig
from puppetcap.skeleton.model import FloatArray, IntArray

#: Default observation noise used to weight the residuals (1 mm, 1 degree).
POSITION_SIGMA = 1e-3
ROTATION_SIGMA = float(np.radians(1.0))

METHODS = ("general", "paper")


@dataclass(frozen=True, eq=False)
class RigArrays:
    """A rig as the arrays :mod:`puppetcap.pose.kernel` works on.

    Attributes
    ----------
    parent : ndarray, shape (n,), int
    dof : ndarray, shape (n,), int
    axis : ndarray, shape (n, 3)
    offset : ndarray, shape (n, 3), metres
    limits : ndarray, shape (n, 3, 2), radians
        Hinges: row 0 is the angle range; 3-DOF joints: Euler YXZ ranges (``-inf, inf``
        when unlimited).
    segment_from_marker : ndarray, shape (n, 4, 4)
        Primary markers.
    marker_from_segment : ndarray, shape (n, 4, 4)
        Primary markers.
    marker_row : dict of int to int
        Row of each marker id in ``all_marker_from_segment`` (every marker of the rig).
    all_marker_from_segment : ndarray, shape (n_markers, 4, 4)
    marker_segment : ndarray, shape (n_markers,), int
    """

    parent: IntArray
    dof: IntArray
    axis: FloatArray
    offset: FloatArray
    limits: FloatArray
    segment_from_marker: FloatArray
    marker_from_segment: FloatArray
    marker_row: dict[int, int]
    all_marker_from_segment: FloatArray
    marker_segment: IntArray

    @property
    def kernel_rig(self) -> kernel.KernelRig:
        """Return the arrays the kernel's functions take, as one :class:`~kernel.KernelRig`."""
        return kernel.KernelRig(self.parent, self.dof, self.axis, self.offset, self.limits)


@functools.lru_cache(maxsize=64)
def rig_arrays(rig: Rig) -> RigArrays:
    """Return the kernel's arrays for ``rig`` (cached per rig object)."""
    limits = np.tile([-np.inf, np.inf], (rig.n_segments, 3, 1))
    for s, seg in enumerate(rig.segments):
        if seg.limits is not None:
            limits[s, : seg.limits.shape[0]] = seg.limits
    sfm = rig.segment_from_marker
    return RigArrays(
        rig.parents.astype(np.int64),
        np.array([s.dof for s in rig.segments], dtype=np.int64),
        np.stack([s.axis for s in rig.segments]),
        np.stack([s.position for s in rig.segments]),
        limits,
        sfm,
        invert_transform(sfm),
        {marker_id: k for k, marker_id in enumerate(rig.all_marker_ids)},
        invert_transform(rig.all_segment_from_marker),
        rig.marker_segments,
    )


def _check_method(method: str) -> bool:
    if method not in METHODS:
        raise PoseError(f"method: expected one of {', '.join(METHODS)}, found {method!r}")
    return method == "paper"


def segment_poses_from_markers(
    rig: Rig, camera_from_marker: Mapping[int, ArrayLike] | MarkerSet
) -> tuple[FloatArray, np.ndarray]:
    """``camera_from_segment`` of the segments with a seen marker (several fused).

    Parameters
    ----------
    rig : Rig
    camera_from_marker : dict of int to array_like, shape (4, 4), metres, or MarkerSet
        Marker poses by marker id, or a :class:`~puppetcap.pose.fusion.MarkerSet` (with
        weights; ids may repeat, as from two cameras); ids not on the rig are ignored.

    Returns
    -------
    camera_from_segment : ndarray, shape (n_segments, 4, 4)
        NaN for unseen segments.
    seen : ndarray, shape (n_segments,), bool
    """
    arrays = rig_arrays(rig)
    if not isinstance(camera_from_marker, MarkerSet):
        on_rig = {int(k): v for k, v in camera_from_marker.items() if int(k) in arrays.marker_row}
        markers = MarkerSet.from_mapping(on_rig)
    else:
        markers = camera_from_marker
    rows = np.array([arrays.marker_row.get(int(i), -1) for i in markers.marker_ids], np.int64)
    keep = rows >= 0
    if not keep.all():
        rows = rows[keep]
        markers = MarkerSet(
            markers.marker_ids[keep], markers.camera_from_marker[keep], markers.weights[keep]
        )
    estimates = markers.camera_from_marker @ arrays.all_marker_from_segment[rows]
    return fuse_segment_poses(
        rig.n_segments, arrays.marker_segment[rows], estimates, markers.weights
    )


def _prior_arrays(rig: Rig, prior: PoseFrame | None) -> tuple[FloatArray, np.ndarray, FloatArray]:
    joint = np.broadcast_to(np.eye(3), (rig.n_segments, 3, 3)).copy()
    valid = np.zeros(rig.n_segments, dtype=bool)
    root: FloatArray = np.zeros(3)
    if prior is not None:
        rot = prior.parent_from_child[:, :3, :3]
        valid = np.all(np.isfinite(rot), axis=(1, 2))
        joint[valid] = rot[valid]
        if valid[0]:
            root = prior.camera_from_segment[0, :3, 3].copy()
    return joint, valid, root


def solve_pose(
    rig: Rig,
    camera_from_marker: Mapping[int, ArrayLike] | MarkerSet,
    method: str = "general",
    prior: PoseFrame | None = None,
    position_sigma: float = POSITION_SIGMA,
    rotation_sigma: float = ROTATION_SIGMA,
) -> PoseFrame:
    """Segment poses, joint rotations, Euler YXZ angles and states for one frame.

    Parameters
    ----------
    rig : Rig
    camera_from_marker : dict of int to array_like, shape (4, 4), metres, or MarkerSet
        Pose of each seen marker in the camera frame, keyed by marker id (or a weighted
        :class:`~puppetcap.pose.fusion.MarkerSet`; see :func:`segment_poses_from_markers`).
    method : {"general", "paper"}
        Occlusion recovery (see the module docstring).
    prior : PoseFrame, optional
        A pose to start from and to predict undeterminable segments from (e.g. the
        previous frame, or :meth:`PoseTracker.predict`). Without it, hidden segments start
        at the rest pose and undeterminable ones are unknown.
    position_sigma : float, metres
    rotation_sigma : float, radians
        Observation noise used to weight position against orientation residuals.

    Returns
    -------
    PoseFrame
    """
    use_paper = _check_method(method)
    camera_from_segment, seen = segment_poses_from_markers(rig, camera_from_marker)
    return _solve_one(
        rig, camera_from_segment, seen, use_paper, prior, position_sigma, rotation_sigma
    )


def _solve_one(
    rig: Rig,
    camera_from_segment: FloatArray,
    seen: np.ndarray,
    use_paper: bool,
    prior: PoseFrame | None,
    position_sigma: float,
    rotation_sigma: float,
) -> PoseFrame:
    a = rig_arrays(rig)
    n = rig.n_segments
    obs_rot = np.where(seen[:, None, None], camera_from_segment[:, :3, :3], 0.0)
    obs_pos = np.where(seen[:, None], camera_from_segment[:, :3, 3], 0.0)
    prior_joint, prior_valid, prior_root = _prior_arrays(rig, prior)
    rot = np.empty((n, 3, 3))
    pos = np.empty((n, 3))
    state = np.empty(n, dtype=np.int64)
    paper = np.empty(n, dtype=bool)
    kernel.solve_frame(
        a.kernel_rig,
        kernel.Observed(seen, obs_rot, obs_pos),
        kernel.Prior(prior_joint, prior_valid, prior_root),
        kernel.Settings(use_paper, position_sigma, rotation_sigma),
        kernel.Solution(rot, pos, state, paper),
    )
    return pose_frame_from_arrays(rig, rot, pos, state, paper)


def solve_poses(
    rig: Rig,
    camera_from_marker: ArrayLike,
    method: str = "general",
    position_sigma: float = POSITION_SIGMA,
    rotation_sigma: float = ROTATION_SIGMA,
) -> PoseFrame:
    """Batched :func:`solve_pose` for independent frames (keyframe mode, no prior).

    Parameters
    ----------
    rig : Rig
    camera_from_marker : array_like, shape (n_frames, n_segments, 4, 4), metres
        Marker poses in segment order (``rig.marker_ids``); NaN for unseen markers.
    method : {"general", "paper"}

    Returns
    -------
    PoseFrame
        Every field with a leading ``n_frames`` axis.
    """
    use_paper = _check_method(method)
    a = rig_arrays(rig)
    cfm = np.asarray(camera_from_marker, dtype=np.float64)
    if cfm.ndim != 4 or cfm.shape[1:] != (rig.n_segments, 4, 4):
        raise PoseError(
            f"camera_from_marker: expected shape (n_frames, {rig.n_segments}, 4, 4), "
            f"found {cfm.shape}"
        )
    seen = np.all(np.isfinite(cfm), axis=(2, 3))
    cfs = cfm @ a.marker_from_segment
    obs_rot = np.where(seen[..., None, None], cfs[..., :3, :3], 0.0)
    obs_pos = np.where(seen[..., None], cfs[..., :3, 3], 0.0)
    rot, pos, state, paper = kernel.solve_frames(
        a.kernel_rig,
        kernel.Observed(seen, obs_rot, obs_pos),
        kernel.Settings(use_paper, position_sigma, rotation_sigma),
    )
    return pose_frame_from_arrays(rig, rot, pos, state, paper)


def pose_frame_from_arrays(
    rig: Rig, rot: FloatArray, pos: FloatArray, seg_state: np.ndarray, paper: np.ndarray
) -> PoseFrame:
    """Assemble a :class:`PoseFrame` (no or one leading frame axis) from segment poses.

    Parameters
    ----------
    rig : Rig
    rot : ndarray, shape ([n_frames,] n_segments, 3, 3)
    pos : ndarray, shape ([n_frames,] n_segments, 3), metres
    seg_state : ndarray, shape ([n_frames,] n_segments), int (JointState)
    paper : ndarray, shape ([n_frames,] n_segments), bool
    """
    a = rig_arrays(rig)
    single = seg_state.ndim == 1
    states = np.ascontiguousarray(seg_state[None] if single else seg_state, dtype=np.int64)
    cfs, pfc, angles, quats, joint_state = kernel.assemble(
        a.parent,
        a.dof,
        a.axis,
        np.ascontiguousarray(rot[None] if single else rot),
        np.ascontiguousarray(pos[None] if single else pos),
        states,
    )
    if single:
        return PoseFrame(cfs[0], pfc[0], angles[0], quats[0], states[0], joint_state[0], paper)
    return PoseFrame(cfs, pfc, angles, quats, states, joint_state, paper)
