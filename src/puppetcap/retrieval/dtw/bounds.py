"""Lower bounds on DTW costs: clip envelopes and per-query-frame bounds (LB_Keogh style).

Each per-dimension term at its smallest over a block's value interval; their sum over
query frames bounds the DTW cost from below (see :mod:`puppetcap.retrieval.dtw`).
Envelopes are float32, shape (n_blocks, n_joints, n_dims).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

from puppetcap.retrieval.dtw.costs import _CANBERRA_FASTMATH, _canberra_soft
from puppetcap.retrieval.dtw.options import (
    _INF,
    _TINY32,
    _TWO_PI32,
    BOUND_MARGIN,
    ENVELOPE_BLOCK,
    DtwOptions,
    FloatArray,
    _serial_and_parallel,
)
from puppetcap.retrieval.dtw.query import PreparedQuery, prepare_query


@numba.njit(cache=True, fastmath=True, error_model="numpy")
def _frame_bound(q, w, cols, i, lo, hi, b, kind, tau):
    """Lower bound of the per-joint cost (``kind`` 3 or 4) of query frame ``i`` over block ``b``.

    Per-dimension costs use :func:`_batch_block_bounds`.
    """
    n_active = q.shape[1]
    n_dims = q.shape[2]
    total = 0.0
    for a in range(n_active):
        if w[i, a] == 0.0:
            continue
        c = cols[a]
        if kind == 3:
            dot = 0.0
            for d in range(n_dims):
                u = q[i, a, d]
                dot += max(abs(u * lo[b, c, d]), abs(u * hi[b, c, d]))
            total += w[i, a] * 2.0 * np.arccos(min(dot, 1.0))
        else:
            ss = 0.0
            for d in range(n_dims):
                u = q[i, a, d]
                gap = max(lo[b, c, d] - u, 0.0) + max(u - hi[b, c, d], 0.0)
                ss += gap * gap
            total += w[i, a] * np.sqrt(ss)
    return total


@numba.njit(cache=True, parallel=True, error_model="numpy")
def _block_minmax(frames, starts, ends, lo_t, hi_t):
    """Envelopes of frames ``[starts[b], ends[b])`` into ``lo_t[:, :, b]``, ``hi_t[:, :, b]``.

    ``frames`` has shape (total, n_groups, n_dims); the envelopes (n_groups, n_dims,
    n_blocks) are float32 (exact: the minimum and maximum of float32 values).
    """
    for b in numba.prange(starts.shape[0]):
        for k in range(frames.shape[1]):
            for d in range(frames.shape[2]):
                vmin = np.float32(frames[starts[b], k, d])
                vmax = vmin
                for j in range(starts[b] + 1, ends[b]):
                    v = np.float32(frames[j, k, d])
                    vmin = min(vmin, v)
                    vmax = max(vmax, v)
                lo_t[k, d, b] = vmin
                hi_t[k, d, b] = vmax


@numba.njit(cache=True, error_model="numpy")
def _clip_bounds(q, w, cols, lo, hi, block_offsets, clip, kind, tau, out):
    """Frame lower bounds of the query against one clip's blocks, into ``out`` (n,)."""
    for i in range(q.shape[0]):
        best = _INF
        for b in range(block_offsets[clip], block_offsets[clip + 1]):
            best = min(best, _frame_bound(q, w, cols, i, lo, hi, b, kind, tau))
        # float32 local costs may round below the float64 bound: keep a margin
        out[i] = best * BOUND_MARGIN


def _batch_bounds(q, w, cols, lo, hi, block_offsets, clips, kind, tau):
    """Frame lower bounds (per-joint costs) of the query against each listed clip, (k, n)."""
    out = np.empty((clips.shape[0], q.shape[0]), dtype=np.float64)
    for c in numba.prange(clips.shape[0]):
        _clip_bounds(q, w, cols, lo, hi, block_offsets, clips[c], kind, tau, out[c])
    return out


