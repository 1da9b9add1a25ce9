"""DTW local costs, compiled: a block of query rows against contiguous clip frames.

Each :data:`~puppetcap.retrieval.dtw.options.COST_KINDS` term, as float32 sums with the
known dimensions of a frame listed first; the Canberra loops share reciprocals between
terms and passes between query frames that know the same joints (see
:mod:`puppetcap.retrieval.dtw`).
"""

from __future__ import annotations

import numba
import numpy as np

from puppetcap.retrieval.dtw.options import _TINY32, _TWO_PI32

_PAIR_SOFT = np.float32(1e-18)

_CANBERRA_FASTMATH = {"nnan", "ninf", "nsz", "arcp", "contract", "afn"}


@numba.njit(cache=True, inline="always")
def _canberra_soft(u, tau, kind):
    """Query part of a Canberra denominator: ``|u| + tau`` (kind 1) or ``|u|`` (kind 0)."""
    return abs(u) + tau if kind == 1 else abs(u)


@numba.njit(cache=True, inline="always")
def _canberra_parts(u, soft, x, ax, kind):
    """Numerator and denominator of the Canberra term of query value ``u`` and clip value ``x``.

    ``soft`` is :func:`_canberra_soft` of ``u`` (at least the float32 floor) and ``ax`` is
    ``|x|``: kind 1 (robust) gives ``(|wrap(u - x)|, |x| + |u| + tau)``, kind 0 (paper)
    ``(|u - x|, |x| + |u|)``.
    """
    d = abs(u - x)
    if kind == 1:
        d = min(d, _TWO_PI32 - d)
    return d, ax + soft


@numba.njit(cache=True, inline="always")
def _canberra_pair(u1, s1, u2, s2, x1, a1, x2, a2, kind):
    """Two Canberra terms with one reciprocal: ``n1 / e1 + n2 / e2 = (n1 e2 + n2 e1) / (e1 e2)``."""
    n1, e1 = _canberra_parts(u1, s1, x1, a1, kind)
    n2, e2 = _canberra_parts(u2, s2, x2, a2, kind)
    return (n1 * e2 + n2 * e1) * (np.float32(1.0) / (e1 * e2))


@numba.njit(cache=True, error_model="numpy", boundscheck=False)
def _row_weight(w, i):
    """Weight shared by the known groups of query frame ``i``: 0 if none is known, -1 if unequal."""
    common = np.float32(0.0)
    for a in range(w.shape[1]):
        wa = w[i, a]
        if wa == 0.0:
            continue
        if common == 0.0:
            common = wa
        elif wa != common:
            return np.float32(-1.0)
    return common


@numba.njit(cache=True, inline="always")
def _canberra_single(r1, u1, s1, v1, t1, g, o0, o1, kind, two):
    """Add one dimension's Canberra terms, weighted ``g``, over clip row ``r1``.

    To ``o0`` (query value ``u1``, soft ``s1``) and, with ``two``, to ``o1`` (``v1``, ``t1``).
    """
    for j in range(o0.shape[0]):
        x1 = r1[j]
        a1 = abs(x1)
        n1, e1 = _canberra_parts(u1, s1, x1, a1, kind)
        o0[j] += (g * n1) * (np.float32(1.0) / e1)
        if two:
            n2, e2 = _canberra_parts(v1, t1, x1, a1, kind)
            o1[j] += (g * n2) * (np.float32(1.0) / e2)


@numba.njit(cache=True, error_model="numpy", boundscheck=False)
def _same_weights(w, i, k):
    """Whether query frames ``i`` and ``k`` weight every group alike."""
    differ = 0
    for a in range(w.shape[1]):
        differ += w[i, a] != w[k, a]
    return differ == 0


@numba.njit(cache=True, error_model="numpy", boundscheck=False)
def _same_known(w, i, k):
    """Whether query frames ``i`` and ``k`` know the same groups."""
    differ = 0
    for a in range(w.shape[1]):
        differ += (w[i, a] == 0.0) != (w[k, a] == 0.0)
    return differ == 0


