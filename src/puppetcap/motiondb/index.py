"""The affected-joints index (the paper's Section 4): which joints visibly move in a motion.

Rule (documented and changeable without re-reading motion files, since it works on the
per-joint percentile ranges stored by :func:`puppetcap.motiondb.storage.joint_ranges`):

- A joint's **range** is the largest, over its three Euler axes, of the spread between the
  5th and the 95th percentile of the angle's deviation from its circular mean (radians).
- A joint is **affected** in a motion when its range is at least ``threshold``
  (default :data:`AFFECTED_THRESHOLD`, 25 degrees).
- The root segment (index 0) carries the global orientation, which depends on where the
  performer faced, so it is never part of the index.

A query's **moved** joints are found the same way from its own frames: for key poses the
spread between the minimum and maximum (a query may hold only a handful of poses), for
continuous input between the same percentiles as the database (``Variant.
continuous_moved_percentile``), so that a few frames of tracker noise do not make a held
joint look moved. Candidate motions are those whose affected set overlaps the query's
moved set with a Jaccard similarity (shared joints over joints in either set) of at least
``min_similarity`` (default 0.5). For key poses, requiring every moved joint to be
affected instead (containment) was measured worse (``puppetcap eval retrieval``):
imprecise key poses make a few joints look moved that the motion keeps still. If no
motion qualifies, every motion is a candidate (the index narrows the search, it never
leaves a user without an answer).

A joint the query rarely shows says nothing about whether it moved: the tracker may have
lost a raised arm in most key poses. Only **judged** joints (:func:`judged_joints`: moved,
or known in at least :data:`MIN_JUDGED_FRACTION` of the query's frames and in two) enter
the similarity; the others count neither as moved nor as still.

Continuous input is different: a person moves a limb or two at a time and holds the rest,
so a held joint says nothing either. There only the moved joints are judged (pass
``judged=moved``): the similarity becomes the share of the query's moved joints that the
motion moves (containment at ``min_similarity``). It keeps a walk whose legs the user
moved among the candidates, where counting the held arms as still would rule it out.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

#: Default range above which a joint counts as affected, radians (25 degrees).
AFFECTED_THRESHOLD = float(np.radians(25.0))
#: Default Jaccard similarity of moved and affected joints for a motion to be a candidate.
MIN_SIMILARITY = 0.5
#: Fraction of a query's frames in which a joint must be known to count as still.
MIN_JUDGED_FRACTION = 0.5

BoolArray = NDArray[np.bool_]


def joint_spread(ranges: np.ndarray) -> NDArray[np.float64]:
    """Range of each joint from stored percentiles.

    Parameters
    ----------
    ranges : ndarray, shape (..., n_joints, 3, 2), radians

    Returns
    -------
    ndarray, shape (..., n_joints), radians
    """
    r = np.asarray(ranges, dtype=np.float64)
    return np.asarray(np.max(r[..., 1] - r[..., 0], axis=-1))


def affected_joints(ranges: np.ndarray, threshold: float = AFFECTED_THRESHOLD) -> BoolArray:
    """Affected joints of stored motions (root excluded).

    Parameters
    ----------
    ranges : ndarray, shape (n_motions, n_joints, 3, 2), radians
    threshold : float, radians

    Returns
    -------
    ndarray, shape (n_motions, n_joints), bool
    """
    out = joint_spread(ranges) >= threshold
    out[..., 0] = False
    return np.asarray(out)


def moved_joints(
    angles: np.ndarray,
    known: np.ndarray,
    threshold: float = AFFECTED_THRESHOLD,
    percentile: float = 0.0,
) -> BoolArray:
    """Joints a query visibly moves (root excluded; unknown frames ignored per joint).

    Parameters
    ----------
    angles : ndarray, shape (n_frames, n_joints, 3), radians
    known : ndarray, shape (n_frames, n_joints), bool
    threshold : float, radians
    percentile : float
        The spread is taken between this percentile of a joint's deviation and
        ``100 - percentile`` (0: the minimum and maximum, for a handful of key poses; 5: as
        the database's ranges, for continuous input, where a few frames of tracker noise
        would otherwise make a held joint look moved).

    Returns
    -------
    ndarray, shape (n_joints,), bool
    """
    a = np.asarray(angles, dtype=np.float64)
    k = np.asarray(known, dtype=bool)
    n_joints = a.shape[1]
    out = np.zeros(n_joints, dtype=bool)
    for j in range(1, n_joints):
        values = a[k[:, j], j]
        if values.shape[0] < 2:
            continue
        mean = np.arctan2(np.sin(values).mean(axis=0), np.cos(values).mean(axis=0))
        deviation = (values - mean + np.pi) % (2.0 * np.pi) - np.pi
        if percentile > 0.0:
            low, high = np.percentile(deviation, (percentile, 100.0 - percentile), axis=0)
        else:
            low, high = deviation.min(axis=0), deviation.max(axis=0)
        out[j] = float(np.max(high - low)) >= threshold
    return out


def judged_joints(
    known: np.ndarray, moved: np.ndarray, min_fraction: float = MIN_JUDGED_FRACTION
) -> BoolArray:
    """Joints whose movement a query tells: moved, or known often enough to be still.

    Parameters
    ----------
    known : ndarray, shape (n_frames, n_joints), bool
    moved : ndarray, shape (n_joints,), bool
        From :func:`moved_joints`.
    min_fraction : float
        A joint not moved is judged still when known in at least this fraction of the
        frames (and in two).

    Returns
    -------
    ndarray, shape (n_joints,), bool
    """
    k = np.asarray(known, dtype=bool)
    count = k.sum(axis=0)
    still = (count >= 2) & (count >= min_fraction * k.shape[0] - 1e-9)
    return np.asarray(still | np.asarray(moved, dtype=bool))


def candidate_mask(
    affected: np.ndarray,
    moved: np.ndarray,
    min_similarity: float = MIN_SIMILARITY,
    min_count: int = 0,
    judged: np.ndarray | None = None,
) -> BoolArray:
    """Motions whose affected joints resemble the query's moved joints (module docstring).

    Parameters
    ----------
    affected : ndarray, shape (n_motions, n_joints), bool
    moved : ndarray, shape (n_joints,), bool
    min_similarity : float
        Jaccard similarity threshold in [0, 1]; 0 selects everything.
    min_count : int
        At least this many motions (or all): if fewer reach ``min_similarity``, the
        ``min_count`` most similar ones are taken (ties at the cut included).
    judged : ndarray, shape (n_joints,), bool, optional
        Joints that enter the similarity (:func:`judged_joints`); default all.

    Returns
    -------
    ndarray, shape (n_motions,), bool
        All True when the query moved nothing or no motion qualifies.
    """
    a = np.asarray(affected, dtype=bool)
    q = np.asarray(moved, dtype=bool)
    if judged is not None:
        a = a & np.asarray(judged, dtype=bool)[None]
        q = q & np.asarray(judged, dtype=bool)
    if not q.any() or min_similarity <= 0:
        return np.ones(a.shape[0], dtype=bool)
    shared = np.sum(a & q[None], axis=1)
    either = np.sum(a | q[None], axis=1)
    mask = shared >= min_similarity * either - 1e-9
    if 0 < min_count < a.shape[0] and mask.sum() < min_count:
        similarity = shared / np.maximum(either, 1)
        cut = np.sort(similarity)[::-1][min_count - 1]
        mask = similarity >= cut - 1e-9
    if not mask.any():
        return np.ones(a.shape[0], dtype=bool)
    return np.asarray(mask)
