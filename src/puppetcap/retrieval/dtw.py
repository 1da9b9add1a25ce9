"""Dynamic time warping between a query and database clips, compiled with numba.

Inputs are feature sequences grouped by joint:

- query ``q`` : shape (n, n_joints, n_dims), with a mask ``known`` (n, n_joints) bool;
  joints marked unknown in a query frame are skipped in that frame (never filled);
- clip ``x`` : shape (m, n_joints, n_dims) float32, every joint known.

Local cost between query frame ``i`` and clip frame ``j`` (a :data:`COST_KINDS` entry) is
the **mean over the known dimensions** of a per-dimension (or per-joint) term:

``canberra-paper``
    Lance-Williams' Canberra term on raw angles, ``|a - b| / (|a| + |b|)``, 0 when both
    are 0 (the paper's distance, taken literally on Euler angles in radians).
``canberra``
    Canberra made robust for angles: the difference is wrapped to ``(-pi, pi]`` and the
    denominator is softened, ``|wrap(a - b)| / (|a| + |b| + tau)``, so joints resting near
    0 rad do not turn noise into a full unit of cost and ``pi`` and ``-pi`` agree.
``l1``
    ``|wrap(a - b)|`` in radians (the Manhattan distance on the angle circle).
``geodesic``
    Per joint, the rotation angle between unit quaternions (``n_dims == 4``),
    ``2 acos |<p, q>|`` in radians, averaged over known joints.
``euclidean``
    Per joint, the Euclidean distance between vectors (e.g. joint positions in metres),
    averaged over known joints.

Step patterns (:data:`STEPS`):

``symmetric``
    the classic DTW steps (i-1, j), (i, j-1), (i-1, j-1);
``keyframe``
    each query frame is matched to exactly one clip frame, strictly later than the one the
    previous query frame matched (clip frames in between are skipped at no cost): the
    natural pattern for a handful of key poses.

``subsequence=True`` lets the path start and end anywhere in the clip (open begin and end)
and reports the best segment ``[start, end]`` (inclusive clip frame indices). Without it the
path runs from (0, 0) to (n-1, m-1), optionally inside a Sakoe-Chiba band of ``band``
frames around the diagonal scaled to the two lengths.

Normalisation (:data:`NORMS`): ``none`` (the raw sum), ``query`` (divided by the query
length ``n``: the mean cost per query frame), ``sum`` (divided by ``n + m``).

Pruning: :func:`frame_lower_bounds` gives, for each query frame, a lower bound on its local
cost against any frame of a clip, from per-block envelopes of the clip (an LB_Keogh-style
bound adapted to each cost: each per-dimension term at its smallest over the block's
interval, which is at an end of it, or 0 inside). Because every warping path visits every
query row at least once, their sum bounds the DTW cost from below; the kernel also abandons
early when the best partial cost of a row plus the bounds of the remaining rows exceeds a
threshold (the current k-th best in a search), and returns ``inf`` for any cost above the
threshold. A :class:`ClipSet` keeps envelopes of :data:`ENVELOPE_BLOCK` frames for long
queries (their bounds cost ``n`` terms per block) and of :data:`FINE_BLOCK` frames, stored
clip by clip, for short ones (key poses): a handful of query frames makes fine blocks cheap,
and their much tighter bounds leave few candidates for the kernel.

Speed (``benchmarks/bench_retrieval.py``): local costs are float32 sums, computed a block of
query rows at a time with the inner loops over contiguous clip frames (SIMD, fast-math:
results stay within float32 rounding of the float64 reference), and handed to the
recurrence as float64; the known dimensions of a frame are listed first, so masks cost
nothing in the inner loops. The Canberra loops, where the reciprocal of each denominator
dominates, count operations: two terms share one reciprocal (``vrcpps`` and a Newton step),
two consecutive query frames that know the same joints share one pass over the clip (its
values and magnitudes), and a frame whose known joints are equally weighted sums
unweighted terms and applies the weight once per cost. The recurrence (float64) then sweeps
four rows at a time, so four independent min-add chains overlap in the CPU. Envelopes are
float32 (exact: minima and maxima of float32 frames). The bound loops use the cheaper term
at the interval's nearest end wherever no difference between a query value and a clip's
values can wrap (a quarter of the operations of the general term).
"""

