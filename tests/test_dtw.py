"""The compiled DTW kernels equal the plain reference on random inputs; bounds are bounds."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from puppetcap.retrieval.dtw import (
    COST_KINDS,
    ROW_BOUNDS_BELOW,
    ClipSet,
    DtwOptions,
    PreparedQuery,
    clip_envelopes,
    dtw,
    frame_lower_bounds,
    prepare_query,
)
from puppetcap.retrieval.dtw.bounds import _batch_bounds_parallel, _batch_bounds_serial
from puppetcap.retrieval.dtw.clipset import _batch_dtw_parallel, _batch_dtw_serial
from puppetcap.retrieval.reference import dtw_reference, local_cost_matrix
from puppetcap.skeleton.rotations import random_quaternions


def _random_case(rng: np.random.Generator, cost: str, n: int, m: int, n_joints: int = 4):
    if cost == "geodesic":
        q = random_quaternions(n * n_joints, rng).reshape(n, n_joints, 4)
        x = random_quaternions(m * n_joints, rng).reshape(m, n_joints, 4).astype(np.float32)
    else:
        q = rng.uniform(-np.pi, np.pi, size=(n, n_joints, 3))
        x = rng.uniform(-np.pi, np.pi, size=(m, n_joints, 3)).astype(np.float32)
        # exact zeros exercise the 0/0 case of the Canberra term
        q[rng.random(q.shape) < 0.1] = 0.0
        x[rng.random(x.shape) < 0.1] = 0.0
    known = rng.random((n, n_joints)) < 0.75
    known[rng.integers(0, n)] = False  # a frame with nothing known costs 0
    return q, known, x


OPTION_SETS = [
    DtwOptions(step="symmetric", subsequence=True, norm="query"),
    DtwOptions(step="symmetric", subsequence=False, norm="sum"),
    DtwOptions(step="symmetric", subsequence=False, norm="none", band=3),
    DtwOptions(step="keyframe", subsequence=True, norm="query"),
    DtwOptions(step="keyframe", subsequence=False, norm="none"),
]


@pytest.mark.parametrize("cost", COST_KINDS)
@pytest.mark.parametrize("opt_index", range(len(OPTION_SETS)))
def test_kernel_equals_reference(cost: str, opt_index: int) -> None:
    rng = np.random.default_rng(100 + opt_index)
    options = replace(OPTION_SETS[opt_index], cost=cost)
    for _ in range(6):
        n, m = int(rng.integers(2, 9)), int(rng.integers(9, 30))
        q, known, x = _random_case(rng, cost, n, m)
        got = dtw(q, known, x, options)
        ref = dtw_reference(q, known, x, options)
        assert got.cost == pytest.approx(ref.cost, rel=1e-5, abs=1e-6)
        assert (got.start, got.end) == (ref.start, ref.end)
        if np.isfinite(ref.cost):
            assert ref.path[0, 0] == 0 and ref.path[-1, 0] == n - 1


PENALTY_SETS = [
    DtwOptions(subsequence=True, norm="query", step_penalty=0.1),
    DtwOptions(subsequence=False, norm="sum", step_penalty=0.3),
    DtwOptions(subsequence=False, norm="none", band=3, step_penalty=0.05),
]


@pytest.mark.parametrize("cost", ["canberra", "l1", "euclidean"])
@pytest.mark.parametrize("opt_index", range(len(PENALTY_SETS)))
def test_step_penalty_kernel_equals_reference(cost: str, opt_index: int) -> None:
    """The compiled recurrence with a step penalty equals the textbook one, long queries too."""
    rng = np.random.default_rng(700 + opt_index)
    options = replace(PENALTY_SETS[opt_index], cost=cost)
    # n from 2 to 21: the kernel's single-row tail and its four-row sweeps
    for n in (2, 3, 5, 9, 21):
        m = int(rng.integers(n + 3, 40))
        q, known, x = _random_case(rng, cost, n, m)
        got = dtw(q, known, x, options)
        ref = dtw_reference(q, known, x, options)
        assert got.cost == pytest.approx(ref.cost, rel=1e-5, abs=1e-6)
        assert (got.start, got.end) == (ref.start, ref.end)
        # the penalty only adds: never below the plain cost
        plain = dtw(q, known, x, replace(options, step_penalty=0.0))
        assert got.cost >= plain.cost - 1e-9


def test_step_penalty_ranks_a_squeezed_match_below_a_whole_one() -> None:
    """A known answer: a query that holds a pose and then moves, against two clips.

    Clip ``a`` has the pose and the move in two frames: without the penalty the query's
    held frames all sit on its first frame (three vertical steps, free) and it matches
    exactly; clip ``b`` has the query's timing but a move 50 % too large. With the penalty
    of 0.2 the three vertical steps cost 0.6 / 5 frames and ``b`` (0.5 rad on one of three
    dimensions, in one of five frames) comes first.
    """
    q = np.zeros((5, 1, 3))
    q[4, 0, 0] = 1.0
    known = np.ones((5, 1), dtype=bool)
    a = np.zeros((2, 1, 3), dtype=np.float32)
    a[1, 0, 0] = 1.0
    b = np.zeros((5, 1, 3), dtype=np.float32)
    b[4, 0, 0] = 1.5
    plain, penalised = DtwOptions(cost="l1"), DtwOptions(cost="l1", step_penalty=0.2)
    assert dtw(q, known, a, plain).cost == 0.0
    assert dtw(q, known, a, penalised).cost == pytest.approx(3 * 0.2 / 5)
    for options in (plain, penalised):
        assert dtw(q, known, b, options).cost == pytest.approx(0.5 / 3 / 5)


def test_masked_joint_is_skipped_not_filled() -> None:
    rng = np.random.default_rng(3)
    q, _, x = _random_case(rng, "canberra", 5, 12)
    known = np.ones((5, 4), dtype=bool)
    known[2, 1] = False
    options = DtwOptions()
    base = dtw(q, known, x, options).cost
    q_changed = q.copy()
    q_changed[2, 1] += 1.0  # an unknown joint's value must not matter
    assert dtw(q_changed, known, x, options).cost == base
    q_changed[2, 0] += 1.0  # a known one must
    assert dtw(q_changed, known, x, options).cost != base
    # normalised by the number of known dims: one known joint equal to the clip's gives 0
    c = local_cost_matrix(q[:1], np.array([[True, False, False, False]]), q[:1], "canberra", 0.35)
    assert c[0, 0] == 0.0


def test_subsequence_finds_planted_segment() -> None:
    rng = np.random.default_rng(5)
    x = rng.uniform(-np.pi, np.pi, size=(200, 5, 3)).astype(np.float32)
    known = np.ones((10, 5), dtype=bool)
    # a dense window for the symmetric step, key poses every 3rd frame for the keyframe step
    for step, stride in (("symmetric", 1), ("keyframe", 3)):
        q = x[120 : 120 + 10 * stride : stride].astype(np.float64)
        q += rng.normal(0, 0.01, size=q.shape)
        res = dtw(q, known, x, DtwOptions(step=step))
        assert (res.start, res.end) == (120, 120 + 9 * stride)
        assert res.cost < 0.05


@pytest.mark.parametrize("cost", COST_KINDS)
def test_lower_bounds_bound_costs_and_abandoning_is_exact(cost: str) -> None:
    rng = np.random.default_rng(11)
    for trial in range(5):
        q, known, x = _random_case(rng, cost, 6, 70)
        lo, hi = clip_envelopes(x, block=8)
        bounds = frame_lower_bounds(q, known, lo, hi, DtwOptions(cost=cost))
        c = local_cost_matrix(q, known, x, cost, 0.35)
        assert np.all(bounds <= c.min(axis=1) * (1 + 1e-6) + 1e-9)
        if cost != "geodesic":
            assert np.any(bounds > 0) or trial > 0
        for options in (DtwOptions(cost=cost), DtwOptions(cost=cost, step="keyframe")):
            exact = dtw(q, known, x, options)
            assert bounds.sum() / q.shape[0] <= exact.cost + 1e-9
            # above the threshold: identical result; below: abandoned
            kept = dtw(q, known, x, options, threshold=exact.cost * 1.0001, frame_bounds=bounds)
            assert kept == exact
            dropped = dtw(q, known, x, options, threshold=exact.cost * 0.9, frame_bounds=bounds)
            assert dropped.cost == np.inf


def test_wrap_around_and_zero_handling() -> None:
    # pi - e and -pi + e are close angles for the robust variant, far for the paper's
    q = np.full((1, 1, 3), np.pi - 0.01)
    x = np.full((1, 1, 3), -np.pi + 0.01, dtype=np.float32)
    known = np.ones((1, 1), dtype=bool)
    robust = dtw(q, known, x, DtwOptions(cost="canberra")).cost
    paper = dtw(q, known, x, DtwOptions(cost="canberra-paper")).cost
    assert robust < 0.01 and paper == pytest.approx(1.0)
    zero = np.zeros((1, 1, 3))
    assert dtw(zero, known, zero.astype(np.float32), DtwOptions(cost="canberra-paper")).cost == 0
    # the paper's term is 1 for any pair of opposite signs or with one zero, however small
    tiny_q = np.array([[[1e-30, 0.0, -2e-20]]])
    tiny_x = np.array([[[0.0, 1e-30, 3e-20]]], dtype=np.float32)
    assert dtw(tiny_q, known, tiny_x, DtwOptions(cost="canberra-paper")).cost == pytest.approx(1.0)


def test_bad_options_rejected() -> None:
    with pytest.raises(ValueError, match="cost"):
        DtwOptions(cost="cosine")
    with pytest.raises(ValueError, match="band"):
        DtwOptions(band=3, subsequence=True)
    with pytest.raises(ValueError, match="step_penalty"):
        DtwOptions(step_penalty=-0.1)
    with pytest.raises(ValueError, match="symmetric"):
        DtwOptions(step="keyframe", step_penalty=0.1)
    q = np.zeros((3, 2, 3))
    with pytest.raises(ValueError, match="known"):
        dtw(q, np.ones((3, 3), bool), q.astype(np.float32), DtwOptions())


@pytest.mark.parametrize("cost", COST_KINDS)
def test_batched_clip_set_equals_single_calls(cost: str) -> None:
    rng = np.random.default_rng(21)
    clips = [_random_case(rng, cost, 6, int(m))[2] for m in (40, 17, 65)]
    q, known, _ = _random_case(rng, cost, 6, 10)
    frames = np.concatenate(clips)
    offsets = np.cumsum([0] + [len(c) for c in clips[:-1]])
    # short queries take the fine envelopes: here as coarse as the single-clip ones
    clip_set = ClipSet(frames, offsets, [len(c) for c in clips], block=8, fine_block=8)
    options = DtwOptions(cost=cost)
    prepared = prepare_query(q, known, options)
    order = np.array([2, 0, 1])
    bounds = clip_set.frame_bounds(prepared, order, options)
    costs, starts, ends = clip_set.dtw_many(prepared, order, options)
    for k, c in enumerate(order):
        lo, hi = clip_envelopes(clips[c], block=8)
        single = frame_lower_bounds(q, known, lo, hi, options)
        # float32 bound arithmetic (summation order may differ between kernels)
        assert bounds[k] == pytest.approx(single, rel=1e-6, abs=1e-12)
        one = dtw(q, known, clips[c], options)
        assert costs[k] == pytest.approx(one.cost, rel=1e-6)
        assert (starts[k], ends[k]) == (one.start, one.end)


@pytest.mark.parametrize("cost", ["canberra-paper", "canberra", "l1"])
def test_long_queries_equal_reference(cost: str) -> None:
    # 17-29 query rows run through the 4-row sweeps and 8-row cost blocks of the kernel;
    # 5 joints x 3 dims with some unknown give both even and odd counts of known dims
    rng = np.random.default_rng(31)
    for options in OPTION_SETS:
        if options.band >= 0:
            continue
        opts = DtwOptions(
            cost=cost, step=options.step, subsequence=options.subsequence, norm=options.norm
        )
        n, m = int(rng.integers(17, 30)), int(rng.integers(20, 45))
        q, known, x = _random_case(rng, cost, n, m, n_joints=5)
        got = dtw(q, known, x, opts)
        ref = dtw_reference(q, known, x, opts)
        assert got.cost == pytest.approx(ref.cost, rel=1e-5, abs=1e-6)
        assert (got.start, got.end) == (ref.start, ref.end)


@pytest.mark.parametrize("cost", ["canberra-paper", "canberra", "l1"])
@pytest.mark.parametrize("n_joints", [4, 5])
def test_fully_known_long_queries_equal_reference(cost: str, n_joints: int) -> None:
    # consecutive frames that know the same joints share one pass over the clip; 12 and 15
    # known dims give an even and an odd count per frame; one frame knows fewer joints
    rng = np.random.default_rng(61 + n_joints)
    q, _, x = _random_case(rng, cost, 21, 37, n_joints=n_joints)
    known = np.ones(q.shape[:2], dtype=bool)
    known[9, 1] = False
    for options in OPTION_SETS:
        opts = DtwOptions(
            cost=cost,
            step=options.step,
            subsequence=options.subsequence,
            norm=options.norm,
            band=options.band,
        )
        got = dtw(q, known, x, opts)
        ref = dtw_reference(q, known, x, opts)
        assert got.cost == pytest.approx(ref.cost, rel=1e-5, abs=1e-6)
        assert (got.start, got.end) == (ref.start, ref.end)


@pytest.mark.parametrize("fully_known", [False, True])
@pytest.mark.parametrize("cost", ["canberra-paper", "canberra", "l1"])
def test_unequal_weights_equal_a_reference_with_repeated_groups(
    cost: str, fully_known: bool
) -> None:
    # weighting a group twice as much as the others is the plain mean over the groups with
    # that group listed twice: the weighted kernels against the reference on the repeats;
    # fully known, consecutive frames share their unequal weights (one pass for two frames)
    rng = np.random.default_rng(71)
    q, known, x = _random_case(rng, cost, 12, 33, n_joints=3)
    if fully_known:
        known = np.ones_like(known)
    repeats = np.array([0, 0, 1, 2])
    multiplicity = np.bincount(repeats, minlength=3).astype(np.float64)
    dims_known = (known * multiplicity).sum(axis=1, keepdims=True) * q.shape[2]
    weights = np.where(known, multiplicity / np.maximum(dims_known, 1), 0.0)
    query = PreparedQuery(
        q.astype(np.float32), weights.astype(np.float32), np.arange(3, dtype=np.int64)
    )
    clip_set = ClipSet(x, np.array([0]), np.array([x.shape[0]]))
    for options in (DtwOptions(cost=cost), DtwOptions(cost=cost, subsequence=False, norm="sum")):
        costs, starts, ends = clip_set.dtw_many(query, np.array([0]), options)
        ref = dtw_reference(q[:, repeats], known[:, repeats], x[:, repeats], options)
        assert costs[0] == pytest.approx(ref.cost, rel=1e-5, abs=1e-6)
        assert (starts[0], ends[0]) == (ref.start, ref.end)


def test_serial_and_parallel_batches_agree_and_compile_apart() -> None:
    # numba names its on-disk cache after the function and keys it by signature, not by
    # flags: each parallel batch kernel must be built from its own function, or one build
    # would load the other's machine code from the cache
    for serial, parallel in (
        (_batch_dtw_serial, _batch_dtw_parallel),
        (_batch_bounds_serial, _batch_bounds_parallel),
    ):
        assert serial.py_func.__qualname__ != parallel.py_func.__qualname__
        assert parallel.targetoptions["parallel"] and "parallel" not in serial.targetoptions
    rng = np.random.default_rng(81)
    for cost in ("canberra", "geodesic"):
        clips = [_random_case(rng, cost, 6, int(m))[2] for m in (40, 17, 65, 23)]
        q, known, _ = _random_case(rng, cost, 6, 10)
        frames = np.concatenate(clips)
        offsets = np.cumsum([0] + [len(c) for c in clips[:-1]]).astype(np.int64)
        lengths = np.array([len(c) for c in clips], dtype=np.int64)
        clip_set = ClipSet(frames, offsets, lengths, block=8)
        options = DtwOptions(cost=cost)
        p = prepare_query(q, known, options)
        order = np.array([3, 0, 2, 1], dtype=np.int64)
        kind, step, norm = options.codes
        codes = np.array([kind, step, 1, norm, -1], dtype=np.int64)
        rests = np.zeros((order.size, q.shape[0]))
        args = (p.values, p.weights, p.columns, clip_set.frames_t, offsets, lengths, order)
        want = _batch_dtw_serial(*args, codes, options.tau, np.inf, rests, 0.0)
        got = _batch_dtw_parallel(*args, codes, options.tau, np.inf, rests, 0.0)
        for a, b in zip(got, want, strict=True):
            assert np.array_equal(a, b)
        assert np.all(np.isfinite(want[0]))
    # per-joint bounds (batched over clips) of the geodesic case, the last one above
    lo, hi = clip_set.lo_hi
    bounds_args = (p.values, p.weights, p.columns, lo, hi, clip_set.block_offsets, order)
    kind = DtwOptions(cost="geodesic").codes[0]
    want_bounds = _batch_bounds_serial(*bounds_args, kind, 0.35)
    got_bounds = _batch_bounds_parallel(*bounds_args, kind, 0.35)
    assert np.array_equal(got_bounds, want_bounds)
    assert np.all(want_bounds >= 0.0)


@pytest.mark.parametrize("cost", ["canberra-paper", "canberra", "l1"])
def test_short_and_long_query_bounds_agree_and_bound(cost: str) -> None:
    # key-pose queries (< ROW_BOUNDS_BELOW frames) and long ones take different bound kernels
    # and envelopes: alike for blocks alike, the short ones' finer blocks bound tighter
    rng = np.random.default_rng(41)
    clips = [_random_case(rng, cost, 2, int(m))[2] for m in (50, 23, 81, 9)]
    frames = np.concatenate(clips)
    offsets = np.cumsum([0] + [len(c) for c in clips[:-1]])
    lengths = [len(c) for c in clips]
    same = ClipSet(frames, offsets, lengths, block=8, fine_block=8)
    finer = ClipSet(frames, offsets, lengths, block=8, fine_block=2)
    options = DtwOptions(cost=cost)
    q, known, _ = _random_case(rng, cost, ROW_BOUNDS_BELOW + 4, 10)
    order = np.array([3, 1, 0, 2])
    long_bounds = same.frame_bounds(prepare_query(q, known, options), order, options)
    assert np.array_equal(
        long_bounds, finer.frame_bounds(prepare_query(q, known, options), order, options)
    )
    short = slice(0, ROW_BOUNDS_BELOW - 1)
    short_query = prepare_query(q[short], known[short], options)
    short_bounds = same.frame_bounds(short_query, order, options)
    fine_bounds = finer.frame_bounds(short_query, order, options)
    assert short_bounds == pytest.approx(long_bounds[:, short], rel=1e-6, abs=1e-9)
    assert np.all(fine_bounds >= short_bounds * (1 - 1e-6))
    assert np.sum(fine_bounds) > np.sum(short_bounds)
    for k, c in enumerate(order):
        floor = local_cost_matrix(q, known, clips[c], cost, options.tau).min(axis=1)
        assert np.all(long_bounds[k] <= floor * (1 + 1e-6) + 1e-9)
        assert np.all(fine_bounds[k] <= floor[short] * (1 + 1e-6) + 1e-9)
        assert np.any(long_bounds[k] > 0)


def _box_reference(q, known, lo, hi, cost, tau):
    """Float64 bounds by brute force: each term's minimum over many points of each block's
    interval (its ends and the query value, clipped into it, among them), summed over the
    known dimensions, the minimum over blocks."""
    grid = np.linspace(0.0, 1.0, 401)
    v = lo[..., None] + grid * (hi - lo)[..., None]  # (blocks, joints, dims, points)
    u = q[:, None, :, :, None]
    nearest = np.clip(u, lo[None, ..., None], hi[None, ..., None])
    v = np.concatenate(np.broadcast_arrays(v[None], nearest), axis=-1)
    if cost == "canberra-paper":
        den = np.abs(u) + np.abs(v)
        term = np.where(den > 0, np.abs(u - v) / np.where(den > 0, den, 1.0), 0.0)
    else:
        d = np.abs(u - v)
        d = np.minimum(d, 2 * np.pi - d)
        term = d / (np.abs(u) + np.abs(v) + tau) if cost == "canberra" else d
    per_block = np.where(known[:, None, :], term.min(axis=-1).sum(axis=-1), 0.0)
    count = known.sum(axis=1) * q.shape[2]
    return (per_block.sum(axis=-1) / np.maximum(count, 1)[:, None]).min(axis=1)


@pytest.mark.parametrize("cost", ["canberra-paper", "canberra", "l1"])
def test_short_query_bounds_are_the_box_minimum(cost: str) -> None:
    # the fine bounds take each term at its best point of a block's interval: the smaller
    # end term (robust Canberra, wrapping or not) or the nearest end (the cheap path, where
    # no difference can wrap); checked against a dense search of each interval, on clips of
    # narrow ranges (no wrap), ranges across the wrap, and query values near +-pi
    rng = np.random.default_rng(91)
    clips = [
        rng.uniform(-0.4, 0.6, size=(37, 3, 3)),
        rng.uniform(-np.pi, np.pi, size=(29, 3, 3)),
        np.concatenate(
            [rng.uniform(2.8, np.pi, size=(20, 3, 3)), rng.uniform(-np.pi, -2.9, (20, 3, 3))]
        ),
    ]
    clips = [c.astype(np.float32) for c in clips]
    frames = np.concatenate(clips)
    offsets = np.cumsum([0] + [len(c) for c in clips[:-1]])
    clip_set = ClipSet(frames, offsets, [len(c) for c in clips], block=8, fine_block=4)
    options = DtwOptions(cost=cost)
    q = rng.uniform(-0.5, 0.5, size=(6, 3, 3))
    q[1] = rng.uniform(-np.pi, np.pi, size=(3, 3))
    q[2] = rng.choice([-1.0, 1.0], size=(3, 3)) * rng.uniform(3.0, np.pi, size=(3, 3))
    q[3, 0] = 0.0
    known = rng.random((6, 3)) < 0.8
    known[:, 1] = True
    bounds = clip_set.frame_bounds(prepare_query(q, known, options), np.arange(3), options)
    for c, clip in enumerate(clips):
        lo, hi = clip_envelopes(clip, block=4)
        ref = _box_reference(q, known, lo, hi, cost, options.tau)
        assert np.all(bounds[c] <= ref * (1 + 1e-5) + 1e-9)
        assert bounds[c] == pytest.approx(ref, rel=2e-4, abs=1e-6)
        floor = local_cost_matrix(q, known, clip, cost, options.tau).min(axis=1)
        assert np.all(bounds[c] <= floor * (1 + 1e-6) + 1e-9)
    assert np.all(bounds[[0, 2]][:, [0, 2]] > 0)


def test_leading_groups_view_equals_a_set_built_from_those_groups() -> None:
    rng = np.random.default_rng(51)
    frames = rng.uniform(-np.pi, np.pi, size=(90, 6, 1)).astype(np.float32)
    offsets, lengths = np.array([0, 35]), np.array([35, 55])
    full = ClipSet(frames, offsets, lengths, block=8)
    view = full.leading_groups(4)
    alone = ClipSet(frames[:, :4], offsets, lengths, block=8)
    assert np.shares_memory(view.frames_t, full.frames_t)
    q = rng.uniform(-np.pi, np.pi, size=(7, 4, 1))
    known = rng.random((7, 4)) < 0.8
    known[:, 0] = True
    options = DtwOptions(cost="l1")
    prepared = prepare_query(q, known, options)
    clips = np.array([1, 0])
    assert np.array_equal(
        view.frame_bounds(prepared, clips, options), alone.frame_bounds(prepared, clips, options)
    )
    got, want = view.dtw_many(prepared, clips, options), alone.dtw_many(prepared, clips, options)
    for a, b in zip(got, want, strict=True):
        assert np.array_equal(a, b)
    with pytest.raises(ValueError, match="count"):
        full.leading_groups(7)


def test_fine_envelopes_cover_the_leading_groups_only() -> None:
    # a set whose fine envelopes cover its first groups: short queries on those take them
    # (as a set fine everywhere), short queries comparing a later group the coarse ones
    rng = np.random.default_rng(61)
    walk = np.cumsum(rng.normal(0.0, 0.05, size=(120, 6, 1)), axis=0)
    frames = np.clip(walk, -np.pi, np.pi).astype(np.float32)
    offsets, lengths = np.array([0, 50]), np.array([50, 70])
    part = ClipSet(frames, offsets, lengths, block=16, fine_block=4, fine_groups=4)
    everywhere = ClipSet(frames, offsets, lengths, block=16, fine_block=4)
    coarse = ClipSet(frames, offsets, lengths, block=16, fine_block=16)
    q = frames[rng.integers(0, 120, size=5)] + rng.normal(0.0, 0.3, size=(5, 6, 1))
    known = np.ones((5, 6), dtype=bool)
    options = DtwOptions()
    clips = np.array([1, 0])
    leading = prepare_query(q[:, :4], known[:, :4], options, np.arange(4))
    later = prepare_query(q[:, 2:], known[:, 2:], options, np.arange(2, 6))
    got = part.frame_bounds(leading, clips, options)
    assert np.array_equal(got, everywhere.frame_bounds(leading, clips, options))
    assert np.sum(got) > np.sum(coarse.frame_bounds(leading, clips, options))
    # the coarse envelopes through the long queries' kernel: alike up to float32 rounding
    assert part.frame_bounds(later, clips, options) == pytest.approx(
        coarse.frame_bounds(later, clips, options), rel=1e-6, abs=1e-9
    )
    view = part.leading_groups(3)
    first = prepare_query(q[:, :3], known[:, :3], options, np.arange(3))
    assert np.array_equal(
        view.frame_bounds(first, clips, options), everywhere.frame_bounds(first, clips, options)
    )
    with pytest.raises(ValueError, match="fine_groups"):
        ClipSet(frames, offsets, lengths, fine_groups=7)


def test_bounds_hold_for_tiny_values_without_softening() -> None:
    # tau = 0 and magnitudes near 1e-25: the bound terms divide by each end's own
    # denominator (a product of two would underflow to 0); the floor is the kernel's own
    # best cost of each query frame (the reference's wrap rounds such differences to 0)
    rng = np.random.default_rng(71)
    x = (rng.uniform(1.0, 2.0, size=(40, 2, 3)) * 1e-25).astype(np.float32)
    x[:8] = np.float32(np.pi)  # differences to these may wrap: the general bound term
    q = rng.uniform(3.0, 4.0, size=(4, 2, 3)) * 1e-25
    known = np.ones((4, 2), dtype=bool)
    options = DtwOptions(cost="canberra", tau=0.0)
    floor = np.array([dtw(q[i : i + 1], known[i : i + 1], x, options).cost for i in range(4)])
    for fine_block in (4, 8):
        clip_set = ClipSet(x, np.array([0]), np.array([40]), block=8, fine_block=fine_block)
        bounds = clip_set.frame_bounds(prepare_query(q, known, options), np.array([0]), options)
        assert np.all(np.isfinite(bounds))
        assert np.all(bounds[0] <= floor * (1 + 1e-5))
        assert np.all(bounds[0] > 0.1 * floor)
