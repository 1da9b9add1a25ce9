"""Puppet calibration on the marker corners: a bundle adjustment of the whole puppet.

Conventions: see :mod:`puppetcap.rig.model` (metres, radians, ``a_from_b``, at the rest
pose every segment frame is parallel to the root's) and :mod:`puppetcap.capture` (OpenCV
camera frame; marker corners in ArUco order, :func:`~puppetcap.capture.ippe.marker_object_points`).
Rotation parameters are rotation vectors (axis times angle, radians).

:func:`puppetcap.rig.calibrate.calibrate_rig` fits joint centres from per-marker poses.
A marker's pose is least sure along the line of sight (its depth, and its tilt towards the
camera, the IPPE ambiguity), so a joint that bends towards the camera (a knee, an elbow)
gets a biased pivot. Here the puppet's kinematic chain is fitted to the detected corners
themselves, in every frame at once:

- **unknowns shared by all frames**: each joint's position in its parent segment's frame,
  each marker's placement on its segment (``segment_from_marker``, rotation and
  translation; the root marker keeps its placement: it defines the root frame) and each
  hinge's axis;
- **unknowns per frame**: ``camera_from_root`` (rotation and translation) and each joint's
  ``parent_from_child`` rotation (3 DOF; a hinge turns about its axis only, 1 DOF, which
  is what pins an elbow or a knee bending towards the camera; in the rest frames every
  joint rotation is the identity, which fixes the markers' rotations on their segments);
- **residuals**: each seen corner's reprojection error, in pixels, through the camera's
  intrinsics (the observed corners are undistorted once with the camera's full OpenCV
  model, so any distortion model works), under a robust loss (Cauchy, scale
  :data:`CORNER_SCALE_PX`) so that a mis-detected corner barely pulls the fit; plus a weak
  pull (:data:`POSITION_PRIOR_M`) of the shared positions toward the first guess, which
  only decides what the images cannot (a hinge joint's position along its axis).

The first guess is the pivot solution of ``calibrate_rig``. Per frame, the first guesses
of the rotations come from the marker poses; a frame is first fitted alone (shared
unknowns held), views still off by :data:`OUTLIER_PX` are left out, then everything is
fitted together: Levenberg-Marquardt on the Cauchy-reweighted normal equations, the
per-frame unknowns eliminated frame by frame (Schur complement), so a step costs a small
dense solve however many frames there are. A marker that showed two orientations at rest
(``CalibrationReport.rest_alternatives``: the IPPE ambiguity flipped some of its rest
poses) is fitted from each for :data:`TRIAL_ITERATIONS` of the joint fit, and the one
whose corners fit better goes on (the frames fitted alone cannot tell: their shared
unknowns are the pivots', measured with the first orientation). At most
:data:`MAX_FRAMES` frames are fitted, the rest pose getting at most
:data:`MAX_REST_SHARE` of them. Along a hinge's axis the corners cannot place
its joint (that direction changes no corner): there it keeps the first guess. Bone lengths,
hinge axes and the calibrated rig follow from the fitted joint positions as in
``calibrate_rig`` (:func:`puppetcap.rig.calibrate.calibrated_rig`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import cv2
import numpy as np
from numpy.typing import ArrayLike
from threadpoolctl import threadpool_limits

from puppetcap.capture.camera import CameraModel
from puppetcap.capture.errors import CaptureError
from puppetcap.capture.ippe import marker_object_points
from puppetcap.rig.calibrate import MIN_JOINT_TURN, CalibrationReport, calibrated_rig
from puppetcap.rig.kinematics import invert_transform
from puppetcap.rig.model import Rig
from puppetcap.skeleton.model import FloatArray
from puppetcap.skeleton.rotations import matrix_angle, quaternion_from_matrix

#: Scale of the robust loss on corner residuals (pixels): beyond it a corner counts less.
CORNER_SCALE_PX = 1.0
#: Standard deviation of the pull of joint positions and marker offsets toward the first
#: guess (metres): weak, it only fixes directions the corners leave free.
POSITION_PRIOR_M = 0.02
#: Standard deviation of the pull of a hinge's axis toward the first guess (radians).
AXIS_PRIOR_RAD = 1.0
#: Largest number of frames fitted (evenly spread over the rest and the moved frames).
MAX_FRAMES = 150
#: Largest share of :data:`MAX_FRAMES` for the rest frames (the moved frames measure the
#: joints: with a 3 s rest in the studio's test video, an even spread over every frame
#: fitted 35 rest and 115 moved frames).
MAX_REST_SHARE = 0.1
#: Corner residual (pixels, RMS over a marker's corners) above which a marker's view is
#: left out of the joint fit after the per-frame fit (a mis-detection or a lost track).
OUTLIER_PX = 4.0
#: The fit stops when an iteration lowers the cost by less than this fraction of it.
CONVERGED = 1e-5
#: Most iterations of the fit of everything together.
JOINT_ITERATIONS = 30
#: Share of the frames fitted alone in the progress reported (the rest: the joint fit).
FRAMES_SHARE = 0.3
#: Iterations of the fit of everything together from each first guess, when a marker's rest
#: orientation is ambiguous (``CalibrationReport.rest_alternatives``), before the one whose
#: corners fit best goes on. After the frames fitted alone the wrong orientation can look
#: better (its marker placements and joint positions were measured with it); after six
#: joint iterations the right one's corner cost was half the other's (studio test video).
TRIAL_ITERATIONS = 6


@dataclass(frozen=True, eq=False)
class BundleReport:
    """The corner-level calibration.

    Attributes
    ----------
    rig : Rig
        The calibrated rig.
    initial : CalibrationReport
        The pivot solution it started from.
    n_rest_frames, n_moved_frames : int
        Frames fitted.
    rms_px : float, pixels
        RMS corner reprojection error of the inlier views after the fit.
    rms_px_initial : float, pixels
        The same before the joint fit (after the per-frame fit on the first guess).
    n_views, n_outlier_views : int
        Marker views fitted, and those left out as outliers.
    camera_from_segment : ndarray, shape (n_frames, n_segments, 4, 4), metres
        The fitted puppet pose in every fitted frame.
    """

    rig: Rig
    initial: CalibrationReport
    n_rest_frames: int
    n_moved_frames: int
    rms_px: float
    rms_px_initial: float
    n_views: int
    n_outlier_views: int
    camera_from_segment: FloatArray


def _exp(rotvec: FloatArray) -> FloatArray:
    """Rotation matrices of rotation vectors, shape (..., 3) -> (..., 3, 3) (Rodrigues)."""
    theta = np.linalg.norm(rotvec, axis=-1)[..., None, None]
    k = np.zeros(rotvec.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2] = -rotvec[..., 2], rotvec[..., 1]
    k[..., 1, 0], k[..., 1, 2] = rotvec[..., 2], -rotvec[..., 0]
    k[..., 2, 0], k[..., 2, 1] = -rotvec[..., 1], rotvec[..., 0]
    small = theta < 1e-8
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0, np.sin(safe) / safe)
    b = np.where(small, 0.5, (1.0 - np.cos(safe)) / safe**2)
    return np.eye(3) + a * k + b * (k @ k)


class _Problem:
    """Parameters, model and residuals of the bundle adjustment.

    Unknowns: ``shared`` (positions, marker rotation vectors, marker translations of
    segments 1..n-1, shape (9 (n - 1),)) and ``per_frame`` (shape (F, 6 + 3 (n - 1)): root
    rotation vector and translation, then joint rotation vectors; the joint entries of rest
    frames stay zero). Rotations are applied on the right of the first guesses.
    """

    def __init__(
        self,
        rig: Rig,
        normalised: FloatArray,
        seen: np.ndarray,
        moved: np.ndarray,
        focal: FloatArray,
        positions0: FloatArray,
        segment_from_marker0: FloatArray,
        root0: FloatArray,
        joints0: FloatArray,
        axes0: FloatArray,
    ) -> None:
        self.n = rig.n_segments
        self.parents = [seg.parent for seg in rig.segments]
        self.normalised = normalised  # (F, n, 4, 2)
        self.focal = focal
        self.moved = moved  # (F,) bool
        self.positions0 = positions0  # (n, 3)
        self.sfm0 = segment_from_marker0  # (n, 4, 4)
        self.root0 = root0  # (F, 4, 4)
        self.joints0 = joints0  # (F, n, 3, 3)
        self.corners = np.stack([marker_object_points(seg.marker_size) for seg in rig.segments])
        n = self.n
        self.hinges = [s for s, seg in enumerate(rig.segments) if seg.dof == 1 and s > 0]
        self.axes0 = axes0  # (n, 3), the hinges' axes in the parent's (= the child's) frame
        # a hinge's first-guess angle: the turn of its first-guess rotation about the axis
        q = quaternion_from_matrix(joints0)
        self.angles0 = np.zeros(joints0.shape[:2])
        for h in self.hinges:
            self.angles0[:, h] = 2.0 * np.arctan2(q[:, h, 1:] @ axes0[h], q[:, h, 0])
        self.n_shared = 9 * (n - 1) + 3 * len(self.hinges)
        self.n_per_frame = 6 + 3 * (n - 1)
        # per-frame unknowns held at zero: every joint in the rest frames, and a hinge's
        # second and third rotation entries (it turns about its axis only)
        self.fixed = np.zeros((len(moved), self.n_per_frame), dtype=bool)
        self.fixed[~moved, 6:] = True
        for h in self.hinges:
            self.fixed[:, 6 + 3 * (h - 1) + 1 : 6 + 3 * h] = True
        weights = np.zeros(self.n_shared)
        weights[: 3 * (n - 1)] = 1.0 / POSITION_PRIOR_M
        weights[6 * (n - 1) : 9 * (n - 1)] = 1.0 / POSITION_PRIOR_M
        weights[9 * (n - 1) :] = 1.0 / AXIS_PRIOR_RAD
        self.prior_weights = weights
        subtree = [self._subtree(rig, k) for k in range(n)]
        self.shared_segments = (
            [subtree[k] for k in range(1, n) for _ in range(3)]
            + [[k] for k in range(1, n) for _ in range(3)] * 2
            + [subtree[h] for h in self.hinges for _ in range(3)]
        )
        self.marker_column = np.zeros(self.n_shared, dtype=bool)
        self.marker_column[3 * (n - 1) : 9 * (n - 1)] = True
        self.set_views(seen)

    @staticmethod
    def _subtree(rig: Rig, segment: int) -> list[int]:
        """Return ``segment`` and every segment below it in the chain."""
        out = [segment]
        for child in rig.children(segment):
            out += _Problem._subtree(rig, child)
        return out

    def by_frame(self, values: FloatArray) -> FloatArray:
        """Per-view rows ``values`` (n_views, 8, k) laid out per frame: (F, 8 n, k), zero-padded."""
        out = np.zeros((len(self.moved), self.n, 8, values.shape[-1]))
        out[self.view_frame, self.view_slot] = values
        return out.reshape(len(self.moved), 8 * self.n, values.shape[-1])

    def axes(self, shared: FloatArray) -> FloatArray:
        """Return the hinge axes (n, 3) of ``shared`` (others: the first guess)."""
        axes = self.axes0.copy()
        if self.hinges:
            turns = _exp(shared[9 * (self.n - 1) :].reshape(-1, 3))
            axes[self.hinges] = np.einsum("hij,hj->hi", turns, self.axes0[self.hinges])
        return axes

    def set_views(self, seen: np.ndarray) -> None:
        """Fit the views ``seen`` (shape (F, n) bool)."""
        self.seen = seen
        self.view_frame, self.view_segment = np.nonzero(seen)
        # each view's place among its frame's views
        self.view_slot = np.cumsum(seen, axis=1)[self.view_frame, self.view_segment] - 1
        # the views each shared unknown moves: a joint's position or a hinge's axis, the
        # views of the segments it carries; a marker's placement, that marker's views
        self.shared_views = [
            np.flatnonzero(np.isin(self.view_segment, segments))
            for segments in self.shared_segments
        ]

    def start(self) -> tuple[FloatArray, FloatArray]:
        """Return the first guess: ``shared``, ``per_frame``."""
        n = self.n
        shared = np.concatenate(
            [
                self.positions0[1:].reshape(-1),
                np.zeros(3 * (n - 1)),
                self.sfm0[1:, :3, 3].reshape(-1),
                np.zeros(3 * len(self.hinges)),
            ]
        )
        per_frame = np.zeros((len(self.moved), self.n_per_frame))
        per_frame[:, 3:6] = self.root0[:, :3, 3]
        return shared, per_frame

    def unpack(
        self, shared: FloatArray, per_frame: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Return positions (n, 3), segment_from_marker (n, 4, 4), camera_from_segment."""
        n = self.n
        positions = self.positions0.copy()
        positions[1:] = shared[: 3 * (n - 1)].reshape(n - 1, 3)
        sfm = self.marker_placements(shared)
        n_frames = len(self.moved)
        turns = per_frame[:, 6:].reshape(n_frames, n - 1, 3)
        joints = self.joints0[:, 1:] @ _exp(turns)
        axes = self.axes(shared)
        for h in self.hinges:
            angle = self.angles0[:, h] + turns[:, h - 1, 0]
            joints[:, h - 1] = _exp(angle[:, None] * axes[h])
        rot = np.empty((n_frames, n, 3, 3))
        pos = np.empty((n_frames, n, 3))
        rot[:, 0] = self.root0[:, :3, :3] @ _exp(per_frame[:, :3])
        pos[:, 0] = per_frame[:, 3:6]
        for s in range(1, n):
            p = self.parents[s]
            rot[:, s] = rot[:, p] @ joints[:, s - 1]
            pos[:, s] = pos[:, p] + rot[:, p] @ positions[s]
        cfs = np.zeros((n_frames, n, 4, 4))
        cfs[..., :3, :3], cfs[..., :3, 3], cfs[..., 3, 3] = rot, pos, 1.0
        return positions, sfm, cfs

    def marker_placements(self, shared: FloatArray) -> FloatArray:
        """Return ``segment_from_marker`` (n, 4, 4) of ``shared`` (what :meth:`unpack` gives)."""
        n = self.n
        sfm = self.sfm0.copy()
        sfm[1:, :3, :3] = self.sfm0[1:, :3, :3] @ _exp(
            shared[3 * (n - 1) : 6 * (n - 1)].reshape(n - 1, 3)
        )
        sfm[1:, :3, 3] = shared[6 * (n - 1) : 9 * (n - 1)].reshape(n - 1, 3)
        return sfm

    def residuals(self, shared: FloatArray, per_frame: FloatArray) -> FloatArray:
        """Reprojection errors, shape (n_views, 8), pixels."""
        _, sfm, cfs = self.unpack(shared, per_frame)
        return self.project(cfs, sfm)

    def project(
        self, cfs: FloatArray, sfm: FloatArray, views: np.ndarray | None = None
    ) -> FloatArray:
        """Reprojection errors (n_views, 8), pixels, of a puppet pose and marker placements.

        ``cfs`` (F, n, 4, 4) is ``camera_from_segment``, ``sfm`` (n, 4, 4) each marker's
        ``segment_from_marker``; ``views`` (indices) limits the answer to those views.
        """
        f, s = self.view_frame, self.view_segment
        if views is not None:
            f, s = f[views], s[views]
        camera_from_marker = cfs[f, s] @ sfm[s]
        points = (
            self.corners[s] @ np.swapaxes(camera_from_marker[:, :3, :3], 1, 2)
            + camera_from_marker[:, None, :3, 3]
        )
        z = np.maximum(points[..., 2:], 1e-6)
        return ((points[..., :2] / z - self.normalised[f, s]) * self.focal).reshape(-1, 8)

    def frame_costs(self, shared: FloatArray, per_frame: FloatArray) -> FloatArray:
        """Return each frame's robust corner cost, shape (F,)."""
        r = self.residuals(shared, per_frame)
        c2 = CORNER_SCALE_PX**2
        per_view = 0.5 * c2 * np.sum(np.log1p(r**2 / c2), axis=1)
        out = np.zeros(len(self.moved))
        np.add.at(out, self.view_frame, per_view)
        return out

    def prior(self, shared: FloatArray) -> FloatArray:
        """Return the pull toward the first guess of the shared unknowns (unitless)."""
        start, _ = self.start()
        out: FloatArray = self.prior_weights * (shared - start)
        return out

    def fit(
        self,
        shared: FloatArray,
        per_frame: FloatArray,
        fit_shared: bool,
        iterations: int,
        on_iteration: Callable[[int], None] | None = None,
    ) -> tuple[FloatArray, FloatArray]:
        """Levenberg-Marquardt with Cauchy reweighting, the frames eliminated (Schur complement).

        The Jacobian is taken by forward differences: one evaluation per per-frame unknown
        (all frames at once: frames share no residuals) and one per shared unknown, on the
        views it moves only (a marker's placement moves its own views and no pose).
        ``on_iteration`` is called with the number of each iteration done. It stops when
        an iteration lowers the cost by less than :data:`CONVERGED` of it.
        """
        n_frames, n_p = per_frame.shape
        frame_of = self.view_frame
        joint_cols = self.fixed
        n_s = self.n_shared if fit_shared else 0
        prior_rows = np.diag(self.prior_weights) if fit_shared else np.zeros((0, 0))

        def cost_of(r: FloatArray, pr: FloatArray) -> float:
            c2 = CORNER_SCALE_PX**2
            return float(0.5 * c2 * np.sum(np.log1p(r**2 / c2)) + 0.5 * np.sum(pr**2))

        lam = 1e-3
        r = self.residuals(shared, per_frame)
        pr = self.prior(shared) if fit_shared else np.zeros(0)
        cost = cost_of(r, pr)
        for iteration in range(iterations):
            w = 1.0 / (1.0 + (r / CORNER_SCALE_PX) ** 2)  # Cauchy IRLS weights (n_views, 8)
            h = 1e-6
            j_frames = np.zeros((len(frame_of), 8, n_p))
            for k in np.nonzero(~np.all(joint_cols, axis=0))[0]:  # columns held everywhere: 0
                step = per_frame.copy()
                step[:, k] += h
                j_frames[:, :, k] = (self.residuals(shared, step) - r) / h
            j_frames *= ~joint_cols[frame_of][:, None, :]
            j_shared = np.zeros((len(frame_of), 8, n_s))
            _, _, cfs = self.unpack(shared, per_frame)
            for k in range(n_s):
                step = shared.copy()
                step[k] += h
                views = self.shared_views[k]
                if self.marker_column[k]:  # a marker's placement: its own views, same pose
                    moved_r = self.project(cfs, self.marker_placements(step), views)
                else:
                    _, sfm, step_cfs = self.unpack(step, per_frame)
                    moved_r = self.project(step_cfs, sfm, views)
                j_shared[views, :, k] = (moved_r - r[views]) / h
            # per frame (its views' rows side by side): the normal equations' blocks
            jf = self.by_frame(j_frames)
            wj_f = np.swapaxes(self.by_frame(j_frames * w[..., None]), 1, 2)  # (F, n_p, rows)
            h_ff = wj_f @ jf
            g_f = (wj_f @ self.by_frame(r[..., None]))[..., 0]
            h_fs = wj_f @ self.by_frame(j_shared)
            j_flat = j_shared.reshape(8 * len(frame_of), n_s)
            h_ss = (j_flat * w.reshape(-1, 1)).T @ j_flat + prior_rows.T @ prior_rows
            g_s = j_flat.T @ (w * r).reshape(-1) + prior_rows.T @ pr
            fixed = joint_cols
            while True:
                a_ff = h_ff + (lam * np.einsum("fii->fi", h_ff) + 1e-6)[..., None] * np.eye(n_p)
                a_ff = (
                    a_ff * ~fixed[:, :, None] * ~fixed[:, None, :] + np.eye(n_p) * fixed[:, :, None]
                )
                inv_ff = np.linalg.inv(a_ff)
                if n_s:
                    a_ss = h_ss + np.diag(lam * np.diag(h_ss) + 1e-6)
                    fs = inv_ff @ h_fs  # (F, P, S)
                    h_flat = h_fs.reshape(n_frames * n_p, n_s)
                    schur = a_ss - h_flat.T @ fs.reshape(-1, n_s)
                    rhs = g_s - h_flat.T @ (inv_ff @ g_f[..., None]).reshape(-1)
                    d_s = -np.linalg.solve(schur, rhs)
                    d_f = -(inv_ff @ (g_f + h_fs @ d_s)[..., None])[..., 0]
                else:
                    d_s = np.zeros(0)
                    d_f = -(inv_ff @ g_f[..., None])[..., 0]
                d_f[fixed] = 0.0
                new_shared = shared + (d_s if n_s else 0.0)
                new_frames = per_frame + d_f
                r_new = self.residuals(new_shared, new_frames)
                pr_new = self.prior(new_shared) if fit_shared else np.zeros(0)
                new_cost = cost_of(r_new, pr_new)
                if new_cost < cost:
                    break
                lam *= 10.0
                if lam > 1e8:
                    return shared, per_frame
            converged = cost - new_cost < CONVERGED * cost
            if on_iteration is not None:
                on_iteration(iteration + 1)
            shared, per_frame, r, pr, cost = new_shared, new_frames, r_new, pr_new, new_cost
            lam = max(lam / 10.0, 1e-7)
            if converged:
                break
        return shared, per_frame