from __future__ import annotations

import types
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: Local cost names, in kernel code order.
COST_KINDS = ("canberra-paper", "canberra", "l1", "geodesic", "euclidean")
#: Step pattern names, in kernel code order.
STEPS = ("symmetric", "keyframe")
#: Cost normalisations, in kernel code order.
NORMS = ("none", "query", "sum")

#: Softening of the robust Canberra denominator, radians.
CANBERRA_TAU = 0.35

#: Factor applied to lower bounds so float32 rounding in the kernels never beats them.
BOUND_MARGIN = 1.0 - 1e-4

#: Batches with fewer (query frame x clip frame) cells than this run on one thread: below
#: it, starting the thread pool costs more than it saves on a busy machine.
PARALLEL_WORK = 4_000_000

#: Clip frames per envelope block in :func:`clip_envelopes` and :class:`ClipSet`.
ENVELOPE_BLOCK = 16
#: Clip frames per block of the finer envelopes of :class:`ClipSet` for short queries.
FINE_BLOCK = 4

_INF = np.inf


@dataclass(frozen=True)
class DtwOptions:
    """How to compare a query with a clip.

    Attributes
    ----------
    cost : str
        One of :data:`COST_KINDS`.
    step : str
        One of :data:`STEPS`.
    subsequence : bool
        Open begin and end in the clip.
    norm : str
        One of :data:`NORMS`.
    band : int
        Sakoe-Chiba radius in frames for full (non-subsequence) DTW; ``-1`` for none.
    tau : float, radians
        Softening of the robust Canberra denominator.
    """

    cost: str = "canberra"
    step: str = "symmetric"
    subsequence: bool = True
    norm: str = "query"
    band: int = -1
    tau: float = CANBERRA_TAU

    def __post_init__(self) -> None:
        if self.cost not in COST_KINDS:
            raise ValueError(f"cost must be one of {', '.join(COST_KINDS)}, got {self.cost!r}")
        if self.step not in STEPS:
            raise ValueError(f"step must be one of {', '.join(STEPS)}, got {self.step!r}")
        if self.norm not in NORMS:
            raise ValueError(f"norm must be one of {', '.join(NORMS)}, got {self.norm!r}")
        if self.band >= 0 and (self.subsequence or self.step != "symmetric"):
            raise ValueError(
                "a warping band applies to full symmetric DTW only (subsequence=False)"
            )
        if not self.tau >= 0:
            raise ValueError(f"tau must be >= 0, got {self.tau}")

    @property
    def codes(self) -> tuple[int, int, int]:
        """Kernel codes ``(cost, step, norm)``."""
        return (
            COST_KINDS.index(self.cost),
            STEPS.index(self.step),
            NORMS.index(self.norm),
        )


#: 2 pi in float32, for wrapping angle differences in the per-dimension cost loops.
_TWO_PI32 = np.float32(2.0 * np.pi)
#: Floor of the query part of a Canberra denominator, the smallest normal float32: the
#: paper's 0/0 case costs 0, and nothing else moves by more than rounding.
_TINY32 = np.float32(np.finfo(np.float32).tiny)
#: Two Canberra terms share one reciprocal when the query parts of both denominators are at
#: least this: their product stays a normal float32.
_PAIR_SOFT = np.float32(1e-18)
#: Fast-math flags of the Canberra loops: all but ``reassoc``, so LLVM keeps
#: ``n * (1 / e)`` as a refined reciprocal (``vrcpps`` and one Newton step, 3 operations)
#: fused into the accumulation, instead of re-forming a division (4 operations and an add).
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
    """Add one dimension's Canberra terms, weighted ``g``, over clip row ``r1`` to ``o0``
    (query value ``u1``, soft ``s1``) and, with ``two``, to ``o1`` (``v1``, ``t1``)."""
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


