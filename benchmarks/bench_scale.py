"""Search at scale: one process against a Dask cluster of 1 and 2 workers, on real clips.

Databases (all from the shared data's real clips, never random numbers):

- ``real``: CMU, Bandai Namco dataset-1 and dataset-2 as they are (about 880 clips);
- ``cmu``: grown to CMU's full size, 1,000,000 frames at 30 fps (``puppetcap db grow``:
  mirrored, re-timed and time-warped copies; :mod:`puppetcap.motiondb.grow`);
- ``10m``: grown to 10,000,000 frames.

Each is built by the command line in a child process (``db build`` / ``db grow``, then
``db shard``), timed, its peak resident memory sampled. Shards: 2 for ``real`` and ``cmu``,
one per million frames beyond.

Queries: synthetic puppet input (``synthesise_input``) from real clips, key poses (5) and
4 s continuous; the default variant, top 5. Configurations, measured one after another:

- ``one process``: :class:`SearchEngine` over the whole database (for ``10m``, whose
  features do not fit one process comfortably on this 24 GB machine, the sharded database
  searched shard by shard in this process: ``ShardedSearch`` without a cluster);
- ``1 worker`` and ``2 workers``: a ``LocalCluster`` of worker processes (one thread each;
  the kernels use the cores themselves), shards opened and features computed beforehand
  (``ShardedSearch.warm``).

For each: median and p95 latency over the queries, bytes moved per query (pickled task
payloads, both ways), the client's merge cost (index over all shards, threshold, merge),
the per-shard search time, the resident memory of the searching processes. Every ranked
list is checked against the one-process list.

The model (printed with its assumptions) extrapolates to 8, 32 and 128 workers from the
measured per-shard time, the measured Dask round trip and merge cost (``merge_top`` timed
on 8, 32 and 128 lists here).

Run: ``python benchmarks/run.py scale`` (``make bench``: ``real`` and ``cmu``, a few
minutes), ``PUPPETCAP_SCALE_SIZES=real,cmu,10m make bench`` or ``python
benchmarks/bench_scale.py --sizes real,cmu,10m [--queries 8] [--queries-10m 5] [--keep
DIR]`` for 10M frames too (about 10 minutes on a quiet 2-core machine, an hour at load 20:
growing 1.2 GB of frames and computing every configuration's features dominate). With
``--keep DIR`` the databases stay for the next run, which then skips building them.
"""

from __future__ import annotations

import argparse
import gc
import math
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import psutil

from puppetcap.evaluation.retrieval import synthesise_input
from puppetcap.motiondb.shards import ShardedDb
from puppetcap.motiondb.storage import MotionDb
from puppetcap.paths import resolve_data_dir
from puppetcap.retrieval import distributed
from puppetcap.retrieval.distributed import QueryReport, ShardedSearch
from puppetcap.retrieval.search import (
    DEFAULT_VARIANT,
    VARIANTS,
    Match,
    Query,
    SearchEngine,
    merge_top,
)

SIZES = {"real": 0, "cmu": 1_000_000, "10m": 10_000_000}
MODES = ("keyframe", "continuous")
VARIANT = VARIANTS[DEFAULT_VARIANT]
TOP = 5
#: Seconds a cluster may take to open its shards and compute their features (10M frames
#: on a loaded machine take many minutes).
WARM_TIMEOUT = 4 * 3600.0


def _run_measured(args: list[str]) -> tuple[float, float]:
    """Run a command; its wall time (s) and the peak resident memory of it and its children (MB)."""
    start = time.perf_counter()
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    peak = 0.0
    watched = psutil.Process(proc.pid)
    while proc.poll() is None:
        try:
            rss = watched.memory_info().rss + sum(
                c.memory_info().rss for c in watched.children(recursive=True)
            )
            peak = max(peak, rss / 1e6)
        except psutil.Error:
            pass
        time.sleep(0.2)
    if proc.returncode != 0:
        err = proc.stderr.read().decode() if proc.stderr else ""
        raise RuntimeError(f"{' '.join(args)} failed: {err.strip()[-500:]}")
    return time.perf_counter() - start, peak


def _puppetcap(*args: str) -> list[str]:
    return [sys.executable, "-m", "puppetcap", *args]