def _hinge_angle_from_position(
    initial: Rig,
    hinge: int,
    cfm: FloatArray,
    seen: np.ndarray,
) -> FloatArray:
    """Return a hinge's angle per frame from where its marker is about the joint.

    The child marker's position in the parent segment's frame, less the joint's, turned
    about the hinge axis from its place at rest (``segment_from_marker``'s translation);
    NaN where the marker or its parent's is not seen.
    """
    parent = initial.segments[hinge].parent
    msf = invert_transform(initial.segment_from_marker)
    camera_from_parent = cfm[:, parent] @ msf[parent]
    marker = (
        np.einsum(
            "fij,fj->fi", invert_transform(camera_from_parent)[:, :3, :3], cfm[:, hinge, :3, 3]
        )
        + invert_transform(camera_from_parent)[:, :3, 3]
    )
    axis = initial.segments[hinge].axis
    now = marker - initial.segments[hinge].position
    rest = initial.segments[hinge].segment_from_marker[:3, 3]
    now = now - np.outer(now @ axis, axis)
    rest = rest - (rest @ axis) * axis
    angle = np.arctan2(np.cross(rest, now) @ axis, now @ rest)
    return np.where(seen[:, hinge] & seen[:, parent], angle, np.nan)


def _first_guess(initial: Rig, cfm: FloatArray, seen: np.ndarray) -> tuple[FloatArray, FloatArray]:
    """``camera_from_root`` (F, 4, 4) and joint rotations (F, n, 3, 3) from marker poses."""
    n_frames, n = seen.shape
    msf = invert_transform(initial.segment_from_marker)
    cfs = np.where(seen[..., None, None], cfm @ msf, np.nan)
    root = np.tile(np.eye(4), (n_frames, 1, 1))
    joints = np.tile(np.eye(3), (n_frames, n, 1, 1))
    last_root: FloatArray | None = None
    for f in range(n_frames):
        if seen[f, 0]:
            root[f] = cfs[f, 0]
        elif last_root is not None:
            root[f] = last_root
        last_root = root[f]
        for s in range(1, n):
            p = initial.segments[s].parent
            if seen[f, s] and seen[f, p]:
                joints[f, s] = cfs[f, p, :3, :3].T @ cfs[f, s, :3, :3]
            elif f > 0:
                joints[f, s] = joints[f - 1, s]
    return root, joints