@numba.njit(cache=True, inline="always")
def _pick(diag, diag_start, up, up_start, left, left_start, c):
    """Symmetric step into one cell: (value, start); ties prefer diag, then up, then left.

    Selects, not branches: the comparisons are unpredictable.
    """
    take_up = up < diag
    best = up if take_up else diag
    best_start = up_start if take_up else diag_start
    take_left = left < best
    best = left if take_left else best
    best_start = left_start if take_left else best_start
    return best + c, best_start


@numba.njit(cache=True, inline="always")
def _pick_value(diag, up, left, c):
    """Symmetric step into one cell without start tracking (whole-clip DTW)."""
    return min(min(diag, up), left) + c


@numba.njit(cache=True, error_model="numpy", boundscheck=False)
def _rows_symmetric(prev, prev_start, cost, n_rows, track):
    """Advance ``prev`` (the last finished row) by ``n_rows`` rows of the symmetric step.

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
                v0, t0 = _pick(d0, ds0, u0, us0, l0, s0, c0[j])
                v1, t1 = _pick(l0, s0, v0, t0, l1, s1, c1[j])
                v2, t2 = _pick(l1, s1, v1, t1, l2, s2, c2[j])
                v3, t3 = _pick(l2, s2, v2, t2, l3, s3, c3[j])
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
                v0 = _pick_value(d0, u0, l0, c0[j])
                v1 = _pick_value(l0, v0, l1, c1[j])
                v2 = _pick_value(l1, v1, l2, c2[j])
                v3 = _pick_value(l2, v2, l3, c3[j])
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
            v0, t0 = _pick(d0, ds0, u0, us0, l0, s0, c0[j])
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
def _first_row(prev, prev_start, c0, subsequence, step):
    """Accumulated costs and path starts of query row 0 into ``prev``, ``prev_start``; their min."""
    m = prev.shape[0]
    if subsequence:
        for j in range(m):
            prev[j] = c0[j]
            prev_start[j] = j
    elif step == 0:
        # whole-clip symmetric: the first row accumulates from (0, 0)
        total = 0.0
        for j in range(m):
            total += c0[j]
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
    q, w, cols, xt, off, m, kind, step, subsequence, norm, band, tau, threshold, lb_rest
):
    """DTW over rolling rows; returns (normalised cost, start, end), or (inf, -1, -1).

    The clip is ``xt[:, :, off : off + m]`` (see :func:`_cost_rows`). ``threshold`` is in
    normalised units: the result is ``inf`` whenever the cost exceeds it, and the kernel
    stops as soon as the best partial cost of a finished row plus ``lb_rest`` of that row
    (a bound on the cost still to come: sum of frame lower bounds of the rows after it)
    exceeds it. Local costs are computed :data:`ROW_BLOCK` rows at a time (vectorised over
    the clip frames), separately from the recurrence, which sweeps four rows at a time.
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
        return _dtw_banded(q, w, cols, xt, off, m, kind, band, tau, limit, lb_rest, scale)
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
            row_min = _first_row(prev, prev_start, cost[0], subsequence, step)
        elif step == 0:
            row_min = _rows_symmetric(prev, prev_start, cost, rows, track)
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
def _dtw_banded(q, w, cols, xt, off, m, kind, band, tau, limit, lb_rest, scale):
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
            total = 0.0
            for j in range(0, hi + 1):
                total += cost[j]
                curr[j] = total
            row_min = cost[0]
        else:
            left = _INF
            diag = prev[lo - 1] if lo > 0 else _INF
            for j in range(lo, hi + 1):
                up = prev[j]
                value = _pick_value(diag, up, left, cost[j - lo])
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


def _serial_and_parallel(impl, **flags):
    """``impl`` compiled twice: serial, and parallel (its ``numba.prange`` spread over threads).

    numba names a function's on-disk cache after its qualified name and keys it by
    signature, not by compile flags, so two builds of one function would load each other's
    machine code. The parallel build is therefore made from a copy of ``impl`` renamed
    ``<name>_parallel``, which gets its own cache files.
    """
    name = impl.__name__ + "_parallel"
    copy = types.FunctionType(impl.__code__, impl.__globals__, name, impl.__defaults__)
    copy.__qualname__ = name
    copy.__doc__ = impl.__doc__
    serial = numba.njit(cache=True, **flags)(impl)
    parallel = numba.njit(cache=True, parallel=True, **flags)(copy)
    return serial, parallel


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
#: Below this distance between a query value and every value of a clip's dimension
#: (radians, a little under pi), no difference wraps: the cheaper bound of
#: :func:`_clip_box_bounds` applies.
_NO_WRAP = np.float32(3.14)