@numba.njit(cache=True, fastmath=_CANBERRA_FASTMATH, error_model="numpy", boundscheck=False)
def _canberra_rows(q, w, cols, i, xt, start, tau, o0, o1, kind, two):
    """Canberra sums (``kind`` 0 or 1) of query frame ``i`` (and ``i + 1`` with ``two``).

    Writes ``o0`` (and ``o1``), float32 of one width, for the clip frames from column
    ``start`` of ``xt`` (see :func:`_cost_rows`), and returns the factors that turn them
    into local costs. When all known groups of a frame share one weight (the mean over
    known dimensions that :func:`prepare_query` gives), the sums are unweighted and the
    factor is that weight; otherwise each term is weighted and the factor is 1. ``two``
    (the caller checks that both frames have one weight each and the same known groups)
    serves both frames from one pass over the clip: clip values and magnitudes are loaded
    and computed once. The known dimensions are listed first (no mask tests in the inner
    loops) and two dimensions share one reciprocal (:func:`_canberra_pair`), the most
    expensive operation of the loop. ``kind`` and ``two`` are literals at the call sites,
    so each case compiles to its own loops.
    """
    n_dims = q.shape[2]
    tau32 = np.float32(tau)
    size = q.shape[1] * n_dims
    rows = np.empty(size, dtype=np.int64)
    values = np.empty((2, size), dtype=np.float32)
    softs = np.empty((2, size), dtype=np.float32)
    weights = np.empty(size, dtype=np.float32)
    i1 = i + 1 if two else i
    # the known dimensions, first those that may share a reciprocal (see _PAIR_SOFT)
    count = 0
    pairable = 0
    for first in (True, False):
        for a in range(q.shape[1]):
            if w[i, a] == 0.0:
                continue
            for d in range(n_dims):
                s0 = _canberra_soft(q[i, a, d], tau32, kind)
                s1 = _canberra_soft(q[i1, a, d], tau32, kind)
                if (s0 >= _PAIR_SOFT and s1 >= _PAIR_SOFT) != first:
                    continue
                rows[count] = cols[a] * n_dims + d
                values[0, count] = q[i, a, d]
                softs[0, count] = max(s0, _TINY32)
                values[1, count] = q[i1, a, d]
                softs[1, count] = max(s1, _TINY32)
                weights[count] = w[i, a]
                count += 1
        if first:
            pairable = count
    common = _row_weight(w, i)
    flat = xt.reshape(xt.shape[0] * n_dims, xt.shape[2])
    width = o0.shape[0]
    stop = start + width
    o0[:] = 0.0
    if two:
        o1[:] = 0.0
    k = 0
    if common > 0.0:
        while k + 1 < pairable:
            r1 = flat[rows[k], start:stop]
            r2 = flat[rows[k + 1], start:stop]
            u1, u2 = values[0, k], values[0, k + 1]
            s1, s2 = softs[0, k], softs[0, k + 1]
            v1, v2 = values[1, k], values[1, k + 1]
            t1, t2 = softs[1, k], softs[1, k + 1]
            for j in range(width):
                x1 = r1[j]
                x2 = r2[j]
                a1 = abs(x1)
                a2 = abs(x2)
                o0[j] += _canberra_pair(u1, s1, u2, s2, x1, a1, x2, a2, kind)
                if two:
                    o1[j] += _canberra_pair(v1, t1, v2, t2, x1, a1, x2, a2, kind)
            k += 2
    else:
        # unequal weights (e.g. feature parts weighted, Variant.part_weights; with ``two``
        # the same in both frames): two dimensions of one weight still share a reciprocal,
        # the pair's sum weighted once
        while k + 1 < pairable:
            g = weights[k]
            r1 = flat[rows[k], start:stop]
            u1, s1 = values[0, k], softs[0, k]
            v1, t1 = values[1, k], softs[1, k]
            if weights[k + 1] != g:
                _canberra_single(r1, u1, s1, v1, t1, g, o0, o1, kind, two)
                k += 1
                continue
            r2 = flat[rows[k + 1], start:stop]
            u2, s2 = values[0, k + 1], softs[0, k + 1]
            v2, t2 = values[1, k + 1], softs[1, k + 1]
            for j in range(width):
                x1 = r1[j]
                x2 = r2[j]
                a1 = abs(x1)
                a2 = abs(x2)
                o0[j] += g * _canberra_pair(u1, s1, u2, s2, x1, a1, x2, a2, kind)
                if two:
                    o1[j] += g * _canberra_pair(v1, t1, v2, t2, x1, a1, x2, a2, kind)
            k += 2
    # dimensions left over, those with query parts below _PAIR_SOFT (the paper's term at
    # u = 0), or each dimension of a frame with unequal weights
    while k < count:
        r1 = flat[rows[k], start:stop]
        u1, s1 = values[0, k], softs[0, k]
        v1, t1 = values[1, k], softs[1, k]
        g = np.float32(1.0) if common > 0.0 else weights[k]
        _canberra_single(r1, u1, s1, v1, t1, g, o0, o1, kind, two)
        k += 1
    scale0 = common if common > 0.0 else np.float32(1.0)
    scale1 = _row_weight(w, i1) if (two and common > 0.0) else scale0
    return scale0, scale1


