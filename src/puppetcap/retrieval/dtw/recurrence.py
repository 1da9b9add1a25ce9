"""The DTW recurrence, compiled: symmetric and keyframe steps, open or closed ends, bands.

Costs are float64; rows are swept four at a time with early abandoning against a
threshold plus the lower bounds of the remaining rows (see :mod:`puppetcap.retrieval.dtw`).
"""

from __future__ import annotations

import numba
import numpy as np

from puppetcap.retrieval.dtw.costs import _cost_rows
from puppetcap.retrieval.dtw.options import _INF


@numba.njit(cache=True, inline="always")
def _pick(diag, diag_start, up, up_start, left, left_start, c, penalty):
    """Symmetric step into one cell: (value, start); ties prefer diag, then up, then left.

    ``penalty`` is added to the two non-diagonal steps (up: the query advances while the
    clip stays; left: the clip advances while the query stays). Selects, not branches: the
    comparisons are unpredictable.
    """
    up = up + penalty
    left = left + penalty
    take_up = up < diag
    best = up if take_up else diag
    best_start = up_start if take_up else diag_start
    take_left = left < best
    best = left if take_left else best
    best_start = left_start if take_left else best_start
    return best + c, best_start


@numba.njit(cache=True, inline="always")
def _pick_value(diag, up, left, c, penalty):
    """Symmetric step into one cell without start tracking (whole-clip DTW)."""
    return min(min(diag, up + penalty), left + penalty) + c


@numba.njit(cache=True, error_model="numpy", boundscheck=False)
def _rows_symmetric(prev, prev_start, cost, n_rows, track, penalty):
    """Advance ``prev`` (the last finished row) by ``n_rows`` rows of the symmetric step.

    ``penalty`` is added to each non-diagonal step (:func:`_pick`).

    ``cost[r]`` holds the local costs of the ``r``-th new row. Rows go four at a time in one
    sweep over the columns: the four recurrences are independent chains within a column
    sweep, so the CPU overlaps them instead of waiting on one chain's min-add latency.
    Returns the minimum of the last new row. ``prev`` and ``prev_start`` are overwritten
    with the last new row.
    """
    m = prev.shape[0]
    row_min = _INF
    r = 0
    while r + 4 <= n_rows:
        c0, c1, c2, c3 = cost[r], cost[r + 1], cost[r + 2], cost[r + 3]
        d0 = _INF
        l0 = _INF
        l1 = _INF
        l2 = _INF
        l3 = _INF
        ds0 = np.int32(-1)
        s0 = np.int32(-1)
        s1 = np.int32(-1)
        s2 = np.int32(-1)
        s3 = np.int32(-1)
        row_min = _INF
        if track:
            for j in range(m):
                u0 = prev[j]
                us0 = prev_start[j]
                v0, t0 = _pick(d0, ds0, u0, us0, l0, s0, c0[j], penalty)
                v1, t1 = _pick(l0, s0, v0, t0, l1, s1, c1[j], penalty)
                v2, t2 = _pick(l1, s1, v1, t1, l2, s2, c2[j], penalty)
                v3, t3 = _pick(l2, s2, v2, t2, l3, s3, c3[j], penalty)
                d0 = u0
                ds0 = us0
                l0, l1, l2, l3 = v0, v1, v2, v3
                s0, s1, s2, s3 = t0, t1, t2, t3
                prev[j] = v3
                prev_start[j] = t3
                row_min = min(row_min, v3)
        else:
            for j in range(m):
                u0 = prev[j]
                v0 = _pick_value(d0, u0, l0, c0[j], penalty)
                v1 = _pick_value(l0, v0, l1, c1[j], penalty)
                v2 = _pick_value(l1, v1, l2, c2[j], penalty)
                v3 = _pick_value(l2, v2, l3, c3[j], penalty)
                d0 = u0
                l0, l1, l2, l3 = v0, v1, v2, v3
                prev[j] = v3
                row_min = min(row_min, v3)
        r += 4
    while r < n_rows:
        c0 = cost[r]
        d0 = _INF
        l0 = _INF
        ds0 = np.int32(-1)
        s0 = np.int32(-1)
        row_min = _INF
        for j in range(m):
            u0 = prev[j]
            us0 = prev_start[j]
            v0, t0 = _pick(d0, ds0, u0, us0, l0, s0, c0[j], penalty)
            d0 = u0
            ds0 = us0
            l0 = v0
            s0 = t0
            prev[j] = v0
            prev_start[j] = t0
            row_min = min(row_min, v0)
        r += 1
    return row_min