def build(size: str, root: Path, real: Path | None) -> tuple[Path | None, Path, str]:
    """The size's whole (None for ``10m``) and sharded databases; a line on their cost.

    ``real`` and ``cmu`` are built whole (the one-process baseline searches them whole) and
    then split by ``db shard``; ``cmu`` is also grown straight into its shards once (``db
    grow --shards``, one pass) for the ratio of the two ways. ``10m`` is grown straight into
    one shard per million frames: the whole database is never written.
    """
    data = resolve_data_dir()
    whole, sharded = root / f"{size}.db", root / f"{size}.shards"
    if size == "10m" and sharded.exists():
        return None, sharded, f"{size}: {ShardedDb(sharded).total_frames:,} frames, kept"
    if whole.exists() and sharded.exists():  # --keep of an earlier run
        db = MotionDb(whole)
        return whole, sharded, f"{size}: {db.total_frames:,} frames, kept from an earlier run"
    if size != "real" and real is None:
        raise RuntimeError("grown sizes need the real database first")
    n_shards = max(2, math.ceil(SIZES[size] / 1_000_000))
    if size == "10m":
        seconds, peak = _run_measured(
            _puppetcap(
                "db",
                "grow",
                str(real),
                "--frames",
                str(SIZES[size]),
                "-o",
                str(sharded),
                "--shards",
                str(n_shards),
            )
        )
        db_sharded = ShardedDb(sharded)
        frames = db_sharded.total_frames
        return (
            None,
            sharded,
            f"{size}: {sum(s.motions for s in db_sharded.shards)} motions, {frames:,} frames "
            f"({frames / db_sharded.manifest.fps / 3600:.1f} h), frames files "
            f"{frames * 120 / 1e6:.0f} MB; db grow --shards {n_shards} (one pass, straight "
            f"into the shards): {seconds:.1f} s, peak {peak:.0f} MB resident",
        )
    if size == "real":
        sources = [
            data / "cmu" / "bvh",
            data / "cmu" / "asfamc",
            data / "bandai" / "dataset-1" / "data",
            data / "bandai" / "dataset-2" / "data",
        ]
        seconds, peak = _run_measured(
            _puppetcap("db", "build", *map(str, sources), "-o", str(whole))
        )
        what = "db build of the shared data's files"
    else:
        seconds, peak = _run_measured(
            _puppetcap("db", "grow", str(real), "--frames", str(SIZES[size]), "-o", str(whole))
        )
        what = "db grow from the real database's clips"
    shard_s, shard_peak = _run_measured(
        _puppetcap("db", "shard", str(whole), "-n", str(n_shards), "-o", str(sharded))
    )
    db = MotionDb(whole)
    line = (
        f"{size}: {len(db.records)} motions, {db.total_frames:,} frames "
        f"({db.total_frames / db.fps / 3600:.1f} h), frames file {db.frames.nbytes / 1e6:.0f} MB; "
        f"{what}: {seconds:.1f} s, peak {peak:.0f} MB resident; db shard -n {n_shards}: "
        f"{shard_s:.1f} s, peak {shard_peak:.0f} MB"
    )
    if size != "real":
        streamed = root / f"{size}.streamed"
        shutil.rmtree(streamed, ignore_errors=True)
        one_s, one_peak = _run_measured(
            _puppetcap(
                "db",
                "grow",
                str(real),
                "--frames",
                str(SIZES[size]),
                "-o",
                str(streamed),
                "--shards",
                str(n_shards),
            )
        )
        shutil.rmtree(streamed, ignore_errors=True)
        line += (
            f"; db grow --shards {n_shards} (one pass): {one_s:.1f} s, peak {one_peak:.0f} MB "
            f"({one_s / (seconds + shard_s):.2f}x of grow + shard)"
        )
    return whole, sharded, line


def queries(db: MotionDb, count: int) -> dict[str, list[Query]]:
    """Synthetic puppet input from real clips (seeded)."""
    rng = np.random.default_rng(11)
    rig = SearchEngine(db).rig
    records = [r for r in db.records if r.n_frames >= 150 and "~g" not in r.trial]
    picks = [records[int(k)] for k in rng.choice(len(records), size=count, replace=False)]
    out: dict[str, list[Query]] = {m: [] for m in MODES}
    for r in picks:
        clip = np.asarray(db.angles(r.id), dtype=np.float64)
        for mode in MODES:
            angles = synthesise_input(clip, db.fps, rig, mode, rng)
            out[mode].append(Query(angles, np.ones(angles.shape[:2], dtype=bool), mode))
    return out


def _p95(values: list[float]) -> float:
    return float(np.percentile(values, 95))


