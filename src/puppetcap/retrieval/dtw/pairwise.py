"""One query against one clip: :func:`dtw` and its :class:`DtwResult`.

Shapes: query (n, n_joints, n_dims) with ``known`` (n, n_joints); clip (m, n_joints, n_dims).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from puppetcap.retrieval.dtw.bounds import remaining_bounds
from puppetcap.retrieval.dtw.options import DtwOptions, _check_inputs
from puppetcap.retrieval.dtw.query import prepare_query
from puppetcap.retrieval.dtw.recurrence import _dtw_kernel


@dataclass(frozen=True)
class DtwResult:
    """Outcome of one DTW comparison.

    Attributes
    ----------
    cost : float
        Normalised cost (``inf`` if abandoned or no path exists).
    start, end : int
        First and last clip frame of the matched segment (inclusive; ``-1`` if abandoned).
    """

    cost: float
    start: int
    end: int


def dtw(
    q: np.ndarray,
    known: np.ndarray,
    x: np.ndarray,
    options: DtwOptions,
    threshold: float = np.inf,
    frame_bounds: np.ndarray | None = None,
) -> DtwResult:
    """DTW cost between a query and a clip (compiled kernel).

    Parameters
    ----------
    q : ndarray, shape (n, n_joints, n_dims)
        Query features (converted to float32).
    known : ndarray, shape (n, n_joints), bool
        False where a query joint is unknown in that frame (skipped, not filled).
    x : ndarray, shape (m, n_joints, n_dims)
        Clip features (float32 from the database, or any float array).
    options : DtwOptions
    threshold : float
        Return ``inf`` if the normalised cost exceeds this (stopping as soon as it must).
    frame_bounds : ndarray, shape (n,), optional
        Lower bounds from :func:`frame_lower_bounds`, sharpening early abandoning.

    Returns
    -------
    DtwResult
    """
    _check_inputs(q, known, x)
    prepared = prepare_query(q, known, options)
    kind, step, norm = options.codes
    rest = np.zeros(q.shape[0]) if frame_bounds is None else remaining_bounds(frame_bounds)
    cost, start, end = _dtw_kernel(
        prepared.values,
        prepared.weights,
        prepared.columns,
        np.ascontiguousarray(np.transpose(x, (1, 2, 0)), dtype=np.float32),
        0,
        x.shape[0],
        kind,
        step,
        options.subsequence,
        norm,
        options.band,
        options.tau,
        float(threshold),
        rest,
        float(options.step_penalty),
    )
    return DtwResult(float(cost), int(start), int(end))