_batch_bounds_serial, _batch_bounds_parallel = _serial_and_parallel(
    _batch_bounds, error_model="numpy"
)

#: The fine envelopes of a clip are padded to a multiple of this many blocks per row (the
#: float32 SIMD width of AVX2), so the vectorised loops over them need no scalar remainder.
LANES = 8

_NO_WRAP = np.float32(3.14)


@numba.njit(cache=True, inline="always")
def _box_term(u, soft, lo, hi, kind):
    """Return the smallest per-dimension cost of query value ``u`` against ``[lo, hi]``.

    ``kind`` 0, 1 or 2; float32; any clip value in ``[lo, hi]``.

    ``soft`` is the query part of a Canberra denominator, as the kernel forms it
    (:func:`_canberra_soft` floored at the smallest normal float32). Each cost is smallest at
    an end of the interval (or 0 inside it): moving towards ``u`` along the shorter arc
    lowers the (wrapped) difference at slope 1, and the Canberra denominator ``|v| + soft``
    changes at slope 1 at most while staying above the difference. So the paper's term takes
    the end nearest to ``u``; the robust Canberra term the smaller of the two ends' terms (no
    product of the two denominators, which could underflow with ``tau = 0``); ``l1`` the
    smaller difference.
    """
    if kind == 0:
        v = min(max(u, lo), hi)
        return abs(u - v) / (abs(v) + soft)
    d1 = abs(u - lo)
    d1 = min(d1, _TWO_PI32 - d1)
    d2 = abs(u - hi)
    d2 = min(d2, _TWO_PI32 - d2)
    outside = (u < lo) | (hi < u)
    g = min(d1 / (abs(lo) + soft), d2 / (abs(hi) + soft)) if kind == 1 else min(d1, d2)
    return g if outside else np.float32(0.0)


@numba.njit(cache=True, error_model="numpy", boundscheck=False)
def _query_by_dimension(q, w, cols, kind, tau):
    """Return the query's known (dimension, frame) pairs for the bound kernels.

    Returns ``rows`` (n_active * n_dims,): the clip row (group * n_dims + dim) of each query
    dimension, and ``values``, ``softs``, ``weights`` of shape (n_active * n_dims, n) float32
    (dimension by frame; weight 0 where unknown; ``softs`` as :func:`_box_term` takes them).
    """
    n = q.shape[0]
    n_dims = q.shape[2]
    size = q.shape[1] * n_dims
    tau32 = np.float32(tau)
    rows = np.empty(size, dtype=np.int64)
    values = np.empty((size, n), dtype=np.float32)
    softs = np.empty((size, n), dtype=np.float32)
    weights = np.empty((size, n), dtype=np.float32)
    for a in range(q.shape[1]):
        for d in range(n_dims):
            k = a * n_dims + d
            rows[k] = cols[a] * n_dims + d
            for i in range(n):
                u = q[i, a, d]
                values[k, i] = u
                softs[k, i] = max(_canberra_soft(u, tau32, kind), _TINY32)
                weights[k, i] = w[i, a]
    return rows, values, softs, weights


@numba.njit(cache=True, fastmath=_CANBERRA_FASTMATH, error_model="numpy", boundscheck=False)
def _clip_block_bounds(best, lo_f, hi_f, first, last, rows, free, values, softs, weights, kind):
    """Bounds of every query frame against blocks ``first .. last - 1`` into ``best`` (n,).

    ``best`` starts at +inf and ends as each frame's minimum over the blocks of the sum over
    its known dimensions (:func:`_query_by_dimension`) of the smallest term over the block's
    interval. ``free[k]``: no difference between dimension ``k``'s query values and the
    clip's can wrap, so the term is the plain one at the interval's end nearest to the query
    value (see :func:`_clip_box_bounds`). ``kind`` is a literal at the call sites.
    """
    n = best.shape[0]
    one = np.float32(1.0)
    acc = np.empty(n, dtype=np.float32)
    for b in range(first, last):
        acc[:] = 0.0
        for k in range(rows.shape[0]):
            vlo = lo_f[rows[k], b]
            vhi = hi_f[rows[k], b]
            u = values[k]
            s = softs[k]
            wk = weights[k]
            if kind == 0 or free[k]:
                for i in range(n):
                    v = min(max(u[i], vlo), vhi)
                    if kind == 2:
                        acc[i] += wk[i] * abs(u[i] - v)
                    else:
                        acc[i] += (wk[i] * abs(u[i] - v)) * (one / (abs(v) + s[i]))
            else:
                for i in range(n):
                    acc[i] += wk[i] * _box_term(u[i], s[i], vlo, vhi, kind)
        for i in range(n):
            best[i] = min(best[i], acc[i])