@numba.njit(cache=True, inline="always")
def _box_term(u, soft, lo, hi, kind):
    """Smallest per-dimension cost (``kind`` 0, 1, 2) of query value ``u`` against any clip
    value in ``[lo, hi]``, float32.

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
    """The query's known (dimension, frame) pairs for the bound kernels.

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
    """Same bounds as :func:`_batch_block_bounds`, for queries of few frames (key poses).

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
        """From envelopes of shape (n_groups, n_dims, n_blocks), each clip's first block, and
        the clips' ranges (:func:`_clip_ranges`, at least these rows)."""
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


def _batch_dtw(q, w, cols, frames_t, offsets, lengths, clips, codes, tau, threshold, rests):
    """:func:`_dtw_kernel` of the query against each listed clip: (costs, starts, ends), (k,)."""
    k = clips.shape[0]
    costs = np.empty(k, dtype=np.float64)
    starts = np.empty(k, dtype=np.int64)
    ends = np.empty(k, dtype=np.int64)
    kind, step, subsequence, norm, band = codes[0], codes[1], codes[2] != 0, codes[3], codes[4]
    for c in numba.prange(k):
        clip = clips[c]
        costs[c], starts[c], ends[c] = _dtw_kernel(
            q,
            w,
            cols,
            frames_t,
            offsets[clip],
            lengths[clip],
            kind,
            step,
            subsequence,
            norm,
            band,
            tau,
            threshold,
            rests[c],
        )
    return costs, starts, ends


_batch_dtw_serial, _batch_dtw_parallel = _serial_and_parallel(_batch_dtw, error_model="numpy")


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


def _check_inputs(q: np.ndarray, known: np.ndarray, x: np.ndarray | None = None) -> None:
    if q.ndim != 3:
        raise ValueError(f"query must have shape (n, n_joints, n_dims), got {q.shape}")
    if known.shape != q.shape[:2]:
        raise ValueError(f"known must have shape {q.shape[:2]}, got {known.shape}")
    if q.shape[0] == 0:
        raise ValueError("query has no frames")
    if x is not None:
        if x.ndim != 3 or x.shape[1:] != q.shape[1:]:
            raise ValueError(f"clip shape {x.shape} does not match query shape {q.shape}")
        if x.shape[0] == 0:
            raise ValueError("clip has no frames")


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
    )
    return DtwResult(float(cost), int(start), int(end))


def _envelopes(
    frames: np.ndarray, offsets: np.ndarray, lengths: np.ndarray, block: int
) -> tuple[NDArray[np.int64], NDArray[np.float32], NDArray[np.float32]]:
    """Per-block envelopes of clips stored back to back (see :class:`ClipSet`).

    Returns ``block_offsets`` (n_clips + 1,): the first block of each clip, and ``lo_t``,
    ``hi_t`` of shape (n_groups, n_dims, n_blocks) float32.
    """
    counts = (lengths + block - 1) // block
    block_offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    if lengths.size:
        starts = np.concatenate(
            [off + np.arange(0, n, block) for off, n in zip(offsets, lengths, strict=True)]
        )
        ends = np.minimum(starts + block, np.repeat(offsets + lengths, counts))
    else:
        starts = ends = np.zeros(0, dtype=np.int64)
    lo_t = np.empty(frames.shape[1:] + (starts.size,), dtype=np.float32)
    hi_t = np.empty_like(lo_t)
    _block_minmax(frames, starts, ends, lo_t, hi_t)
    return block_offsets, lo_t, hi_t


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


