"""A query prepared for the DTW kernels: known dimensions first, weights, float32 layout.

Shapes: query (n, n_joints, n_dims) with ``known`` (n, n_joints), radians or the feature's
units.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from puppetcap.retrieval.dtw.options import DtwOptions, _check_inputs


@dataclass(frozen=True)
class PreparedQuery:
    """A query in the kernels' form: active groups, their weights and clip columns.

    Attributes
    ----------
    values : ndarray, shape (n, n_active, n_dims), float32
        Query features of the groups compared.
    weights : ndarray, shape (n, n_active), float32
        0 where unknown; otherwise 1 / (known dims) for per-dimension costs, 1 / (known
        groups) for per-joint costs, so a local cost is a mean over what is known.
    columns : ndarray, shape (n_active,), int64
        Group index in the clip features each active group is compared with.
    """

    values: np.ndarray
    weights: np.ndarray
    columns: np.ndarray

    @property
    def n_frames(self) -> int:
        """Number of query frames."""
        return int(self.values.shape[0])


def prepare_query(
    q: np.ndarray, known: np.ndarray, options: DtwOptions, columns: np.ndarray | None = None
) -> PreparedQuery:
    """Weights and layout for the kernels (see :class:`PreparedQuery`).

    Parameters
    ----------
    q : ndarray, shape (n, n_groups, n_dims)
        Query features; with ``columns``, only the listed clip groups.
    known : ndarray, shape (n, n_groups), bool
    options : DtwOptions
    columns : ndarray, shape (n_groups,), int, optional
        Clip group of each query group; default ``arange(n_groups)``.

    Returns
    -------
    PreparedQuery
    """
    _check_inputs(q, known)
    k = np.asarray(known, dtype=bool)
    per_dim = options.cost in ("canberra-paper", "canberra", "l1")
    dims_per_group = q.shape[2] if per_dim else 1
    count = k.sum(axis=1, keepdims=True) * dims_per_group
    weights = np.where(k, 1.0 / np.maximum(count, 1), 0.0)
    cols = np.arange(q.shape[1]) if columns is None else np.asarray(columns)
    if cols.shape != (q.shape[1],):
        raise ValueError(f"columns must have shape ({q.shape[1]},), got {cols.shape}")
    return PreparedQuery(
        np.ascontiguousarray(q, dtype=np.float32),
        np.ascontiguousarray(weights, dtype=np.float32),
        np.ascontiguousarray(cols, dtype=np.int64),
    )
