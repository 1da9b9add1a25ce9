"""Command ``puppetcap search`` (``eval retrieval`` is in :mod:`puppetcap.evaluation.cli`).

``search QUERY --db DB [--top K] [--mode keyframe|continuous] [--joints auto|LIST]
[--variant NAME] [--keyframes N | --frames A:B] [--cluster tcp://HOST:8786] [--timeout S]
[--json] [--plot OUT.png]``: QUERY is a track file (``.json``) or a BVH/AMC file; a sharded
DB is searched shard by shard, here or (``--cluster``) on a Dask cluster
(:mod:`puppetcap.retrieval.distributed`), with the same ranking. JSON output:
``[{"rank", "motion_id", "description", "class", "score", "frames": [start, end]}]``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from rich.console import Console
from rich.table import Table

from puppetcap.options import int_option

if TYPE_CHECKING:
    from puppetcap.commands import CommandGroups
    from puppetcap.retrieval.search import Match, Query, SearchEngine, Variant

DEFAULT_CLASSES = "walk,kick,throw"


def register(commands: argparse._SubParsersAction, groups: CommandGroups) -> None:
    """Add ``search`` and ``cluster local`` (:mod:`puppetcap.retrieval.cluster_cli`).

    The search options list the variants and modes of
    :mod:`puppetcap.retrieval.variants`, which is cheap to import (unlike
    :mod:`puppetcap.retrieval.search`, which compiles the DTW kernels); the arguments are
    still added only when the command is used.
    """
    search = commands.add_parser(
        "search",
        help="find the database motions closest to a puppet query",
        description="Index by moved joints, DTW with a Canberra local cost, rank.",
        arguments=_search_arguments,
    )
    search.set_defaults(handler=run_search)

    from puppetcap.retrieval import cluster_cli

    cluster_cli.register(commands, groups)


def _search_arguments(search: argparse.ArgumentParser) -> None:
    from puppetcap.retrieval.variants import DEFAULT_VARIANT, MODES, VARIANTS

    search.add_argument("query", metavar="QUERY", type=Path, help="track .json, .bvh or .amc")
    search.add_argument("--db", required=True, type=Path, metavar="DB")
    search.add_argument("--top", type=int_option(1, 1000), default=5, metavar="K")
    search.add_argument("--mode", choices=MODES, default="keyframe")
    search.add_argument("--joints", default="auto", help="auto, or comma-separated segments")
    search.add_argument("--variant", default=DEFAULT_VARIANT, choices=sorted(VARIANTS))
    search.add_argument(
        "--keyframes",
        type=int_option(1, 10000),
        default=None,
        metavar="N",
        help="key poses sampled from a motion file (keyframe mode; default 5)",
    )
    search.add_argument(
        "--frames", default=None, metavar="A:B", help="database-rate frame window of a motion file"
    )
    search.add_argument(
        "--smooth",
        action=argparse.BooleanOptionalAction,
        default=False,
        help=(
            "continuous track files: smooth the recorded track without lag before the "
            "search (default: off; the tracker's own smoothing is kept)"
        ),
    )
    search.add_argument(
        "--cluster",
        default=None,
        metavar="tcp://HOST:8786",
        help="search a sharded DB on this Dask scheduler (`puppetcap cluster local`)",
    )
    search.add_argument(
        "--timeout", type=float, default=60.0, metavar="S", help="sharded search: give up after S s"
    )
    search.add_argument("--json", action="store_true")
    search.add_argument(
        "--plot",
        type=Path,
        default=None,
        metavar="OUT.png",
        help="query vs best match angle curves and the warping path",
    )


def run_search(args: argparse.Namespace) -> int:
    """``search``."""
    from puppetcap.io_utils import check_output_suffix, prepare_output
    from puppetcap.motiondb.shards import is_sharded
    from puppetcap.motiondb.storage import MotionDb
    from puppetcap.retrieval.errors import RetrievalError
    from puppetcap.retrieval.query import load_query, parse_frames
    from puppetcap.retrieval.search import SearchEngine, SearchStats, get_variant

    if args.plot is not None:
        check_output_suffix(args.plot, (".png",), "a PNG plot")
        prepare_output(args.plot)
    variant = get_variant(args.variant)
    sharded = is_sharded(args.db)
    if args.cluster is not None and not sharded:
        raise RetrievalError(
            "--cluster needs a sharded database (`puppetcap db shard DB -n N -o DIR`)",
            path=args.db,
            token="cluster",
        )
    if sharded:
        from puppetcap.retrieval.distributed import QueryReport, ShardedSearch

        client = None
        if args.cluster is not None:
            from puppetcap.retrieval.cluster_cli import connect

            client = connect(args.cluster, args.timeout)
        distributed = ShardedSearch(args.db, client, timeout=args.timeout)
        engine = distributed.engine
        db: MotionDb = distributed.catalog
    else:
        db = MotionDb(args.db)
        engine = SearchEngine(db)
    frames = parse_frames(args.frames) if args.frames is not None else None
    query = load_query(
        args.query, engine.rig, db.fps, args.mode, args.keyframes, frames, smooth=args.smooth
    )
    stats = SearchStats()
    if sharded:
        report = QueryReport()
        try:
            matches = distributed.search(
                query, variant, args.top, joints=args.joints, report=report
            )
        finally:
            if client is not None:
                client.close()
        chosen = engine.joint_selection(query, variant, args.joints)
        stats.compared_joints = [db.joint_names[j] for j in chosen.nonzero()[0]]
        stats.candidates, stats.completed = report.candidates, report.completed
    else:
        matches = engine.search(query, variant, args.top, joints=args.joints, stats=stats)
    results = []
    for rank, m in enumerate(matches, start=1):
        r = db.record(m.motion_id)
        results.append(
            {
                "rank": rank,
                "motion_id": m.motion_id,
                "trial": r.trial,
                "description": r.description,
                "class": r.label,
                "score": m.score,
                "frames": [m.start, m.end],
            }
        )
    if args.plot is not None and matches:
        _plot_best(args.plot, engine, query, variant, matches[0], args.joints)
    if args.json:
        sys.stdout.write(json.dumps(results, indent=2) + "\n")
        return 0
    console = Console(highlight=False)
    table = Table(
        "rank",
        "id",
        "trial",
        "class",
        "score",
        "frames",
        "description",
        title=f"{len(query.angles)} {query.mode} query frames; compared "
        f"{', '.join(stats.compared_joints)}; {stats.candidates} candidates, "
        f"{stats.completed} compared in full",
    )
    for rank, m in enumerate(matches, start=1):
        r = db.record(m.motion_id)
        table.add_row(
            str(rank),
            str(m.motion_id),
            r.trial,
            r.label,
            f"{m.score:.4f}",
            f"{m.start}-{m.end}",
            r.description,
        )
    console.print(table)
    return 0


def _plot_best(
    path: Path, engine: SearchEngine, q: Query, v: Variant, match: Match, joints: str
) -> None:
    """Draw the listed best match (its frames and score) with its warping path."""
    import numpy as np

    from puppetcap.retrieval.plots import plot_match

    db = engine.db
    drawn, keep, chosen = engine.match_path(q, v, match, joints)
    known = q.known & chosen[None]
    r = db.record(match.motion_id)
    plot_match(
        path,
        q.angles[keep],
        known[keep],
        np.asarray(db.angles(match.motion_id), dtype=np.float64),
        drawn.path,
        db.joint_names,
        list(np.flatnonzero(chosen)),
        f"best match {r.trial} ({r.label}), frames {match.start}-{match.end}, "
        f"score {match.score:.4f}",
    )
