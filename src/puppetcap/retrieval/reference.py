"""Plain numpy/Python DTW: the reference the compiled kernels are tested against.

Same definitions as :mod:`puppetcap.retrieval.dtw` (costs, steps, normalisations), written
the textbook way: the full local-cost matrix with numpy broadcasting, the full accumulated
cost matrix with Python loops, and the warping path by backtracking. It also gives the
warping path for plots. Quadratic memory: for short sequences only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from puppetcap.retrieval.dtw import DtwOptions, FloatArray, PreparedQuery


def _wrap(d: np.ndarray) -> np.ndarray:
    return np.asarray((d + np.pi) % (2.0 * np.pi) - np.pi)


def local_cost_matrix(
    q: np.ndarray, known: np.ndarray, x: np.ndarray, cost: str, tau: float
) -> FloatArray:
    """Local cost of every query frame against every clip frame.

    Parameters
    ----------
    q : ndarray, shape (n, n_joints, n_dims)
    known : ndarray, shape (n, n_joints), bool
    x : ndarray, shape (m, n_joints, n_dims)
    cost : str
        A :data:`puppetcap.retrieval.dtw.COST_KINDS` name.
    tau : float, radians
        Robust Canberra softening.

    Returns
    -------
    ndarray, shape (n, m)
    """
    a = np.asarray(q, dtype=np.float64)[:, None]
    b = np.asarray(x, dtype=np.float64)[None, :]
    n_dims = a.shape[-1]
    if cost == "geodesic":
        dot = np.minimum(np.abs(np.sum(a * b, axis=-1)), 1.0)
        per_joint = 2.0 * np.arccos(dot)
        weight = 1
    elif cost == "euclidean":
        per_joint = np.linalg.norm(a - b, axis=-1)
        weight = 1
    else:
        if cost == "canberra-paper":
            den = np.abs(a) + np.abs(b)
            with np.errstate(invalid="ignore", divide="ignore"):
                term = np.where(den > 0, np.abs(a - b) / np.where(den > 0, den, 1.0), 0.0)
        elif cost == "canberra":
            term = np.abs(_wrap(a - b)) / (np.abs(a) + np.abs(b) + tau)
        elif cost == "l1":
            term = np.abs(_wrap(a - b))
        else:
            raise ValueError(f"unknown cost {cost!r}")
        per_joint = term.sum(axis=-1)
        weight = n_dims
    mask = np.asarray(known, dtype=bool)[:, None, :]
    total = np.sum(np.where(mask, per_joint, 0.0), axis=-1)
    count = mask.sum(axis=-1) * weight
    return np.asarray(np.where(count > 0, total / np.maximum(count, 1), 0.0))


@dataclass(frozen=True)
class ReferenceResult:
    """Reference DTW outcome.

    Attributes
    ----------
    cost : float
        Normalised cost.
    start, end : int
        Matched clip segment, inclusive.
    path : ndarray, shape (path_length, 2), int
        (query frame, clip frame) pairs from the start of the path to its end.
    """

    cost: float
    start: int
    end: int
    path: np.ndarray


def prepared_cost_matrix(
    query: PreparedQuery, clip: np.ndarray, cost: str, tau: float
) -> FloatArray:
    """Local costs of a prepared query (the kernels' form) against every clip frame.

    The same definition as the kernels: for each query frame the weighted sum, over its
    active groups, of the per-dimension terms (or per-group term for ``geodesic`` and
    ``euclidean``), with :class:`~puppetcap.retrieval.dtw.PreparedQuery`'s weights.

    Parameters
    ----------
    query : PreparedQuery
        ``values`` shape (n, n_active, n_dims), ``weights`` (n, n_active), ``columns``.
    clip : ndarray, shape (m, n_groups, n_dims)
        The clip in the clip set's features (all groups).
    cost : str
    tau : float, radians

    Returns
    -------
    ndarray, shape (n, m)
    """
    values = np.asarray(query.values, dtype=np.float64)
    weights = np.asarray(query.weights, dtype=np.float64)
    x = np.asarray(clip, dtype=np.float64)
    total = np.zeros((values.shape[0], x.shape[0]))
    for g, column in enumerate(query.columns):
        a = values[:, g][:, None, :]
        b = x[:, column][None, :, :]
        if cost == "geodesic":
            term = 2.0 * np.arccos(np.minimum(np.abs(np.sum(a * b, axis=-1)), 1.0))
        elif cost == "euclidean":
            term = np.linalg.norm(a - b, axis=-1)
        elif cost == "canberra-paper":
            den = np.abs(a) + np.abs(b)
            with np.errstate(invalid="ignore", divide="ignore"):
                ratio = np.where(den > 0, np.abs(a - b) / np.where(den > 0, den, 1.0), 0.0)
            term = ratio.sum(axis=-1)
        elif cost == "canberra":
            term = (np.abs(_wrap(a - b)) / (np.abs(a) + np.abs(b) + tau)).sum(axis=-1)
        elif cost == "l1":
            term = np.abs(_wrap(a - b)).sum(axis=-1)
        else:
            raise ValueError(f"unknown cost {cost!r}")
        total += weights[:, g][:, None] * term
    return total


def dtw_reference(
    q: np.ndarray, known: np.ndarray, x: np.ndarray, options: DtwOptions
) -> ReferenceResult:
    """DTW by the textbook recursion over the full matrices (see module docstring)."""
    return dtw_from_costs(local_cost_matrix(q, known, x, options.cost, options.tau), options)


def dtw_from_costs(c: np.ndarray, options: DtwOptions, end: int | None = None) -> ReferenceResult:
    """DTW over a full local-cost matrix, shape (n, m): the recursion and the backtracking.

    ``end`` fixes the last clip frame of a subsequence path (to draw the path of a match
    found by the kernels); by default it is the best one.
    """
    n, m = c.shape
    p = options.step_penalty
    acc = np.full((n, m), np.inf)
    allowed = np.ones((n, m), dtype=bool)
    if options.band >= 0 and not options.subsequence:
        for i in range(n):
            centre = i * (m - 1) / (n - 1) if n > 1 else 0.0
            for j in range(m):
                allowed[i, j] = abs(j - centre) <= options.band + 1e-12
    for i in range(n):
        for j in range(m):
            if not allowed[i, j]:
                continue
            if i == 0:
                if options.subsequence or j == 0:
                    acc[i, j] = c[i, j]
                elif options.step == "symmetric":
                    acc[i, j] = c[i, j] + acc[i, j - 1] + p
                continue
            if options.step == "symmetric":
                preds = [acc[i - 1, j] + p]
                if j > 0:
                    preds += [acc[i - 1, j - 1], acc[i, j - 1] + p]
                acc[i, j] = c[i, j] + min(preds)
            else:
                acc[i, j] = c[i, j] + (np.min(acc[i - 1, :j]) if j > 0 else np.inf)
    if end is None or not options.subsequence:
        end = int(np.argmin(acc[n - 1])) if options.subsequence else m - 1
    total = acc[n - 1, end]
    scale = {"none": 1.0, "query": float(n), "sum": float(n + m)}[options.norm]
    if not np.isfinite(total):
        return ReferenceResult(np.inf, -1, -1, np.zeros((0, 2), dtype=np.int64))
    path = [(n - 1, end)]
    i, j = n - 1, end
    while i > 0 or (j > 0 and not options.subsequence):
        if options.step == "symmetric":
            candidates = []
            if i > 0 and j > 0:
                candidates.append((acc[i - 1, j - 1], i - 1, j - 1))
            if i > 0:
                candidates.append((acc[i - 1, j] + p, i - 1, j))
            if j > 0:
                candidates.append((acc[i, j - 1] + p, i, j - 1))
            _, i, j = min(candidates, key=lambda t: t[0])
        else:
            j = int(np.argmin(acc[i - 1, :j]))
            i = i - 1
        path.append((i, j))
    path_arr = np.asarray(path[::-1], dtype=np.int64)
    return ReferenceResult(float(total / scale), int(path_arr[0, 1]), end, path_arr)
