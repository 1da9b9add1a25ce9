"""Retrieval speed: DTW kernel ns per cell beside dtaidistance, query latency, DB memory.

1. Kernel: ns per DTW cell at the rig's dimension (19 angles: five 3-DOF joints and four
   hinges of ``humanoid-10``, root excluded) for a 120-frame query against a 2000-frame
   clip, whole-clip and subsequence symmetric DTW, beside
   ``dtaidistance.dtw_ndim.distance_fast`` (its C kernel, squared Euclidean local cost, no
   window, no pruning) on the same arrays (float64 for it, float32 clip for ours) in the
   same run; every method is warmed up first (compilation excluded), then timed in 40
   interleaved rounds, best round per method. Target: >= 2x faster per cell.
2. Query latency of the default variant on the shared database (built here, in a temporary
   directory) and on a database scaled by augmentation (time-warped, noised copies of the
   shared clips) to about 1,000,000 frames at 30 fps: a 5-keyframe query (target <= 50 ms)
   and a 4-second continuous query (target <= 500 ms), median over 8 queries of each
   query's best of 3; beside the same search without bounds and abandoning (every
   candidate compared in full), measured in the same run.
3. Memory: resident set size added by loading the large database and preparing the
   default variant's search arrays (transposed features, coarse envelopes for long queries
   and fine ones for key poses), split into private memory and page cache.

Run: ``python benchmarks/run.py retrieval``; the kernel figures alone (seconds, no database):
``python benchmarks/bench_retrieval.py kernel``.
"""

from __future__ import annotations

import gc
import statistics
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from puppetcap.evaluation.retrieval import synthesise_input
from puppetcap.motiondb.build import build_database
from puppetcap.motiondb.storage import MotionDb, NewMotion, write_db
from puppetcap.paths import resolve_data_dir
from puppetcap.retrieval.dtw import ENVELOPE_BLOCK, FINE_BLOCK, DtwOptions, prepare_query
from puppetcap.retrieval.dtw.recurrence import _dtw_kernel as dtw_kernel
from puppetcap.retrieval.search import (
    DEFAULT_VARIANT,
    VARIANTS,
    Query,
    SearchEngine,
    SearchStats,
)

RIG_DIMS = 19
TARGET_FRAMES = 1_000_000
#: Interleaved timing rounds of the kernel comparison (each about 1 ms per method).
KERNEL_ROUNDS = 40