@numba.njit(cache=True, inline="always")
def _run_update(run, run_start, value, value_start):
    take = value < run
    return (value if take else run), (value_start if take else run_start)


@numba.njit(cache=True, error_model="numpy", boundscheck=False)
def _rows_keyframe(prev, prev_start, cost, n_rows):
    """Like :func:`_rows_symmetric` for the keyframe step.

    ``D[i, j] = c[i, j] + min_{j' < j} D[i-1, j']``: each row keeps a running minimum (and
    its start) of the row above; ties keep the earliest column.
    """
    m = prev.shape[0]
    row_min = _INF
    r = 0
    while r + 4 <= n_rows:
        c0, c1, c2, c3 = cost[r], cost[r + 1], cost[r + 2], cost[r + 3]
        run0 = _INF
        run1 = _INF
        run2 = _INF
        run3 = _INF
        rs0 = np.int32(-1)
        rs1 = np.int32(-1)
        rs2 = np.int32(-1)
        rs3 = np.int32(-1)
        row_min = _INF
        for j in range(m):
            v0 = run0 + c0[j]
            v1 = run1 + c1[j]
            v2 = run2 + c2[j]
            v3 = run3 + c3[j]
            t0, t1, t2, t3 = rs0, rs1, rs2, rs3
            run0, rs0 = _run_update(run0, rs0, prev[j], prev_start[j])
            run1, rs1 = _run_update(run1, rs1, v0, t0)
            run2, rs2 = _run_update(run2, rs2, v1, t1)
            run3, rs3 = _run_update(run3, rs3, v2, t2)
            prev[j] = v3
            prev_start[j] = t3
            row_min = min(row_min, v3)
        r += 4
    while r < n_rows:
        c0 = cost[r]
        run0 = _INF
        rs0 = np.int32(-1)
        row_min = _INF
        for j in range(m):
            v0 = run0 + c0[j]
            t0 = rs0
            run0, rs0 = _run_update(run0, rs0, prev[j], prev_start[j])
            prev[j] = v0
            prev_start[j] = t0
            row_min = min(row_min, v0)
        r += 1
    return row_min


#: Query rows whose local costs are computed together before the recurrence sweeps them.
ROW_BLOCK = 8


@numba.njit(cache=True, error_model="numpy", boundscheck=False)
def _first_row(prev, prev_start, c0, subsequence, step, penalty):
    """Accumulated costs and path starts of query row 0 into ``prev``, ``prev_start``; their min.

    Whole-clip symmetric DTW reaches row 0's later cells by left steps, ``penalty`` each.
    """
    m = prev.shape[0]
    if subsequence:
        for j in range(m):
            prev[j] = c0[j]
            prev_start[j] = j
    elif step == 0:
        # whole-clip symmetric: the first row accumulates from (0, 0)
        total = c0[0]
        prev[0] = total
        for j in range(1, m):
            total += c0[j] + penalty
            prev[j] = total
        prev_start[:] = 0
    else:
        prev[:] = _INF
        prev_start[:] = -1
        prev[0] = c0[0]
        prev_start[0] = 0
    row_min = _INF
    for j in range(m):
        row_min = min(row_min, prev[j])
    return row_min


