"""Continuous mode: solve frame after frame with a prior from the recent frames.

Conventions as in :mod:`puppetcap.pose.solver` (camera frame, metres, radians).

For every joint the tracker keeps its last two determined (observed or inferred)
``parent_from_child`` rotations. The prior for the next frame extrapolates each joint with
its last angular velocity, damped by :data:`VELOCITY_DECAY` per frame (so a prediction
converges instead of spinning), and the root position likewise. The solver starts hidden
segments from this prior, keeps it for directions the markers do not determine, and uses
it for segments with nothing to recover them from (state PREDICTED). After
``max_predicted_frames`` frames without being determined a joint becomes UNKNOWN.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import ArrayLike

from puppetcap.pose.fusion import MarkerSet
from puppetcap.pose.solver import (
    POSITION_SIGMA,
    ROTATION_SIGMA,
    _check_method,
    _solve_one,
    segment_poses_from_markers,
)
from puppetcap.pose.states import JointState, PoseFrame
from puppetcap.rig.kinematics import forward_kinematics, transform
from puppetcap.rig.model import Rig
from puppetcap.skeleton.model import FloatArray
from puppetcap.skeleton.rotations import (
    axis_angle_from_quaternion,
    matrix_from_axis_angle,
    quaternion_from_matrix,
)

#: Fraction of the angular / linear velocity kept per predicted frame.
VELOCITY_DECAY = 0.7


class PoseTracker:
    """Stateful solver for a video: ``tracker.update(camera_from_marker)`` per frame.

    Parameters
    ----------
    rig : Rig
    method : {"general", "paper"}
    max_predicted_frames : int
        How many consecutive frames a joint may be predicted before it becomes unknown.
    position_sigma : float, metres
    rotation_sigma : float, radians
    """

    def __init__(
        self,
        rig: Rig,
        method: str = "general",
        max_predicted_frames: int = 15,
        position_sigma: float = POSITION_SIGMA,
        rotation_sigma: float = ROTATION_SIGMA,
    ) -> None:
        self.rig = rig
        self._paper = _check_method(method)
        self.max_predicted_frames = max_predicted_frames
        self.position_sigma = position_sigma
        self.rotation_sigma = rotation_sigma
        n = rig.n_segments
        self._last: FloatArray = np.full((n, 3, 3), np.nan)
        self._velocity: FloatArray = np.zeros((n, 3))
        self._since: np.ndarray = np.full(n, max_predicted_frames + 1)
        self._root: FloatArray = np.full(3, np.nan)
        self._root_velocity: FloatArray = np.zeros(3)

    def reset(self) -> None:
        """Forget the history (e.g. after a cut)."""
        self._last[:] = np.nan
        self._velocity[:] = 0.0
        self._since[:] = self.max_predicted_frames + 1
        self._root[:] = np.nan
        self._root_velocity[:] = 0.0

    def predict(self) -> PoseFrame | None:
        """Return the prior for the next frame, or None before the first determined frame.

        Joints not determined for more than ``max_predicted_frames`` frames are NaN.
        """
        n = self.rig.n_segments
        valid = np.all(np.isfinite(self._last), axis=(1, 2)) & (
            self._since < self.max_predicted_frames
        )
        if not np.any(valid):
            return None
        steps = self._since + 1
        gain = (VELOCITY_DECAY * (1.0 - VELOCITY_DECAY**steps)) / (1.0 - VELOCITY_DECAY)
        turn = self._velocity * gain[:, None]
        angle = np.linalg.norm(turn, axis=1)
        step = matrix_from_axis_angle(turn, angle)
        joint = np.where(valid[:, None, None], self._last, np.eye(3)) @ step
        root = self._root + self._root_velocity * gain[0]
        if not np.all(np.isfinite(root)):
            root = np.zeros(3)
        camera_from_segment = forward_kinematics(self.rig, joint, root)
        pfc = transform(joint, np.zeros(3))
        pfc[~valid] = np.nan
        camera_from_segment[~valid] = np.nan
        states = np.where(valid, JointState.PREDICTED, JointState.UNKNOWN).astype(np.int64)
        nan3 = np.full((n, 3), np.nan)
        return PoseFrame(
            camera_from_segment,
            pfc,
            nan3,
            np.full((n, 4), np.nan),
            states,
            states,
            np.zeros(n, dtype=bool),
        )

    def update(self, camera_from_marker: Mapping[int, ArrayLike] | MarkerSet) -> PoseFrame:
        """Solve the next frame; see :func:`puppetcap.pose.solve_pose`.

        Parameters
        ----------
        camera_from_marker : dict of int to array_like, shape (4, 4), metres, or MarkerSet

        Returns
        -------
        PoseFrame
        """
        camera_from_segment, seen = segment_poses_from_markers(self.rig, camera_from_marker)
        prior = self.predict()
        frame = _solve_one(
            self.rig,
            camera_from_segment,
            seen,
            self._paper,
            prior,
            self.position_sigma,
            self.rotation_sigma,
        )
        self._remember(frame)
        return frame

    def _remember(self, frame: PoseFrame) -> None:
        determined = frame.segment_states <= JointState.INFERRED
        joint_known = frame.states <= JointState.INFERRED
        rot = frame.parent_from_child[:, :3, :3]
        if determined[0]:
            root = frame.camera_from_segment[0, :3, 3]
            fresh = np.all(np.isfinite(self._root)) and self._since[0] == 0
            self._root_velocity = root - self._root if fresh else np.zeros(3)
            self._root = root.copy()
        known_before = np.all(np.isfinite(self._last), axis=(1, 2))
        fresh = joint_known & known_before & (self._since == 0)
        current = np.where(joint_known[:, None, None], rot, np.eye(3))
        before = np.where(known_before[:, None, None], self._last, np.eye(3))
        rel = np.where(fresh[:, None, None], np.swapaxes(before, -1, -2) @ current, np.eye(3))
        axis, angle = axis_angle_from_quaternion(quaternion_from_matrix(rel))
        self._velocity = np.where(
            fresh[:, None],
            axis * angle[:, None],
            np.where(joint_known[:, None], 0.0, self._velocity),
        )
        self._last = np.where(joint_known[:, None, None], rot, self._last)
        self._since = np.where(joint_known, 0, self._since + 1)


def track_poses(
    rig: Rig, frames: list[dict[int, FloatArray]], method: str = "general"
) -> list[PoseFrame]:
    """Run a :class:`PoseTracker` over a list of per-frame marker dictionaries."""
    tracker = PoseTracker(rig, method)
    return [tracker.update(f) for f in frames]