class Measured:
    """Per-mode figures of one configuration."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.latency: dict[str, list[float]] = {m: [] for m in MODES}
        self.bytes: dict[str, list[int]] = {m: [] for m in MODES}
        self.merge: dict[str, list[float]] = {m: [] for m in MODES}
        self.shard: dict[str, list[float]] = {m: [] for m in MODES}
        self.rounds: dict[str, list[int]] = {m: [] for m in MODES}
        self.memory_mb = 0.0
        self.prepare_s = 0.0
        #: The client's index over all shards, seconds: the same work in every sharded
        #: configuration, so it tells how loaded the machine was while each was measured.
        self.index: dict[str, list[float]] = {m: [] for m in MODES}
        #: Load average (1 min) when the configuration's queries began and ended.
        self.load = (0.0, 0.0)

    def line(self, mode: str) -> str:
        lat = self.latency[mode]
        text = (
            f"    {self.name:12s} {mode:10s}: median {statistics.median(lat) * 1e3:8.1f} ms, "
            f"p95 {_p95(lat) * 1e3:8.1f} ms"
        )
        if self.bytes[mode]:
            text += (
                f"; {statistics.mean(self.bytes[mode]) / 1e3:7.1f} kB moved/query, merge "
                f"{statistics.median(self.merge[mode]) * 1e3:5.2f} ms, per shard "
                f"{statistics.median(self.shard[mode]) * 1e3:7.1f} ms, rounds "
                f"{statistics.mean(self.rounds[mode]):.1f}"
            )
        elif self.merge[mode]:
            text += (
                f"; merge {statistics.median(self.merge[mode]) * 1e3:5.2f} ms, per shard "
                f"{statistics.median(self.shard[mode]) * 1e3:7.1f} ms"
            )
        return text


def _self_mb() -> float:
    return psutil.Process().memory_info().rss / 1e6


def one_process(
    whole: Path | None, sharded: Path, qs: dict[str, list[Query]], size: str
) -> tuple[Measured, dict[str, list[list[Match]]]]:
    """The single-process baseline (whole database, or its shards here for 10m)."""
    gc.collect()
    before = _self_mb()
    start = time.perf_counter()
    ranked: dict[str, list[list[Match]]] = {m: [] for m in MODES}
    if whole is None:
        m = Measured("one process")
        search = ShardedSearch(sharded)
        search.warm()
        m.prepare_s = time.perf_counter() - start
        m.memory_mb = _self_mb() - before
        for mode in MODES:
            search.search(qs[mode][0], VARIANT, TOP)
            for q in qs[mode]:
                report = QueryReport()
                ranked[mode].append(search.search(q, VARIANT, TOP, report=report))
                m.latency[mode].append(report.seconds)
                m.merge[mode].append(report.index_seconds + report.merge_seconds)
                m.index[mode].append(report.index_seconds)
                m.shard[mode].append(statistics.mean(report.shard_seconds.values()))
        m.name = "one process*"
        distributed._ENGINES.clear()
        distributed._PENDING.clear()
        del search
    else:
        m = Measured("one process")
        engine = SearchEngine(MotionDb(whole))
        for mode in MODES:
            engine.clip_set(VARIANT.feature_kind(mode))
        m.prepare_s = time.perf_counter() - start
        m.memory_mb = _self_mb() - before
        for mode in MODES:
            engine.search(qs[mode][0], VARIANT, TOP)
            for q in qs[mode]:
                t = time.perf_counter()
                ranked[mode].append(engine.search(q, VARIANT, TOP))
                m.latency[mode].append(time.perf_counter() - t)
        del engine
    gc.collect()
    return m, ranked


def on_cluster(
    sharded: Path,
    n_workers: int,
    qs: dict[str, list[Query]],
    expected: dict[str, list[list[Match]]],
) -> tuple[Measured, float]:
    """A LocalCluster of ``n_workers``; its figures and the Dask round trip (s, median)."""
    from distributed import Client, LocalCluster

    m = Measured(f"{n_workers} worker{'s' if n_workers > 1 else ''}")
    cluster = LocalCluster(
        n_workers=n_workers,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        memory_limit=0,
    )
    overheads = []
    try:
        with Client(cluster, set_as_default=False) as client:
            search = ShardedSearch(sharded, client, timeout=WARM_TIMEOUT)
            start = time.perf_counter()
            search.warm()
            m.prepare_s = time.perf_counter() - start
            rss = client.run(lambda: psutil.Process().memory_info().rss)
            m.memory_mb = sum(rss.values()) / 1e6
            n_shards = len(search.sharded.shards)
            for mode in MODES:
                search.search(qs[mode][0], VARIANT, TOP)
                for q, want in zip(qs[mode], expected[mode], strict=True):
                    report = QueryReport()
                    got = search.search(q, VARIANT, TOP, report=report)
                    if got != want:
                        raise RuntimeError(f"{m.name}: ranking differs from one process ({mode})")
                    m.latency[mode].append(report.seconds)
                    m.bytes[mode].append(report.bytes_sent + report.bytes_received)
                    m.merge[mode].append(report.index_seconds + report.merge_seconds)
                    m.index[mode].append(report.index_seconds)
                    m.shard[mode].append(sum(report.shard_seconds.values()) / n_shards)
                    m.rounds[mode].append(report.rounds)
            # the bare Dask round trip: a no-op task to each worker, gathered
            workers = sorted(client.scheduler_info()["workers"])
            for _ in range(20):
                start = time.perf_counter()
                futures = [
                    client.submit(_noop, k, workers=[w], pure=False) for k, w in enumerate(workers)
                ]
                client.gather(futures)
                overheads.append(time.perf_counter() - start)
    finally:
        cluster.close()
    return m, statistics.median(overheads)


def _noop(value: int) -> int:
    return value


def merge_cost(n_lists: int, repeats: int = 200) -> float:
    """Seconds ``merge_top`` takes over ``n_lists`` lists of ``TOP`` matches (measured)."""
    rng = np.random.default_rng(n_lists)
    lists = [
        sorted(
            (
                Match(int(i), float(s), 0, 10, f"t{i}")
                for i, s in zip(rng.integers(0, 10**6, TOP), rng.random(TOP), strict=True)
            ),
            key=lambda m: m.score,
        )
        for _ in range(n_lists)
    ]
    start = time.perf_counter()
    for _ in range(repeats):
        merge_top(lists, TOP)
    return (time.perf_counter() - start) / repeats


def model(size: str, frames: int, n_shards: int, two: Measured, rt: float) -> None:
    """Latency for 8, 32 and 128 workers from the measured per-shard time and merge cost."""
    print(
        f"  model for {size} ({frames:,} frames), from the measured per-shard times and client "
        f"time of the {two.name} run, its bare Dask round trip ({rt * 1e3:.1f} ms, no-op tasks) "
        "and merge_top timed on W lists:"
    )
    print(
        "    assumes: one shard per worker, frames split evenly; a query's total shard work "
        "stays what it was measured (the shared threshold keeps pruning as on one machine, "
        "so work is divided, not repeated); as many rounds as measured; a worker per core "
        "(no sharing); the client's index over all motions stays as measured (it grows "
        "with motions, not "
        "workers); the network moves the measured bytes per shard in well under a round trip."
    )
    print(
        f"    2 workers measured: client {statistics.median(two.merge['continuous']) * 1e3:.1f} ms"
    )
    print(
        f"    {'workers':>7s} {'frames/worker':>14s} "
        + " ".join(f"{mode + ' ms':>16s}" for mode in MODES)
        + f" {'merge ms':>9s} {'kB/query':>9s}"
    )
    for workers in (8, 32, 128):
        merge = merge_cost(workers)
        cells = []
        for mode in MODES:
            total_work = statistics.median(two.shard[mode]) * n_shards
            client = statistics.median(two.merge[mode])
            rounds = statistics.mean(two.rounds[mode])
            latency = client + merge + rounds * rt + total_work / workers
            cells.append(f"{latency * 1e3:16.1f}")
        per_shard_bytes = statistics.mean(two.bytes["continuous"]) / n_shards
        print(
            f"    {workers:7d} {frames // workers:14,d} "
            + " ".join(cells)
            + f" {merge * 1e3:9.3f} {per_shard_bytes * workers / 1e3:9.1f}"
        )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sizes", default=os.environ.get("PUPPETCAP_SCALE_SIZES", "real,cmu"))
    parser.add_argument(
        "--queries", type=int, default=int(os.environ.get("PUPPETCAP_SCALE_QUERIES", "8"))
    )
    parser.add_argument(
        "--queries-10m",
        type=int,
        default=int(os.environ.get("PUPPETCAP_SCALE_QUERIES_10M", "5")),
        help="queries per mode at 10m (each takes seconds there)",
    )
    parser.add_argument("--keep", type=Path, default=None, help="keep the databases here")
    parser.add_argument(
        "--workers", default="1,2", help="cluster sizes to measure beside one process"
    )
    args = parser.parse_args([] if argv is None else argv)
    sizes = [s.strip() for s in args.sizes.split(",") if s.strip()]
    unknown = [s for s in sizes if s not in SIZES]
    if unknown:
        raise SystemExit(f"--sizes: one of {', '.join(SIZES)} expected, got {unknown}")
    root = args.keep if args.keep is not None else Path(tempfile.mkdtemp(prefix="bench-scale-"))
    root.mkdir(parents=True, exist_ok=True)
    grown_missing = [s for s in sizes if s != "real" and not (root / f"{s}.shards").exists()]
    if grown_missing and "real" not in sizes:
        sizes.insert(0, "real")
    worker_counts = [int(w) for w in args.workers.split(",") if w.strip()]
    memory = psutil.virtual_memory().total / 2**30
    print(f"machine: {psutil.cpu_count()} cores, {memory:.0f} GiB; load {os.getloadavg()[0]:.1f}")
    real_whole: Path | None = root / "real.db" if (root / "real.db").exists() else None
    try:
        for size in sizes:
            whole, sharded, line = build(size, root, real_whole)
            print(line, flush=True)
            if size == "real":
                real_whole = whole
            db = MotionDb(whole) if whole is not None else ShardedDb(sharded).catalog()
            qs = queries(db, args.queries_10m if size == "10m" else args.queries)
            frames = db.total_frames if whole is not None else ShardedDb(sharded).total_frames
            del db
            load0 = os.getloadavg()[0]
            one, expected = one_process(whole, sharded, qs, size)
            one.load = (load0, os.getloadavg()[0])
            cfg = [one]
            for mode in MODES:  # each configuration is printed as soon as it is measured
                print(one.line(mode), flush=True)
            rt = 0.0
            for n_workers in worker_counts:
                load0 = os.getloadavg()[0]
                measured, rt = on_cluster(sharded, n_workers, qs, expected)
                measured.load = (load0, os.getloadavg()[0])
                cfg.append(measured)
                for mode in MODES:
                    print(measured.line(mode), flush=True)
            w2 = cfg[-1]
            n_shards = len(ShardedDb(sharded).shards)
            print(
                f"  {n_shards} shards; prepared (open, features) in "
                + ", ".join(f"{c.name} {c.prepare_s:.1f} s" for c in cfg)
                + "; resident memory of the searching processes: "
                + ", ".join(f"{c.name} {c.memory_mb:.0f} MB" for c in cfg)
                + f" ({one.memory_mb * 1e6 / frames:.0f} bytes per frame in one process)"
            )
            print(
                "  load average (1 min) at the start and end of each configuration: "
                + ", ".join(f"{c.name} {c.load[0]:.1f}-{c.load[1]:.1f}" for c in cfg)
            )
            probes = [c for c in cfg if c.index["continuous"]]
            if len(probes) > 1:
                print(
                    "  load probe, the client's index over all shards (the same work in each "
                    "configuration; medians, keyframe / continuous): "
                    + ", ".join(
                        f"{c.name} "
                        + " / ".join(f"{statistics.median(c.index[m]) * 1e3:.1f}" for m in MODES)
                        + " ms"
                        for c in probes
                    )
                )
            print("  by mode:")
            for mode in MODES:
                for c in cfg:
                    print(c.line(mode))
            ratios = [
                statistics.median(w2.latency[mode]) / statistics.median(one.latency[mode])
                for mode in MODES
            ]
            print(
                f"    ratios: {w2.name} / one process median "
                + ", ".join(f"{mode} {r:.2f}x" for mode, r in zip(MODES, ratios, strict=True))
                + "; every ranked list identical to one process"
            )
            if size == "10m":
                print(
                    "    * one process for 10m: the shards searched one after another in this "
                    "process (ShardedSearch without a cluster; the whole database's features "
                    "would need about 20 GB while they are computed)"
                )
            model(size, frames, n_shards, w2, rt)
            if size != "real" and args.keep is None:
                if whole is not None:
                    shutil.rmtree(whole, ignore_errors=True)
                shutil.rmtree(sharded, ignore_errors=True)
            sys.stdout.flush()
    finally:
        if args.keep is None:
            shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main(sys.argv[1:])