@numba.njit(cache=True, error_model="numpy", boundscheck=False)
def _dtw_kernel(
    q, w, cols, xt, off, m, kind, step, subsequence, norm, band, tau, threshold, lb_rest, penalty
):
    """DTW over rolling rows; returns (normalised cost, start, end), or (inf, -1, -1).

    The clip is ``xt[:, :, off : off + m]`` (see :func:`_cost_rows`). ``threshold`` is in
    normalised units: the result is ``inf`` whenever the cost exceeds it, and the kernel
    stops as soon as the best partial cost of a finished row plus ``lb_rest`` of that row
    (a bound on the cost still to come: sum of frame lower bounds of the rows after it)
    exceeds it. Local costs are computed :data:`ROW_BLOCK` rows at a time (vectorised over
    the clip frames), separately from the recurrence, which sweeps four rows at a time.
    ``penalty`` (symmetric step; local-cost units) is added to every non-diagonal step
    before normalisation: it only raises costs, so the bounds stay valid.
    """
    n = q.shape[0]
    if norm == 1:
        scale = float(n)
    elif norm == 2:
        scale = float(n + m)
    else:
        scale = 1.0
    limit = threshold * scale
    if band >= 0 and not subsequence and step == 0:
        return _dtw_banded(q, w, cols, xt, off, m, kind, band, tau, limit, lb_rest, scale, penalty)
    prev = np.empty(m)
    prev_start = np.empty(m, dtype=np.int32)
    cost = np.empty((ROW_BLOCK, m))
    scratch = np.empty((2, m), dtype=np.float32)
    track = subsequence
    i = np.int64(0)  # not a literal, which would compile a second copy of _cost_rows
    while i < n:
        # blocks of 1, 1, 2, 4, 8, 8, ... rows: the abandoning test runs after each block,
        # so a candidate dropped after k rows costs at most about 2k rows of work
        rows = max(1, min(ROW_BLOCK, i, n - i))
        _cost_rows(q, w, cols, i, rows, xt, off, m, kind, tau, cost, scratch)
        if i == 0:
            row_min = _first_row(prev, prev_start, cost[0], subsequence, step, penalty)
        elif step == 0:
            row_min = _rows_symmetric(prev, prev_start, cost, rows, track, penalty)
        else:
            row_min = _rows_keyframe(prev, prev_start, cost, rows)
        i += rows
        if row_min + lb_rest[i - 1] > limit:
            return _INF, -1, -1
    if subsequence:
        best = _INF
        end = -1
        for j in range(m):
            if prev[j] < best:
                best = prev[j]
                end = j
        if end < 0 or best > limit:
            return _INF, -1, -1
        return best / scale, prev_start[end], end
    if prev[m - 1] == _INF or prev[m - 1] > limit:
        return _INF, -1, -1
    return prev[m - 1] / scale, 0, m - 1


@numba.njit(cache=True, error_model="numpy", boundscheck=False)
def _dtw_banded(q, w, cols, xt, off, m, kind, band, tau, limit, lb_rest, scale, penalty):
    """Whole-clip symmetric DTW inside a Sakoe-Chiba band, row by row (see `_dtw_kernel`)."""
    n = q.shape[0]
    prev = np.full(m, _INF)
    curr = np.full(m, _INF)
    block = np.empty((1, m))
    scratch = np.empty((2, m), dtype=np.float32)
    for i in range(n):
        centre = (i * (m - 1)) / (n - 1) if n > 1 else 0.0
        lo = max(0, int(np.ceil(centre - band)))
        hi = min(m - 1, int(np.floor(centre + band)))
        # np.int64(1), not the literal 1, which would compile another copy of _cost_rows
        _cost_rows(q, w, cols, i, np.int64(1), xt, off + lo, hi - lo + 1, kind, tau, block, scratch)
        # the costs of clip frames lo..hi; cells outside the band stay unreachable
        cost = block[0, : hi - lo + 1]
        curr[:] = _INF
        row_min = _INF
        if i == 0:
            total = cost[0]
            curr[0] = total
            for j in range(1, hi + 1):
                total += cost[j] + penalty
                curr[j] = total
            row_min = cost[0]
        else:
            left = _INF
            diag = prev[lo - 1] if lo > 0 else _INF
            for j in range(lo, hi + 1):
                up = prev[j]
                value = _pick_value(diag, up, left, cost[j - lo], penalty)
                diag = up
                curr[j] = value
                left = value
                row_min = min(row_min, value)
        if row_min + lb_rest[i] > limit:
            return _INF, -1, -1
        prev, curr = curr, prev
    if prev[m - 1] == _INF or prev[m - 1] > limit:
        return _INF, -1, -1
    return prev[m - 1] / scale, 0, m - 1
