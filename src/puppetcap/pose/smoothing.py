"""Zero-phase smoothing of a recorded track's joint angles (offline, after tracking).

Live tracking smooths causally (the One Euro filter of :mod:`puppetcap.capture.filters`):
it lags fast movement and lets through the few frames where a marker's pose jumps (a
wrong IPPE choice, a joint recovered from its neighbours for a frame or two). Once a
performance is recorded, the whole track is known and can be smoothed without lag:

1. a running median over :data:`MEDIAN_S` (an odd number of frames) removes short jumps;
2. a Gaussian of standard deviation :data:`SIGMA_S` removes the remaining jitter.

Both act on each joint's rotation as a unit quaternion (signs made continuous), over the
frames where the joint is known; each run of consecutive known frames is smoothed on its
own, and unknown joints stay unknown (nothing is filled in). The result is turned back into
the rig's angle layout (:func:`puppetcap.rig.kinematics.joint_angles_from_rotations`).

Key poses are single frames and are not smoothed. What it changed on retrieval through
the virtual studio is in ``docs/retrieval.md``.

Conventions: angles (n_frames, n_segments, 3), radians, the rig's layout (Euler YXZ,
hinges ``(angle, 0, 0)``), NaN where unknown; times in seconds.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from puppetcap.pose.errors import PoseError
from puppetcap.rig.kinematics import joint_angles_from_rotations, joint_rotations_from_angles
from puppetcap.rig.model import Rig
from puppetcap.skeleton.rotations import matrix_from_quaternion, quaternion_from_matrix

FloatArray = NDArray[np.float64]

#: Span of the running median, seconds (5 frames at 30 fps).
MEDIAN_S = 5.0 / 30.0
#: Standard deviation of the Gaussian, seconds (2 frames at 30 fps).
SIGMA_S = 2.0 / 30.0


def _runs(known: NDArray[np.bool_]) -> list[NDArray[np.intp]]:
    """Index arrays of the runs of consecutive True values."""
    index = np.flatnonzero(known)
    if not len(index):
        return []
    return np.split(index, np.flatnonzero(np.diff(index) > 1) + 1)


def _running_median(values: FloatArray, width: int) -> FloatArray:
    """Median over ``width`` (odd) frames around each frame, ends padded by repetition."""
    if width < 3 or len(values) < 3:
        return values
    half = width // 2
    padded = np.concatenate([values[:1].repeat(half, 0), values, values[-1:].repeat(half, 0)])
    windows = np.lib.stride_tricks.sliding_window_view(padded, width, axis=0)
    return np.asarray(np.median(windows, axis=-1))


def _gaussian(values: FloatArray, times: FloatArray, sigma: float, block: int = 256) -> FloatArray:
    """Gaussian-weighted mean over ``times`` (seconds) within 3 sigma of each frame.

    Works in blocks of ``block`` frames against only the frames in their reach, so memory
    stays small for long recordings.
    """
    if sigma <= 0 or len(values) < 2:
        return values
    out = np.empty_like(values)
    reach = 3.0 * sigma
    for start in range(0, len(values), block):
        rows = slice(start, min(start + block, len(values)))
        lo = int(np.searchsorted(times, times[rows.start] - reach, side="left"))
        hi = int(np.searchsorted(times, times[rows.stop - 1] + reach, side="right"))
        offset = times[lo:hi][None, :] - times[rows][:, None]
        weight = np.exp(-0.5 * (offset / sigma) ** 2) * (np.abs(offset) <= reach)
        out[rows] = (weight @ values[lo:hi]) / weight.sum(axis=1, keepdims=True)
    return out


def smooth_recorded_angles(
    rig: Rig,
    angles: FloatArray,
    times: FloatArray,
    *,
    median_s: float = MEDIAN_S,
    sigma_s: float = SIGMA_S,
) -> FloatArray:
    """Return a recorded track's joint angles, smoothed without lag (see the module docstring).

    Parameters
    ----------
    rig : Rig
    angles : ndarray, shape (n_frames, n_segments, 3), radians
        NaN where a joint is unknown.
    times : ndarray, shape (n_frames,), seconds
        Increasing frame times (any rate; the median's width in frames comes from the
        median frame interval).
    median_s : float, seconds
        Span of the running median (0: none).
    sigma_s : float, seconds
        Standard deviation of the Gaussian (0: none).

    Returns
    -------
    ndarray, shape (n_frames, n_segments, 3), radians
        NaN exactly where ``angles`` has unknown joints.
    """
    a = np.asarray(angles, dtype=np.float64)
    t = np.asarray(times, dtype=np.float64)
    if a.ndim != 3 or a.shape[1:] != (rig.n_segments, 3) or t.shape != (a.shape[0],):
        raise PoseError(
            f"angles (n, {rig.n_segments}, 3) and times (n,) expected, got {a.shape} and {t.shape}"
        )
    if np.any(np.diff(t) <= 0):
        raise PoseError("frame times must increase")
    known = np.all(np.isfinite(a), axis=2)
    if a.shape[0] < 3 or not known.any():
        return a.copy()
    step = float(np.median(np.diff(t)))
    frames = max(1, round(median_s / step)) if step > 0 else 1
    width = frames if frames % 2 else frames + 1
    quaternions = quaternion_from_matrix(
        joint_rotations_from_angles(rig, np.where(known[..., None], a, 0.0))
    )
    out = quaternions.copy()
    for s in range(rig.n_segments):
        for run in _runs(known[:, s]):
            q = quaternions[run, s].copy()
            # one hemisphere along the run: q and -q are the same rotation
            flip = np.cumprod(np.where(np.einsum("ij,ij->i", q[1:], q[:-1]) < 0, -1.0, 1.0))
            q[1:] *= flip[:, None]
            q = _gaussian(_running_median(q, width), t[run], sigma_s)
            out[run, s] = q / np.linalg.norm(q, axis=1, keepdims=True)
    smoothed = joint_angles_from_rotations(rig, matrix_from_quaternion(out))
    return np.asarray(np.where(known[..., None], smoothed, np.nan))
