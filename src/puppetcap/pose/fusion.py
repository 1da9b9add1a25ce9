"""Several markers of one segment, or one marker seen by several cameras, fused into one pose.

Conventions as in :mod:`puppetcap.pose.solver`: metres, radians, column vectors,
``a_from_b``; every pose here is in one reference frame (the first camera's: a second
camera's markers come in as ``camera0_from_camera1 @ camera1_from_marker``).

Each seen marker ``i`` of a segment gives an estimate of the segment's pose,
``camera_from_segment_i = camera_from_marker_i @ marker_from_segment_i``, and a weight
``w_i`` (:func:`marker_weight`: how well the marker was seen). The fused pose is the
weighted chordal mean: the rotation is the rotation nearest (Frobenius) to ``sum w_i R_i``
(:func:`nearest_rotation`), the position ``sum w_i t_i / sum w_i``. With one estimate it is
that estimate, bit for bit. An estimate more than :data:`OUTLIER_RAD` from the fused
rotation (a marker whose pose flipped) is dropped, the least weighted first, as long as two
or more remain.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from puppetcap.pose.errors import PoseError
from puppetcap.skeleton.model import FloatArray, IntArray

#: An estimate this far (radians) from the fused rotation is treated as an outlier.
OUTLIER_RAD = float(np.radians(20.0))
#: Corner noise (pixels, 1 sigma) added to a marker's reprojection error in its weight.
WEIGHT_CORNER_SIGMA_PX = 0.3
#: Added to the squared sine of the viewing angle in a marker's weight: what a marker seen
#: face-on still tells (its turn about its normal, its place), against 1 for edge-on.
#: Tuned with :data:`WEIGHT_CORNER_SIGMA_PX` on rendered clips against ground truth
#: (``docs/multiview.md``).
FACE_ON_WEIGHT = 0.05


@dataclass(frozen=True, eq=False)
class MarkerSet:
    """The markers seen in one frame, in one reference frame; ids may repeat (two cameras).

    Attributes
    ----------
    marker_ids : ndarray, shape (k,), int
    camera_from_marker : ndarray, shape (k, 4, 4), metres
    weights : ndarray, shape (k,)
        How much each observation counts (:func:`marker_weight`); positive.
    """

    marker_ids: IntArray
    camera_from_marker: FloatArray
    weights: FloatArray

    @classmethod
    def from_mapping(
        cls,
        camera_from_marker: Mapping[int, ArrayLike],
        weights: Mapping[int, float] | None = None,
    ) -> MarkerSet:
        """Build from ``{marker id: camera_from_marker}`` (weights 1 unless given).

        Raises
        ------
        PoseError
            If a pose is not a finite 4x4 matrix.
        """
        ids = np.array([int(i) for i in camera_from_marker], dtype=np.int64)
        poses = np.empty((len(ids), 4, 4))
        for k, (marker_id, pose) in enumerate(camera_from_marker.items()):
            m = np.asarray(pose, dtype=np.float64)
            if m.shape != (4, 4) or not np.all(np.isfinite(m)):
                raise PoseError(f"camera_from_marker[{marker_id}]: expected a finite 4x4 matrix")
            poses[k] = m
        w: FloatArray = np.ones(len(ids))
        if weights is not None:
            w = np.array([float(weights.get(int(i), 1.0)) for i in ids])
        return cls(ids, poses, w)

    @classmethod
    def concatenate(cls, sets: list[MarkerSet]) -> MarkerSet:
        """All observations of ``sets`` in one set (e.g. both cameras' markers)."""
        if not sets:
            return cls(np.zeros(0, np.int64), np.zeros((0, 4, 4)), np.zeros(0))
        return cls(
            np.concatenate([s.marker_ids for s in sets]),
            np.concatenate([s.camera_from_marker for s in sets]),
            np.concatenate([s.weights for s in sets]),
        )

    def transformed(self, reference_from_camera: FloatArray) -> MarkerSet:
        """Return the same observations in another frame (``reference_from_camera @ pose``)."""
        return MarkerSet(
            self.marker_ids, reference_from_camera @ self.camera_from_marker, self.weights
        )


def marker_weight(
    camera_from_marker: FloatArray, side_px: FloatArray, reprojection_px: FloatArray
) -> FloatArray:
    """How well markers are seen: ``side^2 * (sin(view)^2 + c) / (sigma^2 + reprojection^2)``.

    The weight grows with the marker's area in the image (corner noise moves a small
    marker's pose more) and falls with its RMS reprojection error (a poorly fitting pose,
    added to :data:`WEIGHT_CORNER_SIGMA_PX` of corner noise). It grows with the sine of
    the angle between the marker's normal and the line of sight: a square seen face-on
    barely changes shape when it tilts (the change is first order in the sine), so its
    tilt is the least certain part of its pose and the two IPPE solutions lie close; seen
    at an angle, its foreshortening pins the tilt. :data:`FACE_ON_WEIGHT` (``c``) keeps
    what a face-on marker still tells. On rendered clips with two cameras this halves the
    joint error of the cosine weight it replaced (``docs/multiview.md``).

    Parameters
    ----------
    camera_from_marker : ndarray, shape (k, 4, 4), metres
        In the frame of the camera that saw the markers.
    side_px : ndarray, shape (k,), pixels
        Mean side length of each marker in the image.
    reprojection_px : ndarray, shape (k,), pixels

    Returns
    -------
    ndarray, shape (k,)
        Positive.
    """
    cfm = np.asarray(camera_from_marker, dtype=np.float64).reshape(-1, 4, 4)
    toward = -cfm[:, :3, 3]
    distance = np.maximum(np.linalg.norm(toward, axis=1), 1e-9)
    cos = np.clip(np.einsum("ki,ki->k", cfm[:, :3, 2], toward) / distance, 0.0, 1.0)
    side = np.asarray(side_px, dtype=np.float64)
    error = np.asarray(reprojection_px, dtype=np.float64)
    out: FloatArray = (
        side**2 * (1.0 - cos**2 + FACE_ON_WEIGHT) / (WEIGHT_CORNER_SIGMA_PX**2 + error**2)
    )
    return out


def nearest_rotation(matrix: FloatArray) -> FloatArray:
    """Return the rotation nearest (Frobenius norm) to a 3x3 matrix, by SVD; shape (3, 3)."""
    u, _, vt = np.linalg.svd(matrix)
    d = np.sign(np.linalg.det(u @ vt))
    out: FloatArray = u @ np.diag([1.0, 1.0, d]) @ vt
    return out


def _angle(a: FloatArray, b: FloatArray) -> FloatArray:
    cos = 0.5 * (np.einsum("...ij,...ij->...", a, b) - 1.0)
    out: FloatArray = np.arccos(np.clip(cos, -1.0, 1.0))
    return out


def fuse_poses(camera_from_segment: FloatArray, weights: FloatArray) -> FloatArray:
    """Weighted mean of pose estimates of one segment (see the module docstring).

    Parameters
    ----------
    camera_from_segment : ndarray, shape (k, 4, 4), metres
        ``k >= 1`` estimates.
    weights : ndarray, shape (k,)
        Positive.

    Returns
    -------
    ndarray, shape (4, 4)
    """
    poses = np.asarray(camera_from_segment, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    if len(poses) == 1:
        out: FloatArray = poses[0].copy()
        return out
    keep = np.ones(len(poses), dtype=bool)
    while True:
        wk = w[keep] / w[keep].sum()
        rotation = nearest_rotation(np.einsum("k,kij->ij", wk, poses[keep, :3, :3]))
        off = _angle(poses[:, :3, :3], rotation) > OUTLIER_RAD
        if keep.sum() <= 2 and (off & keep).any():
            # two estimates that disagree: keep the better seen one
            best = np.flatnonzero(keep)[np.argmax(w[keep])]
            fused = poses[best].copy()
            return fused
        if not (off & keep).any():
            break
        candidates = np.flatnonzero(off & keep)
        keep[candidates[np.argmin(w[candidates])]] = False
    fused = np.eye(4)
    fused[:3, :3] = rotation
    fused[:3, 3] = np.einsum("k,ki->i", wk, poses[keep, :3, 3])
    return fused


def fuse_segment_poses(
    n_segments: int,
    segment_of_observation: IntArray,
    camera_from_segment: FloatArray,
    weights: FloatArray,
) -> tuple[FloatArray, np.ndarray]:
    """Fuse per-observation segment pose estimates into one pose per segment.

    Parameters
    ----------
    n_segments : int
    segment_of_observation : ndarray, shape (k,), int
    camera_from_segment : ndarray, shape (k, 4, 4), metres
        Each observation's estimate of its segment's pose.
    weights : ndarray, shape (k,)

    Returns
    -------
    camera_from_segment : ndarray, shape (n_segments, 4, 4)
        NaN for segments without an observation.
    seen : ndarray, shape (n_segments,), bool
    """
    out = np.full((n_segments, 4, 4), np.nan)
    seen = np.zeros(n_segments, dtype=bool)
    segments = np.asarray(segment_of_observation, dtype=np.int64)
    if not len(segments):
        return out, seen
    counts = np.bincount(segments, minlength=n_segments)
    single = counts[segments] == 1
    out[segments[single]] = camera_from_segment[single]
    for s in np.flatnonzero(counts > 1):
        rows = np.flatnonzero(segments == s)
        out[s] = fuse_poses(camera_from_segment[rows], weights[rows])
    seen[segments] = True
    return out, seen
