"""Re-time a motion to the tempo of a puppet track along a DTW path.

The paper's future work ("style from speed"): the user's continuous puppet input says how
fast the character should move. Both the track and the motion are expressed as the
puppet rig's joint angles (:func:`puppetcap.rig.mapping.joint_angles_from_motion`, Euler
YXZ, radians; the root segment, whose world orientation the puppet does not share with
the motion, is left out). A subsequence DTW (open begin and end in the motion, symmetric
steps, local cost the mean wrapped absolute angle difference over the joints the track
knows) aligns every track frame with a motion frame. The retrieval stage's DTW kernel
returns costs and segment ends but not the path, so this module has its own small path
DTW (numba).

The warped motion has one frame per track frame (the track's rate): track frame ``i``
shows the motion at the (smoothed, non-decreasing) fractional frame the path matched to
it; rotations are slerped, translations interpolated linearly.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np

from puppetcap.retarget.errors import RetargetError
from puppetcap.skeleton.model import FloatArray, IntArray, Motion
from puppetcap.skeleton.rotations import quaternion_slerp

#: Seconds over which the matched motion time is smoothed (removes DTW staircase steps).
SMOOTH_SECONDS = 0.25


@numba.njit(cache=True)
def _subsequence_dtw(cost: np.ndarray) -> tuple[np.ndarray, float]:  # pragma: no cover
    n, m = cost.shape
    acc = np.full((n, m), np.inf)
    for j in range(m):
        acc[0, j] = cost[0, j]
    for i in range(1, n):
        acc[i, 0] = acc[i - 1, 0] + cost[i, 0]
        for j in range(1, m):
            best = min(acc[i - 1, j], acc[i, j - 1], acc[i - 1, j - 1])
            acc[i, j] = best + cost[i, j]
    j = int(np.argmin(acc[n - 1]))
    total = acc[n - 1, j]
    i = n - 1
    path = np.empty((n + m, 2), dtype=np.int64)
    k = 0
    while True:
        path[k, 0] = i
        path[k, 1] = j
        k += 1
        if i == 0:
            break
        if j == 0:
            i -= 1
            continue
        diag, up, left = acc[i - 1, j - 1], acc[i - 1, j], acc[i, j - 1]
        if diag <= up and diag <= left:
            i -= 1
            j -= 1
        elif up <= left:
            i -= 1
        else:
            j -= 1
    return path[:k][::-1].copy(), total


def angle_cost_matrix(query: FloatArray, known: np.ndarray, clip: FloatArray) -> FloatArray:
    """Mean wrapped absolute angle difference between every query and clip frame.

    Parameters
    ----------
    query : ndarray, shape (n, n_joints, 3), radians
    known : ndarray, shape (n, n_joints), bool
    clip : ndarray, shape (m, n_joints, 3), radians

    Returns
    -------
    ndarray, shape (n, m), radians
    """
    diff = query[:, None] - clip[None]
    wrapped = np.abs((diff + np.pi) % (2 * np.pi) - np.pi).mean(axis=3)
    weights = known.astype(np.float64)
    weights /= np.maximum(weights.sum(axis=1, keepdims=True), 1.0)
    out: FloatArray = np.einsum("nmj,nj->nm", wrapped, weights)
    return out


def dtw_path(cost: FloatArray) -> tuple[IntArray, float]:
    """Subsequence DTW path through a cost matrix.

    Parameters
    ----------
    cost : ndarray, shape (n, m)
        Local cost of query frame ``i`` against clip frame ``j``.

    Returns
    -------
    path : ndarray, shape (k, 2), int
        ``(i, j)`` pairs from ``(0, start)`` to ``(n - 1, end)``.
    total : float
        Summed cost along the path.
    """
    path, total = _subsequence_dtw(np.ascontiguousarray(cost, dtype=np.float64))
    return path, float(total)


def matched_frames(path: IntArray, n_query: int, fps: float) -> FloatArray:
    """Fractional clip frame for each query frame: mean over the path, smoothed, monotone."""
    sums = np.bincount(path[:, 0], weights=path[:, 1], minlength=n_query)
    counts = np.bincount(path[:, 0], minlength=n_query)
    frames = sums / np.maximum(counts, 1)
    window = max(1, round(SMOOTH_SECONDS * fps))
    if window > 1 and n_query > 2:
        pad = window // 2
        padded = np.concatenate([np.repeat(frames[:1], pad), frames, np.repeat(frames[-1:], pad)])
        frames = np.convolve(padded, np.ones(window) / window, mode="valid")[:n_query]
    out: FloatArray = np.maximum.accumulate(frames)
    return out


def sample_motion(motion: Motion, frames: FloatArray, frame_time: float) -> Motion:
    """Return the motion at fractional frame positions (slerp / linear), one output frame each.

    Parameters
    ----------
    motion : Motion
    frames : ndarray, shape (n,)
        Positions in ``motion``'s frames.
    frame_time : float, seconds
        Frame time of the result.

    Returns
    -------
    Motion
    """
    f = np.clip(frames, 0.0, motion.n_frames - 1)
    i0 = np.floor(f).astype(np.int64)
    i1 = np.minimum(i0 + 1, motion.n_frames - 1)
    w = f - i0
    rot = quaternion_slerp(
        motion.local_rotations[i0],
        motion.local_rotations[i1],
        np.broadcast_to(w[:, None], (len(f), motion.skeleton.n_joints)),
    )
    trans = (1 - w)[:, None, None] * motion.local_translations[i0] + w[
        :, None, None
    ] * motion.local_translations[i1]
    return Motion(motion.skeleton, rot, trans, frame_time, motion.name)


@dataclass(frozen=True, eq=False)
class WarpResult:
    """A motion re-timed to a track.

    Attributes
    ----------
    motion : Motion
        One frame per track frame, at the track's rate.
    source_frames : ndarray, shape (n_track_frames,)
        The (fractional) frame of the original motion shown in each output frame.
    path : ndarray, shape (k, 2), int
        The DTW path ``(track frame, motion frame at the track's rate)``.
    cost : float, radians
        Mean local cost along the path.
    kernel : str
        Which DTW produced the path.
    """

    motion: Motion
    source_frames: FloatArray
    path: IntArray
    cost: float
    kernel: str


def warp_to_angles(
    motion: Motion,
    motion_angles: FloatArray,
    query_angles: FloatArray,
    known: np.ndarray,
    fps: float,
) -> WarpResult:
    """Re-time ``motion`` so that it follows ``query_angles`` in time.

    Parameters
    ----------
    motion : Motion
    motion_angles : ndarray, shape (m, n_segments, 3), radians
        The motion's rig angles at ``fps`` (frame ``k`` at time ``k / fps``).
    query_angles : ndarray, shape (n, n_segments, 3), radians
        The puppet's angles at ``fps``.
    known : ndarray, shape (n, n_segments), bool
    fps : float
        Frame rate of both angle sequences and of the result.

    Returns
    -------
    WarpResult
    """
    if query_angles.shape[1:] != motion_angles.shape[1:]:
        raise RetargetError(
            f"track has {query_angles.shape[1]} segments, the motion {motion_angles.shape[1]}"
        )
    usable = known.copy()
    usable[:, 0] = False  # the root's world orientation is not shared
    if not usable.any():
        raise RetargetError("the track knows no joint angles to align with")
    cost = angle_cost_matrix(query_angles, usable, motion_angles)
    path, total = dtw_path(cost)
    at_fps = matched_frames(path, len(query_angles), fps)
    source_frames = at_fps / fps * motion.fps
    warped = sample_motion(motion, source_frames, 1.0 / fps)
    return WarpResult(warped, source_frames, path, total / len(path), "puppetcap.retarget DTW")


def warp_to_track(motion: Motion, track_path: str | Path) -> WarpResult:
    """Re-time ``motion`` to a puppet track file (``puppetcap track`` output).

    Raises
    ------
    RetargetError
        If the track is empty or cannot be compared with the motion.
    """
    from puppetcap.motiondb.build import motion_angles
    from puppetcap.pose.trackfile import read_track
    from puppetcap.retrieval.query import query_from_track
    from puppetcap.rig import load_rig

    track = read_track(track_path)
    if track.n_frames < 2:
        raise RetargetError("the track has fewer than two frames", path=track_path)
    rig = load_rig(track.rig)
    query = query_from_track(track_path, rig, track.fps, "continuous")
    angles = np.asarray(motion_angles(rig, motion, track.fps))
    return warp_to_angles(
        motion, angles, np.asarray(query.angles), np.asarray(query.known), track.fps
    )
