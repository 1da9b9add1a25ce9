"""Search a sharded database, in this process or over a Dask cluster, as on one machine.

A sharded database (:mod:`puppetcap.motiondb.shards`) is searched shard by shard, each
shard by the same :class:`~puppetcap.retrieval.search.SearchEngine` and compiled, GIL-free
kernels as a single database. A query (:meth:`ShardedSearch.search`) goes:

1. **Index, on the client.** The affected-joints index runs over the records and joint
   ranges of every shard (:class:`~puppetcap.motiondb.shards.ShardCatalog`, no frames), so
   its candidate floor (``Variant.min_candidates``) and its fall-back to every motion are
   those of the whole database. Each shard gets its candidates as packed bits over its
   records (excluded motions cleared).
2. **Round 1, per shard.** A task opens the shard once per worker process (memory-mapped,
   checked against the manifest's checksums; its features computed on first use and kept),
   begins the bounded search over its candidates and stops as soon as it holds ``top``
   matches (or has visited every candidate): its most promising candidates, by lower bound.
3. **The shared threshold.** The client merges the round-1 lists: the k-th best score over
   all shards bounds the final k-th best from above.
4. **Round 2, per shard not done.** The search resumes (its state kept in the worker; a
   task rescheduled elsewhere begins afresh) with that threshold, so a shard prunes against
   the best score found anywhere, as one search over the whole database would. The
   threshold is widened by a relative ``1e-9`` so float ties are never lost.
5. **Merge, on the client** (:func:`~puppetcap.retrieval.search.merge_top`, by (score,
   motion id), one match per trial): exactly the single-machine ranking. A shard's top-k
   holds every match of the global top-k that lives in it, and round 2 drops only matches
   that score above ``top`` others.

Without a client the same tasks run here, one after another (``ShardedSearch(path)``).

Faults: Dask reschedules a task whose worker is lost (``allow_other_workers``: a shard is
placed on its worker for its memory-mapped pages and features, but may run anywhere); if
no worker completes it (Dask's ``KilledWorker``) or a shard is missing or corrupt, the
query fails with a :class:`ShardedSearchError` naming the shard. Every query waits at most
``timeout`` seconds, then cancels its tasks and names the shards that had not answered.
Workers must see the sharded database at the same path (a shared or copied directory).

Conventions: those of :mod:`puppetcap.retrieval.search` (scores are normalised DTW costs,
lower is better; matched segments are inclusive frame ranges of the motion's clip).
"""

from __future__ import annotations

import pickle
import threading
import time
import uuid
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from puppetcap.motiondb.errors import ShardError
from puppetcap.motiondb.shards import ShardedDb, ShardInfo, open_shard
from puppetcap.retrieval.errors import RetrievalError, ShardedSearchError
from puppetcap.retrieval.search import (
    BoundedSearch,
    Match,
    Query,
    SearchEngine,
    SearchStats,
    Variant,
    merge_top,
)

if TYPE_CHECKING:
    from distributed import Client

#: Seconds a query waits for its shards before it fails (``search --timeout``).
DEFAULT_TIMEOUT = 60.0
#: Relative widening of the shared round-2 threshold (float ties are kept).
THRESHOLD_SLACK = 1e-9
#: Searches in progress kept per worker process between the two rounds.
MAX_PENDING = 256


@dataclass(frozen=True)
class ShardRequest:
    """What a shard task needs: the shard, the query and its candidates.

    Attributes
    ----------
    root : str
        The sharded database directory (the same path on every worker).
    shard : ShardInfo
        The manifest's entry (its checksums are verified when the shard is opened).
    query : Query
    variant : Variant
    top : int
    joints : str
    candidates : ndarray, shape (ceil(n_records / 8),), uint8
        Packed bits over the shard's records in id order: 1 for a candidate.
    token : str
        The query's identity, shared by its two rounds.
    direct_below : int
        The whole database's rule (:data:`~puppetcap.retrieval.search.DIRECT_BELOW`):
        compare every candidate in full only when the query has that few over all shards.
    """

    root: str
    shard: ShardInfo
    query: Query
    variant: Variant
    top: int
    joints: str
    candidates: np.ndarray
    token: str
    direct_below: int