@numba.njit(cache=True, parallel=True, error_model="numpy", boundscheck=False)
def _batch_block_bounds(q, w, cols, lo_t, hi_t, block_offsets, low, high, clips, kind, tau):
    """Per-frame bounds against listed clips, per-dimension costs (``kind`` 0, 1, 2).

    ``lo_t``, ``hi_t`` are float32 envelopes, shape (n_groups, n_dims, n_blocks); ``low``,
    ``high`` (n_clips, n_groups * n_dims) each clip's range per row (group * n_dims + dim).
    The bound of a frame against a block is the sum over its known dimensions of the
    smallest term over the block's interval (:func:`_box_term`), the minimum over a clip's
    blocks its bound against the clip. Parallel over clips; for each block the inner loop
    runs over the query frames (vectorised), so every envelope value is read once per query
    and stays in cache.
    """
    n = q.shape[0]
    rows, values, softs, weights = _query_by_dimension(q, w, cols, kind, tau)
    size = rows.shape[0]
    # each dimension's range of known query values
    u_min = np.full(size, np.inf, dtype=np.float32)
    u_max = np.full(size, -np.inf, dtype=np.float32)
    for k in range(size):
        for i in range(n):
            if weights[k, i] != 0.0:
                u_min[k] = min(u_min[k], values[k, i])
                u_max[k] = max(u_max[k], values[k, i])
    lo_f = lo_t.reshape(lo_t.shape[0] * lo_t.shape[1], lo_t.shape[2])
    hi_f = hi_t.reshape(hi_t.shape[0] * hi_t.shape[1], hi_t.shape[2])
    out = np.empty((clips.shape[0], n), dtype=np.float64)
    for c in numba.prange(clips.shape[0]):
        clip = clips[c]
        free = np.empty(size, dtype=np.bool_)
        for k in range(size):
            r = rows[k]
            free[k] = high[clip, r] - u_min[k] <= _NO_WRAP and u_max[k] - low[clip, r] <= _NO_WRAP
        best = np.full(n, np.inf, dtype=np.float32)
        first = block_offsets[clip]
        last = block_offsets[clip + 1]
        args = (rows, free, values, softs, weights)
        if kind == 0:
            _clip_block_bounds(best, lo_f, hi_f, first, last, *args, 0)
        elif kind == 1:
            _clip_block_bounds(best, lo_f, hi_f, first, last, *args, 1)
        else:
            _clip_block_bounds(best, lo_f, hi_f, first, last, *args, 2)
        for i in range(n):
            # float rounding in the kernel may differ from the bound's: keep a margin
            out[c, i] = np.float64(best[i]) * BOUND_MARGIN
    return out