@dataclass
class _Solution:
    """One start's fit: the fitted unknowns and how well the corners agree."""

    positions: FloatArray
    segment_from_marker: FloatArray
    axes: FloatArray
    camera_from_segment: FloatArray
    rms_px: float
    rms_px_initial: float
    n_outliers: int
    cost: float


@dataclass
class _FramesFitted:
    """A first guess with every frame fitted alone (step 1 of :func:`_solve`)."""

    problem: _Problem
    shared: FloatArray
    per_frame: FloatArray
    rms_px: float
    n_outliers: int
    cost: float  # over every view (comparable between first guesses)


def _fit_frames(
    rig: Rig,
    start: Rig,
    normalised: FloatArray,
    cfm: FloatArray,
    seen: np.ndarray,
    moved: np.ndarray,
    focal: FloatArray,
) -> _FramesFitted:
    """Fit each frame alone from the first guess ``start`` (the shared unknowns held).

    Twice: a hinge's angle first guessed from the marker orientations, and from the child
    marker's position about the joint (a marker pose flipped by the IPPE ambiguity gives a
    wrong orientation but about the right position); each frame keeps the better fit. The
    views still off by :data:`OUTLIER_PX` are then left out.
    """
    root0, joints0 = _first_guess(start, cfm, seen)
    joints0[~moved] = np.eye(3)
    problem = _Problem(
        rig,
        normalised,
        seen,
        moved,
        focal,
        np.stack([seg.position for seg in start.segments]),
        start.segment_from_marker,
        root0,
        joints0,
        np.stack([seg.axis for seg in start.segments]),
    )
    shared, per_frame = problem.start()
    by_position = per_frame.copy()
    for h in problem.hinges:
        slot = 6 + 3 * (h - 1)
        by_position[:, slot] = _hinge_angle_from_position(start, h, cfm, seen)
        by_position[:, slot] = np.where(
            np.isfinite(by_position[:, slot]), by_position[:, slot] - problem.angles0[:, h], 0.0
        )
    _, per_frame = problem.fit(shared, per_frame, fit_shared=False, iterations=10)
    _, by_position = problem.fit(shared, by_position, fit_shared=False, iterations=10)
    better = problem.frame_costs(shared, by_position) < problem.frame_costs(shared, per_frame)
    per_frame[better] = by_position[better]
    cost = float(problem.frame_costs(shared, per_frame).sum())
    per_view = np.sqrt(np.mean(problem.residuals(shared, per_frame) ** 2, axis=1))
    inlier = per_view < OUTLIER_PX
    rms_initial = float(np.sqrt(np.mean(per_view[inlier] ** 2)))
    kept = np.zeros_like(seen)
    kept[problem.view_frame[inlier], problem.view_segment[inlier]] = True
    problem.set_views(kept)
    return _FramesFitted(
        problem, shared, per_frame, rms_initial, int(np.count_nonzero(~inlier)), cost
    )


