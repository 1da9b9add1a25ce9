"""Per-joint states and the per-frame pose result.

Conventions: see :mod:`puppetcap.rig.kinematics` (metres, radians, column vectors,
``a_from_b``, joint-angle layout with Euler YXZ and hinges as ``(angle, 0, 0)``). Poses are
in the camera frame (OpenCV: x right, y down, z forward from the lens).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from puppetcap.skeleton.model import FloatArray, IntArray


class JointState(IntEnum):
    """How a segment's pose (and its joint's angles) was obtained, best first.

    A joint's state is the worse of its segment's and its parent segment's states, since
    ``parent_from_child`` needs both.
    """

    OBSERVED = 0
    """The marker was seen (joint: both markers seen)."""
    INFERRED = 1
    """Not seen, but determined from neighbouring markers and the bone geometry."""
    PREDICTED = 2
    """Not determinable from this frame; taken from a prior (recent frames)."""
    UNKNOWN = 3
    """No information; poses and angles are NaN."""


@dataclass(frozen=True, eq=False)
class PoseFrame:
    """The rig's pose in one camera frame, or in many.

    For many frames every field has a leading ``n_frames`` axis, as
    :func:`puppetcap.pose.solve_poses` returns it.

    Attributes
    ----------
    camera_from_segment : ndarray, shape (n_segments, 4, 4), metres
        NaN for unknown segments.
    parent_from_child : ndarray, shape (n_segments, 4, 4), metres
        Paper Eq. 1 in column-vector form (``camera_from_parent^-1 @ camera_from_child``);
        index 0 holds ``camera_from_root``. NaN where the joint is unknown.
    angles : ndarray, shape (n_segments, 3), radians
        Euler YXZ of ``parent_from_child`` rotations (hinges: ``(angle, 0, 0)``); NaN where
        the joint is unknown.
    quaternions : ndarray, shape (n_segments, 4), (w, x, y, z)
        Of the ``parent_from_child`` rotations; NaN where unknown.
    segment_states : ndarray, shape (n_segments,), int (JointState)
    states : ndarray, shape (n_segments,), int (JointState)
        Joint states: the worse of the segment's and its parent's.
    paper_applied : ndarray, shape (n_segments,), bool
        True where a non-observed segment was recovered by the paper's closed forms.
    """

    camera_from_segment: FloatArray
    parent_from_child: FloatArray
    angles: FloatArray
    quaternions: FloatArray
    segment_states: IntArray
    states: IntArray
    paper_applied: np.ndarray

    @property
    def n_segments(self) -> int:
        """Number of segments."""
        return int(self.states.shape[0])

    @property
    def known(self) -> np.ndarray:
        """Segments whose pose is not unknown, shape (n_segments,), bool."""
        out: np.ndarray = self.segment_states != JointState.UNKNOWN
        return out