@numba.njit(cache=True, fastmath=_CANBERRA_FASTMATH, error_model="numpy", boundscheck=False)
def _clip_box_bounds(acc, env, base, rows, low, high, values, softs, weights, kind):
    """Add every known (dimension, frame) term of one clip's blocks to ``acc`` (n, padded).

    The clip's envelopes start at ``base`` of the clip-major ``env`` (see
    :func:`_batch_row_bounds`), ``low`` and ``high`` (row_size,) are the clip's smallest and
    largest value of each row; the query is given by :func:`_query_by_dimension`. Where no
    difference between the query value and the clip's values can wrap (all within
    :data:`_NO_WRAP`), the smallest term over a block is the plain one at the block's end
    nearest to the query value, ``|u - v| / (|v| + soft)`` (``l1``: ``|u - v|``), a quarter
    of the operations of :func:`_box_term`. ``kind`` is a literal at the call sites: one
    compiled copy per cost, whose inner loops over the clip's blocks have no branches and
    vectorise (the reciprocal as ``vrcpps`` and a Newton step, see ``_CANBERRA_FASTMATH``).
    """
    padded = acc.shape[1]
    one = np.float32(1.0)
    for k in range(rows.shape[0]):
        r = rows[k]
        start = base + 2 * r * padded
        lo = env[start : start + padded]
        hi = env[start + padded : start + 2 * padded]
        for i in range(acc.shape[0]):
            wk = weights[k, i]
            if wk == 0.0:
                continue
            u = values[k, i]
            soft = softs[k, i]
            row = acc[i]
            if kind == 0 or (high[r] - u <= _NO_WRAP and u - low[r] <= _NO_WRAP):
                for b in range(padded):
                    v = min(max(u, lo[b]), hi[b])
                    if kind == 2:
                        row[b] += wk * abs(u - v)
                    else:
                        row[b] += (wk * abs(u - v)) * (one / (abs(v) + soft))
            else:
                for b in range(padded):
                    row[b] += wk * _box_term(u, soft, lo[b], hi[b], kind)


@numba.njit(cache=True, parallel=True, error_model="numpy", boundscheck=False)
def _batch_row_bounds(q, w, cols, env, bases, counts, low, high, clips, kind, tau):
    """Compute the bounds of :func:`_batch_block_bounds` for queries of few frames (key poses).

    ``env`` holds clip-major float32 envelopes (:func:`_clip_major`): clip ``c``'s
    ``counts[c]`` blocks are one contiguous stretch from ``bases[c]``, row by row (``row``
    = group * n_dims + dim; its minima, then its maxima), each padded to a multiple of
    :data:`LANES` blocks. So a clip's envelopes are read forward through memory, and for
    each known (dimension, frame) the inner loop runs over the clip's blocks (vectorised).
    ``low``, ``high`` (n_clips, row_size) are each clip's range per row. Parallel over
    clips; only the listed clips' envelopes are read.
    """
    n = q.shape[0]
    rows, values, softs, weights = _query_by_dimension(q, w, cols, kind, tau)
    out = np.empty((clips.shape[0], n), dtype=np.float64)
    for c in numba.prange(clips.shape[0]):
        clip = clips[c]
        count = counts[clip]
        padded = (count + LANES - 1) // LANES * LANES
        acc = np.zeros((n, padded), dtype=np.float32)
        args = (rows, low[clip], high[clip], values, softs, weights)
        if kind == 0:
            _clip_box_bounds(acc, env, bases[clip], *args, 0)
        elif kind == 1:
            _clip_box_bounds(acc, env, bases[clip], *args, 1)
        else:
            _clip_box_bounds(acc, env, bases[clip], *args, 2)
        for i in range(n):
            best = np.float32(np.inf)
            for b in range(count):
                best = min(best, acc[i, b])
            # float rounding in the kernel may differ from the bound's: keep a margin
            out[c, i] = np.float64(best) * BOUND_MARGIN
    return out