class ClipSet:
    """Many clips in one array, with per-block envelopes, for batched bounded DTW.

    Parameters
    ----------
    frames : ndarray, shape (total_frames, n_groups, n_dims)
        Clips stored back to back (float32 or float64).
    offsets, lengths : ndarray, shape (n_clips,), int
        Row of each clip's first frame and its number of frames.
    block : int
        Frames per envelope block.
    fine_block : int
        Frames per block of the finer envelopes that bound short queries (fewer than
        :data:`ROW_BOUNDS_BELOW` frames, per-dimension costs).
    fine_groups : int, optional
        Leading groups given fine envelopes (default: all); short queries comparing others
        take the coarse ones.
    """

    def __init__(
        self,
        frames: np.ndarray,
        offsets: np.ndarray,
        lengths: np.ndarray,
        block: int = ENVELOPE_BLOCK,
        fine_block: int = FINE_BLOCK,
        fine_groups: int | None = None,
    ) -> None:
        if block < 1 or fine_block < 1:
            raise ValueError(f"blocks must be >= 1 frame, got {block} and {fine_block}")
        self.offsets = np.ascontiguousarray(offsets, dtype=np.int64)
        self.lengths = np.ascontiguousarray(lengths, dtype=np.int64)
        if frames.ndim != 3:
            raise ValueError(
                f"frames must have shape (total, n_groups, n_dims), got {frames.shape}"
            )
        #: Leading groups with fine envelopes.
        self.fine_groups = frames.shape[1] if fine_groups is None else fine_groups
        if not 0 <= self.fine_groups <= frames.shape[1]:
            raise ValueError(f"fine_groups must be in [0, {frames.shape[1]}], got {fine_groups}")
        if np.any(self.lengths < 1):
            raise ValueError("every clip needs at least one frame")
        if self.lengths.size and int((self.offsets + self.lengths).max()) > frames.shape[0]:
            raise ValueError("clip offsets and lengths run past the frames array")
        #: Clips transposed to (n_groups, n_dims, total_frames), float32: the kernels' layout.
        self.frames_t = np.ascontiguousarray(np.transpose(frames, (1, 2, 0)), dtype=np.float32)
        contiguous = np.ascontiguousarray(frames)
        self.block = block
        #: Per-block envelopes, shape (n_groups, n_dims, n_blocks), float32: clip ``c`` has
        #: blocks ``block_offsets[c] .. block_offsets[c + 1] - 1``, of ``block`` frames each
        #: from its first frame (the last may be shorter).
        self.block_offsets, self.lo_t, self.hi_t = _envelopes(
            contiguous, self.offsets, self.lengths, block
        )
        #: Each clip's smallest and largest value per row (group * n_dims + dim), shape
        #: (n_clips, n_groups * n_dims), float32.
        self.low, self.high = _clip_ranges(self.lo_t, self.hi_t, self.block_offsets)
        self.fine_block = fine_block
        #: Envelopes of the leading ``fine_groups`` groups at ``fine_block`` frames per
        #: block, clip-major: the bounds of short queries.
        fine_offsets, fine_lo_t, fine_hi_t = _envelopes(
            contiguous[:, : self.fine_groups], self.offsets, self.lengths, fine_block
        )
        self.fine = FineEnvelopes.build(fine_lo_t, fine_hi_t, fine_offsets, self.low, self.high)
        self._lo_hi: tuple[FloatArray, FloatArray] | None = None

    @property
    def lo_hi(self) -> tuple[FloatArray, FloatArray]:
        """Envelopes as (n_blocks, n_groups, n_dims) float64, made on first use.

        Only the per-joint costs (geodesic, euclidean) need this layout.
        """
        if self._lo_hi is None:
            self._lo_hi = (_untranspose(self.lo_t), _untranspose(self.hi_t))
        return self._lo_hi

    def leading_groups(self, count: int) -> ClipSet:
        """The same clips restricted to their first ``count`` groups, sharing this set's memory.

        For feature kinds that extend another (e.g. angles followed by their velocities):
        the shorter kind's set costs no second copy of the frames.

        Parameters
        ----------
        count : int
            Number of leading groups kept, 1 <= count <= n_groups.

        Returns
        -------
        ClipSet
        """
        if not 1 <= count <= self.frames_t.shape[0]:
            raise ValueError(f"count must be in [1, {self.frames_t.shape[0]}], got {count}")
        view = object.__new__(ClipSet)
        view.offsets = self.offsets
        view.lengths = self.lengths
        view.block = self.block
        view.block_offsets = self.block_offsets
        view.low = self.low
        view.high = self.high
        view.fine_block = self.fine_block
        # clip-major, row by row: the view reads the leading rows of each clip's stretch
        view.fine_groups = min(self.fine_groups, count)
        view.fine = self.fine
        # slices along the first axis of C-ordered arrays stay C-contiguous views
        view.frames_t = self.frames_t[:count]
        view.lo_t = self.lo_t[:count]
        view.hi_t = self.hi_t[:count]
        view._lo_hi = None
        return view

    @property
    def n_clips(self) -> int:
        """Number of clips."""
        return int(self.offsets.shape[0])

    def _parallel(self, query: PreparedQuery, clips: np.ndarray, per_frame: int) -> bool:
        """Whether a batch is worth the thread start-up (serial below ~PARALLEL_WORK)."""
        work = int(self.lengths[clips].sum()) * query.n_frames * per_frame
        return work >= PARALLEL_WORK and numba.get_num_threads() > 1

    def frame_bounds(
        self, query: PreparedQuery, clips: np.ndarray, options: DtwOptions
    ) -> FloatArray:
        """Per-frame lower bounds of the query against each listed clip, shape (k, n)."""
        if clips.size == 0:
            return np.zeros((0, query.n_frames))
        clips = np.ascontiguousarray(clips, dtype=np.int64)
        kind = options.codes[0]
        if kind <= 2:
            args = (query.values, query.weights, query.columns)
            fine = query.n_frames < ROW_BOUNDS_BELOW and (
                query.columns.size == 0 or int(query.columns.max()) < self.fine_groups
            )
            if fine:
                out = self.fine.bounds(query, clips, kind, options.tau)
            else:
                out = _batch_block_bounds(
                    *args,
                    self.lo_t,
                    self.hi_t,
                    self.block_offsets,
                    self.low,
                    self.high,
                    clips,
                    kind,
                    options.tau,
                )
            return np.asarray(out)
        run = (
            _batch_bounds_parallel
            if self._parallel(query, clips, 1) and self.block > 1
            else _batch_bounds_serial
        )
        lo, hi = self.lo_hi
        return np.asarray(
            run(
                query.values,
                query.weights,
                query.columns,
                lo,
                hi,
                self.block_offsets,
                clips,
                options.codes[0],
                options.tau,
            )
        )

    def dtw_many(
        self,
        query: PreparedQuery,
        clips: np.ndarray,
        options: DtwOptions,
        threshold: float = np.inf,
        frame_bounds: np.ndarray | None = None,
    ) -> tuple[FloatArray, NDArray[np.int64], NDArray[np.int64]]:
        """Bounded DTW of the query against each listed clip (in parallel for big batches).

        Parameters
        ----------
        query : PreparedQuery
        clips : ndarray, shape (k,), int
            Clip indices.
        options : DtwOptions
        threshold : float
            Clips whose normalised cost exceeds it get ``inf`` (abandoned as soon as it must).
        frame_bounds : ndarray, shape (k, n), optional

        Returns
        -------
        costs : ndarray, shape (k,)
        starts, ends : ndarray, shape (k,), int
        """
        kind, step, norm = options.codes
        clips = np.ascontiguousarray(clips, dtype=np.int64)
        rests: np.ndarray = (
            np.zeros((clips.shape[0], query.n_frames))
            if frame_bounds is None
            else remaining_bounds(frame_bounds)
        )
        codes = np.array([kind, step, int(options.subsequence), norm, options.band], dtype=np.int64)
        run = _batch_dtw_parallel if self._parallel(query, clips, self.block) else _batch_dtw_serial
        costs, starts, ends = run(
            query.values,
            query.weights,
            query.columns,
            self.frames_t,
            self.offsets,
            self.lengths,
            clips,
            codes,
            options.tau,
            float(threshold),
            np.ascontiguousarray(rests),
        )
        return np.asarray(costs), np.asarray(starts), np.asarray(ends)
