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

The package, bottom up: :mod:`~puppetcap.retrieval.dtw.options` (the options and
constants), :mod:`~puppetcap.retrieval.dtw.query` (a query laid out for the kernels),
:mod:`~puppetcap.retrieval.dtw.costs` (local costs), :mod:`~puppetcap.retrieval.dtw.recurrence`
(the warping recurrence), :mod:`~puppetcap.retrieval.dtw.bounds` (envelopes and lower
bounds), :mod:`~puppetcap.retrieval.dtw.pairwise` (one query against one clip) and
:mod:`~puppetcap.retrieval.dtw.clipset` (the database's clips, searched in batches). The
public names are importable from this package.
"""

from __future__ import annotations

from puppetcap.retrieval.dtw.bounds import (
    ROW_BOUNDS_BELOW,
    FineEnvelopes,
    clip_envelopes,
    frame_lower_bounds,
    remaining_bounds,
)
from puppetcap.retrieval.dtw.clipset import ClipSet
from puppetcap.retrieval.dtw.options import (
    BOUND_MARGIN,
    CANBERRA_TAU,
    COST_KINDS,
    ENVELOPE_BLOCK,
    FINE_BLOCK,
    NORMS,
    PARALLEL_WORK,
    STEPS,
    DtwOptions,
    FloatArray,
)
from puppetcap.retrieval.dtw.pairwise import DtwResult, dtw
from puppetcap.retrieval.dtw.query import PreparedQuery, prepare_query

__all__ = [
    "BOUND_MARGIN",
    "CANBERRA_TAU",
    "COST_KINDS",
    "ENVELOPE_BLOCK",
    "FINE_BLOCK",
    "NORMS",
    "PARALLEL_WORK",
    "ROW_BOUNDS_BELOW",
    "STEPS",
    "ClipSet",
    "DtwOptions",
    "DtwResult",
    "FineEnvelopes",
    "FloatArray",
    "PreparedQuery",
    "clip_envelopes",
    "dtw",
    "frame_lower_bounds",
    "prepare_query",
    "remaining_bounds",
]
