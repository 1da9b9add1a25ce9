"""Occlusion recovery measured against ground truth from database motions.

Each motion is posed on the rig (:func:`puppetcap.rig.rig_pose_from_motion`), held in
front of a virtual camera facing it (:func:`puppetcap.evaluation.synthetic.puppet_in_front`),
observed with the stated noise (:class:`puppetcap.evaluation.synthetic.MarkerNoise`), and solved
with markers hidden: none, every single marker, every pair, and a random sample of
triples. The error of a joint is the geodesic angle between the solved and the true
``parent_from_child`` rotation (the root's: ``camera_from_root``), in degrees, grouped by
the number of hidden markers, the method and the joint's state. The paper's method is
counted only for hidden sets where its closed forms recovered every hidden segment that
was recovered at all (its Eq. 7-10 cases); the general solver for every hidden set.

Keyframe mode (default) solves every frame on its own, so a segment that cannot be
recovered is unknown. Continuous mode takes a window of consecutive frames (30 fps) from
each motion and runs a :class:`~puppetcap.pose.PoseTracker`: all markers are seen for the
first 5 frames, then the hidden set stays hidden, so such segments are predicted from the
recent frames (until the tracker gives up) and the table has ``predicted`` rows.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from puppetcap.evaluation.synthetic import MarkerNoise, noisy_marker_poses, puppet_in_front
from puppetcap.pose.continuous import PoseTracker
from puppetcap.pose.solver import METHODS, solve_poses
from puppetcap.pose.states import JointState, PoseFrame
from puppetcap.rig.kinematics import joint_rotations_from_poses
from puppetcap.rig.mapping import rig_pose_from_motion
from puppetcap.rig.model import Rig
from puppetcap.skeleton.model import FloatArray, Motion
from puppetcap.skeleton.rotations import quaternion_from_matrix

#: Continuous mode: frame rate of the tracked window, and frames with every marker seen
#: before the hidden ones disappear.
CONTINUOUS_FPS = 30.0
WARM_UP = 5


def _paper_covers(frame: PoseFrame, hidden: tuple[int, ...]) -> bool:
    """Return True if every recovered hidden segment was recovered by the paper's closed forms."""
    recovered = [s for s in hidden if frame.segment_states[s] in (JointState.INFERRED,)]
    return all(frame.paper_applied[s] for s in recovered)


@dataclass(frozen=True)
class OcclusionRow:
    """One line of the table.

    Attributes
    ----------
    hidden : int
        Number of hidden markers.
    method : str
    state : str
        ``observed``, ``inferred``, ``predicted`` or ``unknown`` (no error for unknown).
    count : int
        Joint-frames in this group.
    median_deg, p95_deg : float or None
        Median and 95th percentile of the angle error, degrees (None when empty/unknown).
    """

    hidden: int
    method: str
    state: str
    count: int
    median_deg: float | None
    p95_deg: float | None

    def as_dict(self) -> dict[str, object]:
        """Return the row as JSON-ready mapping."""
        return {
            "hidden": self.hidden,
            "method": self.method,
            "state": self.state,
            "count": self.count,
            "median_deg": self.median_deg,
            "p95_deg": self.p95_deg,
        }


def rotation_error_deg(a: FloatArray, b: FloatArray) -> FloatArray:
    """Geodesic angle between rotations ``a`` and ``b`` (..., 3, 3), degrees, exact near 0."""
    q = quaternion_from_matrix(np.swapaxes(a, -1, -2) @ b)
    out: FloatArray = np.degrees(
        2.0 * np.arctan2(np.linalg.norm(q[..., 1:], axis=-1), np.abs(q[..., 0]))
    )
    return out


def hidden_sets(
    n_segments: int, n_hidden: int, rng: np.random.Generator, sample: int
) -> list[tuple[int, ...]]:
    """All hidden sets of size 0-2, a random sample (without repeats) of ``sample`` above."""
    combos = list(itertools.combinations(range(n_segments), n_hidden))
    if n_hidden <= 2 or len(combos) <= sample:
        return combos
    pick = rng.choice(len(combos), size=sample, replace=False)
    return [combos[i] for i in sorted(pick)]