def _trial(
    fitted: _FramesFitted, iterations: int, on_iteration: Callable[[int], None] | None = None
) -> _FramesFitted:
    """Fit everything together from one first guess for a few ``iterations`` (step 2)."""
    shared, per_frame = fitted.problem.fit(
        fitted.shared, fitted.per_frame, True, iterations, on_iteration
    )
    return replace(fitted, shared=shared, per_frame=per_frame)


def _better(one: _FramesFitted, other: _FramesFitted) -> bool:
    """Whether ``one`` (fitted together for a while) explains the corners better than ``other``.

    Compared on the robust corner cost of the views both kept (a view one fit left out as
    an outlier would count against the other only), without the pull toward each one's
    own first guess.
    """
    common = one.problem.seen & other.problem.seen
    costs = []
    for fitted in (one, other):
        kept = fitted.problem.seen
        fitted.problem.set_views(common)
        costs.append(float(fitted.problem.frame_costs(fitted.shared, fitted.per_frame).sum()))
        fitted.problem.set_views(kept)
    return costs[0] < costs[1]


def _solve(
    rig: Rig,
    fitted: _FramesFitted,
    iterations: int,
    on_iteration: Callable[[int], None] | None = None,
) -> _Solution:
    """Fit everything together from the frames fitted alone (step 2), up to ``iterations``."""
    problem = fitted.problem
    shared, per_frame = problem.fit(fitted.shared, fitted.per_frame, True, iterations, on_iteration)
    rms = float(np.sqrt(np.mean(problem.residuals(shared, per_frame) ** 2)))
    positions, sfm, cfs = problem.unpack(shared, per_frame)
    fitted_axes = problem.axes(shared)
    for k in problem.hinges:
        # along a hinge's axis the corners cannot tell where the joint is (moving the joint
        # and the segment's origin along it changes no corner): keep the first guess there
        axis = fitted_axes[k]
        along = float((positions[k] - problem.positions0[k]) @ axis)
        positions[k] -= along * axis
        sfm[k, :3, 3] += along * axis
        for c in rig.children(k):
            positions[c] = positions[c] + along * axis
    problem.set_views(problem.seen)
    cost = float(problem.frame_costs(shared, per_frame).sum())
    return _Solution(positions, sfm, fitted_axes, cfs, rms, fitted.rms_px, fitted.n_outliers, cost)