def _rss_mb(field: str = "VmRSS") -> float:
    """A resident-memory field of /proc/self/status (``VmRSS``, ``RssAnon``, ``RssFile``), MB."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def _best_of(fn: Callable[[], object], repeats: int = 5) -> float:
    fn()
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return float(best)


def bench_kernel() -> None:
    from dtaidistance import dtw_ndim

    rng = np.random.default_rng(0)
    n, m = 120, 2000
    q = rng.uniform(-np.pi, np.pi, size=(n, RIG_DIMS, 1))
    x = rng.uniform(-np.pi, np.pi, size=(m, RIG_DIMS, 1)).astype(np.float32)
    xt = np.ascontiguousarray(np.transpose(x, (1, 2, 0)))
    known = np.ones((n, RIG_DIMS), dtype=bool)
    a = np.ascontiguousarray(q[:, :, 0])
    b = np.ascontiguousarray(x[:, :, 0], dtype=np.float64)
    runs: dict[str, Callable[[], object]] = {"dtaidistance": lambda: dtw_ndim.distance_fast(a, b)}
    settings = [
        (cost, subsequence, 0.0)
        for cost in ("canberra", "canberra-paper", "l1")
        for subsequence in (False, True)
    ]
    # the default's continuous search: a step penalty on the non-diagonal steps
    settings.append(("canberra", True, 0.1))
    for cost, subsequence, penalty in settings:
        options = DtwOptions(cost=cost, subsequence=subsequence, norm="none", step_penalty=penalty)
        p = prepare_query(q, known, options)
        kind, step, norm = options.codes
        label = f"{cost}, {'subsequence' if subsequence else 'whole clip'}"
        label += f", penalty {penalty:g}" if penalty else ""
        runs[label] = lambda p=p, k=kind, s=step, nm=norm, sub=subsequence, o=options: dtw_kernel(
            p.values,
            p.weights,
            p.columns,
            xt,
            0,
            m,
            k,
            s,
            sub,
            nm,
            -1,
            o.tau,
            np.inf,
            np.zeros(n),
            o.step_penalty,
        )
    # interleaved rounds, best per method: the machine is shared, load comes and goes
    best = {name: np.inf for name in runs}
    for fn in runs.values():
        fn()
    for _ in range(KERNEL_ROUNDS):
        for name, fn in runs.items():
            start = time.perf_counter()
            fn()
            best[name] = min(best[name], time.perf_counter() - start)
    cells = n * m
    t_dtai = best.pop("dtaidistance")
    print(f"kernel, {n} x {m} cells, {RIG_DIMS} dims (best of {KERNEL_ROUNDS} interleaved rounds):")
    print(f"  dtaidistance dtw_ndim.distance_fast (C): {t_dtai / cells * 1e9:7.2f} ns/cell")
    for label, t in best.items():
        print(
            f"  puppetcap {label:30s}: {t / cells * 1e9:7.2f} ns/cell, "
            f"{t_dtai / t:5.2f}x dtaidistance (target >= 2x)"
        )


def _queries(db: MotionDb, engine: SearchEngine, count: int) -> dict[str, list[Query]]:
    rng = np.random.default_rng(1)
    records = [r for r in db.records if r.n_frames >= 150]
    picks = [records[int(k)] for k in rng.choice(len(records), size=count, replace=False)]
    out: dict[str, list[Query]] = {"keyframe": [], "continuous": []}
    for r in picks:
        clip = np.asarray(db.angles(r.id), dtype=np.float64)
        for mode in out:
            angles = synthesise_input(clip, db.fps, engine.rig, mode, rng)
            out[mode].append(Query(angles, np.ones(angles.shape[:2], dtype=bool), mode))
    return out


def _brute_force(engine: SearchEngine, query: Query) -> None:
    variant = VARIANTS[DEFAULT_VARIANT]
    options = variant.dtw_options(query.mode)
    kind = variant.feature_kind(query.mode)
    chosen = engine.joint_selection(query, variant)
    prepared = engine.prepared_query(
        query, chosen, kind, options, variant.root_tilt, variant.part_weights
    )
    engine.clip_set(kind).dtw_many(prepared, np.arange(len(engine.ids)), options)


def bench_latency(db: MotionDb, label: str, brute_force: bool = True) -> None:
    engine = SearchEngine(db)
    variant = VARIANTS[DEFAULT_VARIANT]
    start = time.perf_counter()
    for mode in ("keyframe", "continuous"):
        engine.clip_set(variant.feature_kind(mode))
    prepare = time.perf_counter() - start
    queries = _queries(db, engine, 8)
    print(
        f"{label}: {len(db.records)} motions, {db.total_frames} frames "
        f"({db.total_frames / db.fps / 3600:.1f} h at {db.fps:g} fps); prepared in {prepare:.2f} s"
    )
    targets = {"keyframe": 0.050, "continuous": 0.500}
    for mode, qs in queries.items():
        engine.search(qs[0], variant, 5)
        times = []
        compared = []
        for q in qs:
            stats = SearchStats()
            engine.search(q, variant, 5, stats=stats)
            # best of 3 per query: the machine is shared, load comes and goes
            times.append(_best_of(lambda q=q: engine.search(q, variant, 5), repeats=3))
            compared.append(stats.completed / max(stats.candidates, 1))
        median = statistics.median(times)
        line = (
            f"  {mode:10s} query ({qs[0].angles.shape[0]:3d} frames), variant "
            f"{DEFAULT_VARIANT}: median {median * 1e3:8.1f} ms, max {max(times) * 1e3:8.1f} ms "
            f"(target <= {targets[mode] * 1e3:.0f} ms); "
            f"{statistics.mean(compared):.0%} of candidates compared in full"
        )
        if brute_force:
            t_full = statistics.median(
                [_best_of(lambda q=q: _brute_force(engine, q), repeats=1) for q in qs[:3]]
            )
            line += f"; without pruning {t_full * 1e3:8.1f} ms ({t_full / median:5.1f}x)"
        print(line)


def _augmented(db: MotionDb, rng: np.random.Generator) -> Iterator[NewMotion]:
    produced = 0
    copy = 0
    while produced < TARGET_FRAMES:
        for r in db.records:
            if produced >= TARGET_FRAMES:
                return
            clip = np.asarray(db.angles(r.id), dtype=np.float64)
            speed = rng.uniform(0.8, 1.25)
            source = np.arange(0.0, clip.shape[0] - 1, speed)
            lo = np.floor(source).astype(np.int64)
            w = (source - lo)[:, None, None]
            hi = np.minimum(lo + 1, clip.shape[0] - 1)
            diff = (clip[hi] - clip[lo] + np.pi) % (2 * np.pi) - np.pi
            warped = clip[lo] + w * diff + np.radians(rng.normal(0.0, 2.0, size=(len(lo), 10, 3)))
            produced += warped.shape[0]
            copy += 1
            yield NewMotion(r.source, f"{r.trial}#{copy}", r.description, r.label, db.fps, warped)


def main() -> None:
    bench_kernel()
    data = resolve_data_dir()
    with tempfile.TemporaryDirectory(prefix="bench-retrieval-") as tmp:
        shared = Path(tmp) / "shared.db"
        start = time.perf_counter()
        build_database([data / "cmu" / "bvh", data / "cmu" / "asfamc", data / "bandai"], shared)
        print(f"built the shared database in {time.perf_counter() - start:.1f} s")
        small = MotionDb(shared)
        bench_latency(small, "shared database")
        big_path = Path(tmp) / "augmented.db"
        start = time.perf_counter()
        write_db(
            big_path,
            _augmented(small, np.random.default_rng(2)),
            rig=small.rig,
            joint_names=small.joint_names,
            euler_order=small.euler_order,
            fps=small.fps,
        )
        print(f"built the augmented database in {time.perf_counter() - start:.1f} s")
        gc.collect()
        before = {f: _rss_mb(f) for f in ("VmRSS", "RssAnon", "RssFile")}
        big = MotionDb(big_path)
        loaded = _rss_mb()
        engine = SearchEngine(big)
        variant = VARIANTS[DEFAULT_VARIANT]
        kinds = sorted({variant.feature_kind(mode) for mode in ("keyframe", "continuous")})
        for kind in kinds:
            engine.clip_set(kind)
        gc.collect()
        grown = {f: _rss_mb(f) - before[f] for f in before}
        print(
            f"memory: frames file {big.frames.nbytes / 1e6:.0f} MB (memory-mapped); "
            f"RSS +{loaded - before['VmRSS']:.0f} MB after loading, "
            f"+{grown['VmRSS']:.0f} MB with search arrays for {', '.join(kinds)} "
            f"(+{grown['RssAnon']:.0f} MB private: transposed float32 features, float32 "
            f"envelopes of {ENVELOPE_BLOCK} and {FINE_BLOCK} frames; +{grown['RssFile']:.0f} MB "
            f"page cache of the mapped frames file)"
        )
        del engine
        bench_latency(big, "augmented database", brute_force=True)


if __name__ == "__main__":
    if sys.argv[1:] == ["kernel"]:
        bench_kernel()
    else:
        main()