@numba.njit(cache=True, parallel=True, error_model="numpy", boundscheck=False)
def _clip_major(lo_t, hi_t, block_offsets, bases):
    """Envelopes (n_groups, n_dims, n_blocks) rearranged clip by clip (flat, float32).

    Clip ``c``'s stretch starts at ``bases[c]`` and holds its blocks row by row (``row`` =
    group * n_dims + dim): the row's minima, then its maxima, each padded with copies of
    its last block to a multiple of :data:`LANES`.
    """
    row_size = lo_t.shape[0] * lo_t.shape[1]
    flat_lo = lo_t.reshape(row_size, lo_t.shape[2])
    flat_hi = hi_t.reshape(row_size, hi_t.shape[2])
    out = np.empty(bases[-1], dtype=np.float32)
    for c in numba.prange(block_offsets.shape[0] - 1):
        first = block_offsets[c]
        count = block_offsets[c + 1] - first
        padded = (count + LANES - 1) // LANES * LANES
        for r in range(row_size):
            start = bases[c] + 2 * r * padded
            for b in range(padded):
                last = first + min(b, count - 1)
                out[start + b] = flat_lo[r, last]
                out[start + padded + b] = flat_hi[r, last]
    return out


@dataclass(frozen=True)
class FineEnvelopes:
    """Clip-major envelopes for the bounds of short queries (:func:`_batch_row_bounds`).

    Attributes
    ----------
    env : ndarray, shape (size,), float32
        Clip ``c``'s blocks from ``bases[c]``, row by row: minima then maxima, each padded
        to :data:`LANES` blocks.
    bases : ndarray, shape (n_clips + 1,), int64
    counts : ndarray, shape (n_clips,), int64
        Blocks of each clip.
    low, high : ndarray, shape (n_clips, >= row_size), float32
        Each clip's smallest and largest value of each row (group * n_dims + dim).
    """

    env: np.ndarray
    bases: np.ndarray
    counts: np.ndarray
    low: np.ndarray
    high: np.ndarray

    @classmethod
    def build(
        cls,
        lo_t: np.ndarray,
        hi_t: np.ndarray,
        block_offsets: np.ndarray,
        low: np.ndarray,
        high: np.ndarray,
    ) -> FineEnvelopes:
        """Build the fine envelopes from coarse ones.

        From envelopes of shape (n_groups, n_dims, n_blocks), each clip's first block, and
        the clips' ranges (:func:`_clip_ranges`, at least these rows).
        """
        counts = np.diff(block_offsets).astype(np.int64)
        row_size = lo_t.shape[0] * lo_t.shape[1]
        padded = (counts + LANES - 1) // LANES * LANES
        bases = np.concatenate([[0], np.cumsum(2 * padded * row_size)]).astype(np.int64)
        return cls(_clip_major(lo_t, hi_t, block_offsets, bases), bases, counts, low, high)

    def bounds(self, query: PreparedQuery, clips: np.ndarray, kind: int, tau: float) -> FloatArray:
        """Per-frame lower bounds of the query against the listed clips, shape (k, n)."""
        return np.asarray(
            _batch_row_bounds(
                query.values,
                query.weights,
                query.columns,
                self.env,
                self.bases,
                self.counts,
                self.low,
                self.high,
                clips,
                kind,
                tau,
            )
        )


#: Queries with fewer frames than this get their bounds from :func:`_batch_row_bounds`.
ROW_BOUNDS_BELOW = 16


def clip_envelopes(x: np.ndarray, block: int = ENVELOPE_BLOCK) -> tuple[FloatArray, FloatArray]:
    """Per-block minimum and maximum of a clip's features.

    Parameters
    ----------
    x : ndarray, shape (m, n_joints, n_dims)
    block : int
        Frames per block (the last block may be shorter).

    Returns
    -------
    lo, hi : ndarray, shape (ceil(m / block), n_joints, n_dims)
    """
    if block < 1:
        raise ValueError(f"block must be >= 1, got {block}")
    if x.ndim != 3 or x.shape[0] == 0:
        raise ValueError(f"clip must have shape (m > 0, n_joints, n_dims), got {x.shape}")
    starts = np.arange(0, x.shape[0], block, dtype=np.int64)
    ends = np.minimum(starts + block, x.shape[0])
    lo_t = np.empty(x.shape[1:] + (starts.size,), dtype=np.float32)
    hi_t = np.empty_like(lo_t)
    _block_minmax(np.ascontiguousarray(x, dtype=np.float32), starts, ends, lo_t, hi_t)
    return _untranspose(lo_t), _untranspose(hi_t)