@dataclass(frozen=True)
class ShardReply:
    """A shard task's answer.

    Attributes
    ----------
    shard : str
    matches : list of Match
        The shard's best matches so far, best first.
    done : bool
        Every candidate visited: the shard needs no second round.
    stats : SearchStats
        Counts of this round.
    seconds : float
        Search time in the task (opening the shard excluded).
    open_seconds : float
        Time to open the shard and compute its features (0 when it was already open).
    worker : str
        Where it ran (``"local"`` in this process).
    """

    shard: str
    matches: list[Match]
    done: bool
    stats: SearchStats
    seconds: float
    open_seconds: float
    worker: str


@dataclass
class QueryReport:
    """What one sharded query cost, for benchmarks and ``search --json``.

    Attributes
    ----------
    seconds : float
        Wall time of the whole query on the client.
    index_seconds : float
        The client's index over all shards.
    merge_seconds : float
        The client's work between and after the rounds (threshold, merge).
    rounds : int
        1 when every shard finished in round 1.
    bytes_sent, bytes_received : int
        Pickled size of the requests sent and the replies received (the task payloads).
    shard_seconds : dict of str to float
        Per shard, its search time over both rounds (on its worker).
    workers : dict of str to str
        Per shard, the worker that answered its last round.
    candidates : int
    completed : int
        Candidates compared in full over all shards.
    """

    seconds: float = 0.0
    index_seconds: float = 0.0
    merge_seconds: float = 0.0
    rounds: int = 0
    bytes_sent: int = 0
    bytes_received: int = 0
    shard_seconds: dict[str, float] = field(default_factory=dict)
    workers: dict[str, str] = field(default_factory=dict)
    candidates: int = 0
    completed: int = 0


# --- the worker side: shards opened once per process, searches kept between rounds -------

_LOCK = threading.Lock()
_ENGINES: dict[tuple[str, str, str], SearchEngine] = {}
_PENDING: OrderedDict[tuple[str, str], BoundedSearch] = OrderedDict()


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return "local"


def shard_engine(root: str, shard: ShardInfo) -> tuple[SearchEngine, float]:
    """Return the shard's engine in this process (opened, verified and kept on first use).

    Returns
    -------
    engine : SearchEngine
    seconds : float
        Time spent opening it now (0 when it was open).
    """
    key = (str(Path(root).resolve()), shard.name, shard.sha256.get("frames.f32", ""))
    with _LOCK:
        engine = _ENGINES.get(key)
        if engine is not None:
            return engine, 0.0
        start = time.perf_counter()
        for old in [k for k in _ENGINES if k[:2] == key[:2]]:
            del _ENGINES[old]
        engine = SearchEngine(open_shard(root, shard, verify=True))
        _ENGINES[key] = engine
        return engine, time.perf_counter() - start


def warm_shard(root: str, shard: ShardInfo, kinds: tuple[str, ...]) -> float:
    """Open a shard and compute its clip features of ``kinds``; seconds taken."""
    start = time.perf_counter()
    engine, _ = shard_engine(root, shard)
    for kind in kinds:
        engine.clip_set(kind)
    return time.perf_counter() - start


def _begin(request: ShardRequest, engine: SearchEngine, stats: SearchStats) -> BoundedSearch:
    n = len(engine.ids)
    mask = np.unpackbits(request.candidates, count=n).astype(bool)
    return engine.begin(
        request.query,
        request.variant,
        request.top,
        joints=request.joints,
        stats=stats,
        candidates=engine.ids[mask],
        direct_below=request.direct_below,
    )


def first_round(request: ShardRequest) -> ShardReply:
    """Round 1 on a shard: its best candidates by bound until it holds ``top`` matches."""
    engine, open_s = shard_engine(request.root, request.shard)
    start = time.perf_counter()
    stats = SearchStats()
    run = _begin(request, engine, stats)
    matches = run.advance(until_full=True)
    if not run.done:
        with _LOCK:
            _PENDING[(request.token, request.shard.name)] = run
            while len(_PENDING) > MAX_PENDING:
                _PENDING.popitem(last=False)
    return ShardReply(
        request.shard.name,
        matches,
        run.done,
        stats,
        time.perf_counter() - start,
        open_s,
        _worker_name(),
    )