def evaluate_occlusion(
    rig: Rig,
    motions: Sequence[Motion],
    noise: MarkerNoise,
    seed: int = 0,
    frames_per_motion: int = 20,
    triples_per_frame: int = 20,
    max_hidden: int = 3,
    progress: Callable[[], None] | None = None,
    continuous: bool = False,
) -> list[OcclusionRow]:
    """Error statistics of occlusion recovery (see the module docstring).

    Parameters
    ----------
    rig : Rig
        A humanoid rig.
    motions : sequence of Motion
    noise : MarkerNoise
    seed : int
        Seeds the noise and the sample of hidden triples.
    frames_per_motion : int
        Frames taken evenly from each motion (continuous: consecutive frames at 30 fps
        after the warm-up).
    triples_per_frame : int
        Random hidden sets per frame for 3 (and more) hidden markers.
    max_hidden : int
    progress : callable, optional
        Called once per motion done.
    continuous : bool
        Continuous mode (see the module docstring): consecutive frames through a
        :class:`~puppetcap.pose.PoseTracker`, instead of independent keyframes.

    Returns
    -------
    list of OcclusionRow
        Sorted by hidden count, method (paper first), state.
    """
    rng = np.random.default_rng(seed)
    n = rig.n_segments
    errors: dict[tuple[int, str, int], list[FloatArray]] = {}

    def collect(k: int, method: str, err: FloatArray, states: np.ndarray) -> None:
        for state in JointState:
            mask = states == state
            chunk = err[mask] if state != JointState.UNKNOWN else np.full(int(mask.sum()), np.nan)
            errors.setdefault((k, method, int(state)), []).append(chunk)

    for motion in motions:
        pose = rig_pose_from_motion(rig, motion)
        if continuous:
            stride = max(1, round(motion.fps / CONTINUOUS_FPS))
            length = (WARM_UP + frames_per_motion) * stride
            first = int(rng.integers(0, max(1, pose.n_frames - length)))
            frames = np.arange(first, min(pose.n_frames, first + length), stride)
        else:
            frames = np.unique(np.linspace(0, pose.n_frames - 1, frames_per_motion).astype(int))
        truth_pose = puppet_in_front(pose.world_from_segment[frames])
        truth = joint_rotations_from_poses(rig, truth_pose)
        observed = noisy_marker_poses(truth_pose @ rig.segment_from_marker, noise, rng)
        for k in range(max_hidden + 1):
            if continuous:
                for hidden in hidden_sets(n, k, rng, triples_per_frame):
                    for method in reversed(METHODS):
                        tracker = PoseTracker(rig, method)
                        for f in range(len(frames)):
                            seen = range(n) if f < WARM_UP else set(range(n)) - set(hidden)
                            frame = tracker.update(
                                {rig.marker_ids[s]: observed[f, s] for s in seen}
                            )
                            if f < WARM_UP or (
                                method == "paper" and not _paper_covers(frame, hidden)
                            ):
                                continue
                            err = rotation_error_deg(frame.parent_from_child[:, :3, :3], truth[f])
                            collect(k, method, err, frame.states)
                continue
            batch, truth_rows, hidden_rows = [], [], []
            for f in range(len(frames)):
                for hidden in hidden_sets(n, k, rng, triples_per_frame):
                    cfm = observed[f].copy()
                    cfm[list(hidden)] = np.nan
                    batch.append(cfm)
                    truth_rows.append(truth[f])
                    hidden_rows.append(hidden)
            cfm_all = np.stack(batch)
            truth_all = np.stack(truth_rows)
            for method in reversed(METHODS):
                result = solve_poses(rig, cfm_all, method=method)
                rows = np.ones(len(batch), dtype=bool)
                if method == "paper":
                    for i, hidden in enumerate(hidden_rows):
                        recovered = [
                            s for s in hidden if result.segment_states[i, s] != JointState.UNKNOWN
                        ]
                        rows[i] = all(result.paper_applied[i, s] for s in recovered)
                err = rotation_error_deg(result.parent_from_child[rows, :, :3, :3], truth_all[rows])
                collect(k, method, err, result.states[rows])
        if progress is not None:
            progress()
    table = []
    for (k, method, state_value), chunks in sorted(
        errors.items(), key=lambda x: (x[0][0], x[0][1] != "paper", x[0][2])
    ):
        values = np.concatenate(chunks) if chunks else np.zeros(0)
        if values.size == 0:
            continue
        finite = values[np.isfinite(values)]
        table.append(
            OcclusionRow(
                k,
                method,
                JointState(state_value).name.lower(),
                int(values.size),
                float(np.median(finite)) if finite.size else None,
                float(np.percentile(finite, 95)) if finite.size else None,
            )
        )
    return table