def _spread(frames: np.ndarray, n: int) -> np.ndarray:
    """Return ``n`` of ``frames`` evenly spread (all of them if there are no more)."""
    if len(frames) <= n:
        return frames
    return frames[np.round(np.linspace(0, len(frames) - 1, n)).astype(int)]


def _frames_fitted(frames: np.ndarray, n_rest_frames: int) -> np.ndarray:
    """Return which of ``frames`` (indices, increasing) the fit uses: at most :data:`MAX_FRAMES`.

    Evenly spread over the rest frames and over the moved frames, the rest pose getting
    at most :data:`MAX_REST_SHARE` of them (a rest pose held longer adds no information).
    """
    rest, moved = frames[frames < n_rest_frames], frames[frames >= n_rest_frames]
    n_rest = min(len(rest), max(MAX_FRAMES - len(moved), int(MAX_REST_SHARE * MAX_FRAMES)))
    return np.concatenate([_spread(rest, n_rest), _spread(moved, MAX_FRAMES - n_rest)])


def bundle_calibrate(
    rig: Rig,
    initial: CalibrationReport,
    camera: CameraModel,
    corners: ArrayLike,
    camera_from_marker: ArrayLike,
    n_rest_frames: int,
    name: str | None = None,
    progress: Callable[[float], None] | None = None,
) -> BundleReport:
    """Refine a pivot calibration on the detected marker corners (module docstring).

    The linear algebra runs on one BLAS thread: its matrices are small, and on a busy
    machine (other processes on every core) OpenBLAS threads waiting for each other made
    the solve three times slower.

    Parameters
    ----------
    rig : Rig
        The nominal rig (its extra markers keep the placements of ``initial``).
    initial : CalibrationReport
        ``calibrate_rig``'s answer on the same frames (the first guess).
    camera : CameraModel
        The intrinsics the corners were detected with (calibrated, for lengths in metres).
    corners : array_like, shape (n_frames, n_segments, 4, 2), pixels
        Each primary marker's detected corners (ArUco order); NaN where not seen.
    camera_from_marker : array_like, shape (n_frames, n_segments, 4, 4), metres
        The same markers' poses (first guesses of the per-frame rotations); NaN where not seen.
    n_rest_frames : int
        The first ``n_rest_frames`` frames show the rest pose.
    name : str, optional
        Name of the calibrated rig (default: the nominal name).
    progress : callable, optional
        Called with the fraction done (0 to 1) as the fit goes on (a few seconds apart).

    Returns
    -------
    BundleReport

    Raises
    ------
    CaptureError
        If the arrays' shapes do not match the rig.
    """
    n = rig.n_segments
    pixels = np.asarray(corners, dtype=np.float64)
    cfm = np.asarray(camera_from_marker, dtype=np.float64)
    if pixels.ndim != 4 or pixels.shape[1:] != (n, 4, 2):
        raise CaptureError(f"corners: expected shape (n_frames, {n}, 4, 2), found {pixels.shape}")
    if cfm.shape != pixels.shape[:2] + (4, 4):
        raise CaptureError(
            f"marker poses: expected shape {pixels.shape[:2] + (4, 4)}, found {cfm.shape}"
        )
    seen = np.all(np.isfinite(pixels), axis=(2, 3)) & np.all(np.isfinite(cfm), axis=(2, 3))
    frames = _frames_fitted(np.nonzero(seen.sum(axis=1) >= 2)[0], n_rest_frames)
    moved = frames >= n_rest_frames
    pixels, cfm, seen = pixels[frames], cfm[frames], seen[frames]
    normalised = np.full(pixels.shape, np.nan)
    flat = pixels[seen].reshape(-1, 1, 2)
    normalised[seen] = cv2.undistortPoints(flat, camera.camera_matrix, camera.distortion).reshape(
        -1, 4, 2
    )
    focal = np.array(camera.focal_length)
    # A marker seen face-on at rest may have had most of its rest poses flipped (the
    # planar IPPE ambiguity): then its orientation on the segment is the other one of the
    # two the rest frames showed. Each such swap is kept if, fitted together for
    # :data:`TRIAL_ITERATIONS`, its corners fit better (:func:`_better`).
    guess = initial.rig
    n_starts = 1 + len(initial.rest_alternatives)
    trial_iterations = TRIAL_ITERATIONS if n_starts > 1 else 0
    # the work in joint-fit iterations: each start's frames fitted alone, its trial, the rest
    frames_work = FRAMES_SHARE / (1 - FRAMES_SHARE) * JOINT_ITERATIONS
    total_work = n_starts * (frames_work + trial_iterations) + JOINT_ITERATIONS - trial_iterations
    report_progress = progress if progress is not None else (lambda fraction: None)
    report_progress(0.0)

    def after(done: float) -> Callable[[int], None]:
        """Progress of a joint fit's iterations, ``done`` work before this fit."""
        return lambda i: report_progress((done + i) / total_work)

    def start_done(k: int) -> float:
        """Return the work done once ``k`` starts were fitted frame by frame and tried."""
        return k * (frames_work + trial_iterations)

    with threadpool_limits(limits=1, user_api="blas"):
        best_start = _fit_frames(rig, guess, normalised, cfm, seen, moved, focal)
        report_progress(frames_work / total_work)
        if n_starts > 1:
            best_start = _trial(best_start, trial_iterations, after(frames_work))
        for k, (s, rotation) in enumerate(initial.rest_alternatives.items(), start=1):
            sfm = guess.segments[s].segment_from_marker.copy()
            sfm[:3, :3] = rotation
            swapped = guess.with_segments(
                tuple(
                    replace(seg, segment_from_marker=sfm) if j == s else seg
                    for j, seg in enumerate(guess.segments)
                )
            )
            other = _fit_frames(rig, swapped, normalised, cfm, seen, moved, focal)
            report_progress((start_done(k) + frames_work) / total_work)
            other = _trial(other, trial_iterations, after(start_done(k) + frames_work))
            if _better(other, best_start):
                guess, best_start = swapped, other
        best = _solve(
            rig,
            best_start,
            JOINT_ITERATIONS - trial_iterations,
            after(start_done(n_starts)),
        )
    report_progress(1.0)
    start = guess
    positions, sfm, fitted_axes = best.positions, best.segment_from_marker, best.axes
    # a joint that never turned has no measurable centre (the joint and its segment's
    # origin can slide together): keep the first guess, as calibrate_rig does
    turns = np.swapaxes(best.camera_from_segment[:, :, :3, :3], -1, -2)
    parents = [max(seg.parent, 0) for seg in rig.segments]
    joint_rotations = turns[:, parents] @ best.camera_from_segment[:, :, :3, :3]
    for k in range(1, n):
        moved_rotations = joint_rotations[moved, k]
        if (
            len(moved_rotations)
            and float(np.max(matrix_angle(moved_rotations[:1], moved_rotations))) >= MIN_JOINT_TURN
        ):
            continue
        slide = positions[k] - start.segments[k].position
        positions[k] = start.segments[k].position.copy()
        sfm[k, :3, 3] += slide
        for c in rig.children(k):
            positions[c] = positions[c] + slide
    axes = list(fitted_axes)
    # the nominal rig says which child joint continues a bone: across the bone (in depth,
    # for a joint bending towards the camera) the fitted positions are less sure
    calibrated = calibrated_rig(start, list(positions), axes, sfm, name=name, reference=rig)
    # an extra marker was placed relative to its primary: it moves with it
    moved_primary = sfm @ invert_transform(start.segment_from_marker)
    calibrated = calibrated.with_segments(
        tuple(
            replace(
                seg,
                extra_markers=tuple(
                    replace(m, segment_from_marker=moved_primary[s] @ m.segment_from_marker)
                    for m in seg.extra_markers
                ),
            )
            for s, seg in enumerate(calibrated.segments)
        ),
        name=name,
    )
    return BundleReport(
        calibrated,
        initial,
        int(np.count_nonzero(~moved)),
        int(np.count_nonzero(moved)),
        best.rms_px,
        best.rms_px_initial,
        int(np.count_nonzero(seen)),
        best.n_outliers,
        best.camera_from_segment,
    )