def second_round(request: ShardRequest, threshold: float) -> ShardReply:
    """Round 2 on a shard: the rest of its search, pruned by the shared ``threshold``."""
    engine, open_s = shard_engine(request.root, request.shard)
    start = time.perf_counter()
    with _LOCK:
        run = _PENDING.pop((request.token, request.shard.name), None)
    if run is None:  # rescheduled on another worker, or evicted: begin afresh
        run = _begin(request, engine, SearchStats())
    before = SearchStats(**vars(run.stats))
    matches = run.advance(threshold)
    stats = SearchStats(
        candidates=0,
        pruned_by_bound=run.stats.pruned_by_bound - before.pruned_by_bound,
        abandoned=run.stats.abandoned - before.abandoned,
        completed=run.stats.completed - before.completed,
    )
    return ShardReply(
        request.shard.name,
        matches,
        True,
        stats,
        time.perf_counter() - start,
        open_s,
        _worker_name(),
    )


# --- the client side ------------------------------------------------------------------


class ShardedSearch:
    """A sharded database ready to search, here or on a Dask cluster.

    Parameters
    ----------
    path : str or Path
        The sharded database (its manifest and shards; the client reads only the shards'
        metadata).
    client : distributed.Client, optional
        Run the shard tasks on this cluster; default: in this process.
    timeout : float
        Seconds a query may take before it fails naming the shards still out.
    """

    def __init__(
        self,
        path: str | Path,
        client: Client | None = None,
        timeout: float = DEFAULT_TIMEOUT,
    ) -> None:
        if not timeout > 0:
            raise RetrievalError(f"timeout must be positive, got {timeout}", token="timeout")
        self.sharded = ShardedDb(path)
        self.root = str(self.sharded.path.resolve())
        self.catalog = self.sharded.catalog()
        #: Engine over the catalog: joint selection and the index (it holds no frames).
        self.engine = SearchEngine(self.catalog)
        self.client = client
        self.timeout = float(timeout)
        self._starts = np.searchsorted(
            self.catalog.shard_of_row, np.arange(len(self.sharded.shards))
        )

    @property
    def db(self) -> ShardedDb:
        """The sharded database."""
        return self.sharded

    def _placement(self) -> list[str | None]:
        """Return the worker each shard prefers (round-robin over sorted worker addresses)."""
        if self.client is None:
            return [None] * len(self.sharded.shards)
        workers = sorted(self.client.scheduler_info()["workers"])
        if not workers:
            raise ShardedSearchError("the cluster has no workers", token="cluster")
        return [workers[k % len(workers)] for k in range(len(self.sharded.shards))]

    def warm(self, kinds: tuple[str, ...] = ("euler-centered-velocity",)) -> dict[str, float]:
        """Open every shard where it will run and compute its features; seconds per shard."""
        requests = [(self.root, s, kinds) for s in self.sharded.shards]
        if self.client is None:
            return {
                s.name: warm_shard(*r) for s, r in zip(self.sharded.shards, requests, strict=True)
            }
        futures = [
            self.client.submit(warm_shard, *r, workers=[w], allow_other_workers=True, pure=False)
            for r, w in zip(requests, self._placement(), strict=True)
        ]
        results = _gather(
            self.client, futures, [s.name for s in self.sharded.shards], self, time.perf_counter()
        )
        return {s.name: float(t) for s, t in zip(self.sharded.shards, results, strict=True)}

    def search(
        self,
        query: Query,
        variant: Variant,
        top: int = 5,
        *,
        joints: str = "auto",
        exclude: frozenset[int] | set[int] = frozenset(),
        report: QueryReport | None = None,
    ) -> list[Match]:
        """Return the ``top`` best motions over all shards: the single-machine ranking.

        Parameters are those of :meth:`SearchEngine.search`; ``report`` is filled with what
        the query cost.

        Raises
        ------
        ShardedSearchError
            A shard is missing, corrupt, lost with every worker that ran it, or late.
        """
        if top < 1:
            raise RetrievalError(f"top must be >= 1, got {top}", token="top")
        report = report if report is not None else QueryReport()
        start = time.perf_counter()
        engine = self.engine
        chosen = engine.joint_selection(query, variant, joints)
        rows: np.ndarray = np.arange(len(engine.ids))
        if exclude:
            rows = rows[~np.isin(engine.ids[rows], np.fromiter(exclude, dtype=np.int64))]
        rows = engine.candidate_rows(query, variant, chosen, rows)
        report.candidates = int(rows.size)
        wanted = np.zeros(len(engine.ids), dtype=bool)
        wanted[rows] = True
        token = uuid.uuid4().hex
        bounds = [*self._starts.tolist(), len(engine.ids)]
        requests = [
            ShardRequest(
                self.root,
                s,
                query,
                variant,
                top,
                joints,
                np.packbits(wanted[bounds[k] : bounds[k + 1]]),
                token,
                len(engine.ids) if rows.size <= engine.direct_below else 0,
            )
            for k, s in enumerate(self.sharded.shards)
            if wanted[bounds[k] : bounds[k + 1]].any()
        ]
        report.index_seconds = time.perf_counter() - start
        replies = self._run(first_round, requests, [()] * len(requests), report, start)
        report.rounds = 1
        merge_start = time.perf_counter()
        lists = [r.matches for r in replies]
        best = merge_top(lists, top)
        threshold = best[top - 1].score if len(best) >= top else np.inf
        later = [q for q, r in zip(requests, replies, strict=True) if not r.done]
        report.merge_seconds += time.perf_counter() - merge_start
        if later:
            widened = threshold + abs(threshold) * THRESHOLD_SLACK
            replies += self._run(second_round, later, [(widened,)] * len(later), report, start)
            report.rounds = 2
        merge_start = time.perf_counter()
        result = merge_top([r.matches for r in replies], top)
        report.merge_seconds += time.perf_counter() - merge_start
        report.seconds = time.perf_counter() - start
        return result

    def _run(
        self,
        task: Any,
        requests: list[ShardRequest],
        extra: list[tuple[float, ...]],
        report: QueryReport,
        start: float,
    ) -> list[ShardReply]:
        if self.client is None:
            replies = [task(r, *e) for r, e in zip(requests, extra, strict=True)]
        else:
            report.bytes_sent += sum(
                len(pickle.dumps((r, *e), protocol=5)) for r, e in zip(requests, extra, strict=True)
            )
            placement = dict(
                zip((s.name for s in self.sharded.shards), self._placement(), strict=True)
            )
            futures = [
                self.client.submit(
                    task,
                    r,
                    *e,
                    key=f"{task.__name__}-{r.shard.name}-{r.token}",
                    workers=[placement[r.shard.name]],
                    allow_other_workers=True,
                    pure=False,
                )
                for r, e in zip(requests, extra, strict=True)
            ]
            replies = _gather(self.client, futures, [r.shard.name for r in requests], self, start)
            report.bytes_received += sum(len(pickle.dumps(r, protocol=5)) for r in replies)
        for r in replies:
            report.shard_seconds[r.shard] = report.shard_seconds.get(r.shard, 0.0) + r.seconds
            report.workers[r.shard] = r.worker
            report.completed += r.stats.completed
        return replies


def _gather(
    client: Client, futures: list[Any], names: list[str], search: ShardedSearch, start: float
) -> list[Any]:
    """Results of ``futures`` (one per shard in ``names``) within the query's timeout."""
    results = []
    for name, f in zip(names, futures, strict=True):
        remaining = search.timeout - (time.perf_counter() - start)
        try:
            results.append(f.result(timeout=max(remaining, 0.001)))
        except TimeoutError:
            late = [n for n, g in zip(names, futures, strict=True) if not g.done()]
            client.cancel(futures)
            raise ShardedSearchError(
                f"shard {', '.join(late)} did not answer within {search.timeout:g} s (timeout)",
                path=search.root,
            ) from None
        except ShardError as exc:
            client.cancel(futures)
            raise ShardedSearchError(str(exc)) from None
        except Exception as exc:  # anything else the task or Dask raised: name the shard
            client.cancel(futures)
            raise ShardedSearchError(f"shard {name}: {_describe(exc)}", path=search.root) from None
    return results


def _describe(exc: BaseException) -> str:
    name = type(exc).__name__
    if name == "KilledWorker":
        return "every worker that ran it was lost (Dask KilledWorker)"
    text = str(exc)
    return text if text else name