def _untranspose(envelope_t: np.ndarray) -> FloatArray:
    """(n_groups, n_dims, n_blocks) float32 -> (n_blocks, n_groups, n_dims) float64."""
    return np.ascontiguousarray(np.transpose(envelope_t, (2, 0, 1)), dtype=np.float64)


def frame_lower_bounds(
    q: np.ndarray,
    known: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    options: DtwOptions,
) -> FloatArray:
    """Lower bound of each query frame's local cost against any frame inside the envelopes.

    Parameters
    ----------
    q : ndarray, shape (n, n_joints, n_dims)
    known : ndarray, shape (n, n_joints), bool
    lo, hi : ndarray, shape (n_blocks, n_joints, n_dims)
        From :func:`clip_envelopes` (rounded to float32 for the per-dimension costs).
    options : DtwOptions

    Returns
    -------
    ndarray, shape (n,)
        In local-cost units; their sum (divided by the normaliser) bounds the DTW cost.
    """
    prepared = prepare_query(q, known, options)
    kind = options.codes[0]
    block_offsets = np.array([0, lo.shape[0]], dtype=np.int64)
    clips = np.zeros(1, dtype=np.int64)
    args = (prepared.values, prepared.weights, prepared.columns)
    if kind > 2:
        lo64 = np.ascontiguousarray(lo, dtype=np.float64)
        hi64 = np.ascontiguousarray(hi, dtype=np.float64)
        out = _batch_bounds_serial(*args, lo64, hi64, block_offsets, clips, kind, options.tau)
        return np.asarray(out[0])
    # per-dimension costs: the float32 kernels the searches use (envelopes as float32)
    lo_t = np.ascontiguousarray(np.transpose(lo, (1, 2, 0)), dtype=np.float32)
    hi_t = np.ascontiguousarray(np.transpose(hi, (1, 2, 0)), dtype=np.float32)
    low, high = _clip_ranges(lo_t, hi_t, block_offsets)
    if q.shape[0] < ROW_BOUNDS_BELOW:
        fine = FineEnvelopes.build(lo_t, hi_t, block_offsets, low, high)
        out = fine.bounds(prepared, clips, kind, options.tau)
    else:
        out = _batch_block_bounds(
            *args, lo_t, hi_t, block_offsets, low, high, clips, kind, options.tau
        )
    return np.asarray(out[0])


def remaining_bounds(frame_bounds: np.ndarray) -> FloatArray:
    """``out[..., i] = sum(frame_bounds[..., i+1:])``: the cost still to come after row ``i``."""
    fb = np.asarray(frame_bounds, dtype=np.float64)
    suffix = np.cumsum(fb[..., ::-1], axis=-1)[..., ::-1]
    return np.concatenate([suffix[..., 1:], np.zeros(fb.shape[:-1] + (1,))], axis=-1)


def _clip_ranges(
    lo_t: np.ndarray, hi_t: np.ndarray, block_offsets: np.ndarray
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Each clip's smallest and largest value per row, from its envelopes.

    Returns ``low``, ``high`` of shape (n_clips, n_groups * n_dims), float32.
    """
    row_size = lo_t.shape[0] * lo_t.shape[1]
    if block_offsets.size < 2:
        empty = np.zeros((0, row_size), dtype=np.float32)
        return empty, empty
    starts = block_offsets[:-1]
    low = np.minimum.reduceat(lo_t.reshape(row_size, -1), starts, axis=1).T
    high = np.maximum.reduceat(hi_t.reshape(row_size, -1), starts, axis=1).T
    return (
        np.ascontiguousarray(low, dtype=np.float32),
        np.ascontiguousarray(high, dtype=np.float32),
    )