@numba.njit(cache=True, fastmath=True, error_model="numpy", boundscheck=False)
def _other_row(q, w, cols, i, xt, start, kind, o, t):
    """Local costs (``kind`` 2, 3 or 4) of query frame ``i`` into ``o`` (see :func:`_cost_rows`).

    The clip frames start at column ``start`` of ``xt``; ``t`` is float32 scratch of the
    width of ``o``. Per-dimension costs take inputs in [-pi, pi], where a difference wraps
    with one reflection.
    """
    n_dims = q.shape[2]
    one = np.float32(1.0)
    two = np.float32(2.0)
    width = o.shape[0]
    stop = start + width
    o[:] = 0.0
    for a in range(q.shape[1]):
        wa = w[i, a]
        if wa == 0.0:
            continue
        c = cols[a]
        if kind == 2:
            for d in range(n_dims):
                u = q[i, a, d]
                row = xt[c, d, start:stop]
                for j in range(width):
                    diff = abs(u - row[j])
                    o[j] += wa * min(diff, _TWO_PI32 - diff)
        else:
            t[:] = 0.0
            for d in range(n_dims):
                u = q[i, a, d]
                row = xt[c, d, start:stop]
                if kind == 3:
                    for j in range(width):
                        t[j] += u * row[j]
                else:
                    for j in range(width):
                        diff = u - row[j]
                        t[j] += diff * diff
            if kind == 3:
                for j in range(width):
                    o[j] += wa * two * np.arccos(min(abs(t[j]), one))
            else:
                for j in range(width):
                    o[j] += wa * np.sqrt(t[j])


@numba.njit(cache=True, fastmath=True, error_model="numpy", boundscheck=False)
def _store_row(dst, src, scale):
    """``dst[j] = scale * src[j]`` in float64 (the recurrence's type)."""
    s = np.float64(scale)
    for j in range(src.shape[0]):
        dst[j] = s * np.float64(src[j])


@numba.njit(cache=True, error_model="numpy", boundscheck=False)
def _cost_rows(q, w, cols, i, n_rows, xt, start, width, kind, tau, cost, scratch):
    """Local costs of query frames ``i .. i + n_rows - 1`` against clip frames ``start ..``.

    Row ``r`` goes to ``cost[r, :width]`` (float64, the recurrence's type; the costs
    themselves are float32 sums). ``xt`` holds clips transposed, shape (n_groups, n_dims,
    total_frames), C order, so the inner loops run over ``width`` contiguous clip frames
    (SIMD). ``q[i, a]`` is compared with clip group ``cols[a]``; ``w[i, a]`` is 0 for
    unknown groups and ``1 / (number of known dims)`` (per-dimension costs) or ``1 /
    (number of known joints)`` (per-joint costs) otherwise, so the sum is the mean over what
    is known. ``scratch`` is float32, shape (2, >= width). Consecutive frames with the same
    known groups and one shared weight each take one Canberra pass over the clip together
    (:func:`_canberra_rows`).
    """
    o0 = scratch[0, :width]
    o1 = scratch[1, :width]
    r = 0
    while r < n_rows:
        row = i + r
        if kind > 1:
            _other_row(q, w, cols, row, xt, start, kind, o0, o1)
            _store_row(cost[r, :width], o0, np.float32(1.0))
            r += 1
            continue
        weight = _row_weight(w, row)
        two = (
            r + 1 < n_rows
            and _same_known(w, row, row + 1)
            and ((weight > 0.0 and _row_weight(w, row + 1) > 0.0) or _same_weights(w, row, row + 1))
        )
        # literal (kind, two): one compiled copy of the loops per case, no tests inside them
        if kind == 1:
            if two:
                s0, s1 = _canberra_rows(q, w, cols, row, xt, start, tau, o0, o1, 1, True)
            else:
                s0, s1 = _canberra_rows(q, w, cols, row, xt, start, tau, o0, o1, 1, False)
        elif two:
            s0, s1 = _canberra_rows(q, w, cols, row, xt, start, tau, o0, o1, 0, True)
        else:
            s0, s1 = _canberra_rows(q, w, cols, row, xt, start, tau, o0, o1, 0, False)
        _store_row(cost[r, :width], o0, s0)
        if two:
            _store_row(cost[r + 1, :width], o1, s1)
        r += 2 if two else 1
