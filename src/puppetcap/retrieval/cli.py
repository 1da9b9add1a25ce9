"""Commands ``puppetcap search`` and ``puppetcap eval retrieval``.

``search QUERY --db DB [--top K] [--mode keyframe|continuous] [--joints auto|LIST]
[--variant NAME] [--keyframes N | --frames A:B] [--cluster tcp://HOST:8786] [--timeout S]
[--json] [--plot OUT.png]``: QUERY is a track file (``.json``) or a BVH/AMC file; a sharded
DB is searched shard by shard, here or (``--cluster``) on a Dask cluster
(:mod:`puppetcap.retrieval.distributed`), with the same ranking. JSON output:
``[{"rank", "motion_id", "description", "class", "score", "frames": [start, end]}]``.

``eval retrieval --db DB [--classes walk,kick,throw] [--mode M] [--occlude 0|2]
[--via direct|studio] [--seed N] [--variant NAMES] [--repeats R] [--json] [--plot OUT.png]``:
leave-one-out accuracy (:mod:`puppetcap.retrieval.evaluate`); without ``--mode`` or
``--occlude`` both modes and both 0 and 2 hidden markers are measured.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

if TYPE_CHECKING:
    from puppetcap.cli import CommandGroups
    from puppetcap.motiondb.storage import MotionDb
    from puppetcap.retrieval.evaluate import EvalRow
    from puppetcap.retrieval.search import Query, SearchEngine, SearchStats, Variant

DEFAULT_CLASSES = "walk,kick,throw"


def register(commands: argparse._SubParsersAction, groups: CommandGroups) -> None:
    """Add ``search`` and ``eval retrieval``.

    Their options list the variants, modes and evaluation settings of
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

    ev = groups.group("eval").add_parser(
        "retrieval",
        help="leave-one-out retrieval accuracy with synthetic puppet input",
        description="Top-1/top-3 accuracy per class, mode and occlusion beside the paper's.",
        arguments=_eval_arguments,
    )
    ev.set_defaults(handler=run_eval)

    from puppetcap.retrieval import cluster_cli

    cluster_cli.register(commands, groups)


def _search_arguments(search: argparse.ArgumentParser) -> None:
    from puppetcap.retrieval.variants import DEFAULT_VARIANT, MODES, VARIANTS

    search.add_argument("query", metavar="QUERY", type=Path, help="track .json, .bvh or .amc")
    search.add_argument("--db", required=True, type=Path, metavar="DB")
    search.add_argument("--top", type=int, default=5, metavar="K")
    search.add_argument("--mode", choices=MODES, default="keyframe")
    search.add_argument("--joints", default="auto", help="auto, or comma-separated segments")
    search.add_argument("--variant", default=DEFAULT_VARIANT, choices=sorted(VARIANTS))
    search.add_argument(
        "--keyframes",
        type=int,
        default=None,
        metavar="N",
        help="key poses sampled from a motion file (keyframe mode; default 5)",
    )
    search.add_argument(
        "--frames", default=None, metavar="A:B", help="database-rate frame window of a motion file"
    )
    search.add_argument(
        "--no-smooth",
        dest="smooth",
        action="store_false",
        help="continuous track files: search the raw track (default: smoothed without lag)",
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


def _eval_arguments(ev: argparse.ArgumentParser) -> None:
    from puppetcap.retrieval.variants import DEFAULT_VARIANT, MODES, PROTOCOLS, VARIANTS, VIAS

    ev.add_argument("--db", required=True, type=Path, metavar="DB")
    ev.add_argument(
        "--classes",
        default=DEFAULT_CLASSES,
        help="comma-separated classes, or 'all5' (every class with >= 5 clips)",
    )
    ev.add_argument("--mode", choices=MODES, default=None)
    ev.add_argument("--occlude", type=int, choices=(0, 2), default=None)
    ev.add_argument("--via", choices=VIAS, default="direct")
    ev.add_argument("--seed", type=int, default=0)
    ev.add_argument(
        "--protocol",
        choices=PROTOCOLS,
        default=PROTOCOLS[0],
        help="leave-one-out: another clip of the class must come first (default); "
        "in-database: the paper's, the copied clip stays in the database",
    )
    ev.add_argument(
        "--variant",
        default=DEFAULT_VARIANT,
        help=f"comma-separated variants or 'all' ({', '.join(VARIANTS)})",
    )
    ev.add_argument("--repeats", type=int, default=1, help="queries per clip and setting")
    ev.add_argument("--max-clips", type=int, default=None, help="at most N clips per class")
    ev.add_argument("--json", action="store_true")
    ev.add_argument("--plot", type=Path, default=None, metavar="OUT.png")
    ev.add_argument(
        "--confusion",
        action="store_true",
        help="also show which classes came first, left/right swaps counted apart",
    )


def run_search(args: argparse.Namespace) -> int:
    """``search``."""
    from puppetcap.motiondb.shards import is_sharded
    from puppetcap.motiondb.storage import MotionDb
    from puppetcap.retrieval.query import load_query, parse_frames
    from puppetcap.retrieval.search import RetrievalError, SearchEngine, SearchStats, get_variant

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
        _plot_best(args.plot, engine, query, variant, matches[0].motion_id, stats)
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
    path: Path, engine: SearchEngine, q: Query, v: Variant, motion_id: int, stats: SearchStats
) -> None:
    import numpy as np

    from puppetcap.retrieval.features import compute_features
    from puppetcap.retrieval.plots import plot_match
    from puppetcap.retrieval.reference import dtw_reference

    db = engine.db
    chosen = np.zeros(db.n_joints, dtype=bool)
    for name in stats.compared_joints:
        chosen[db.joint_names.index(name)] = True
    known = q.known & chosen[None]
    keep = known.any(axis=1)
    kind = v.feature_kind(q.mode)
    options = v.dtw_options(q.mode)
    q_feat = compute_features(engine.rig, q.angles[keep], kind)
    clip_angles = np.asarray(db.angles(motion_id), dtype=np.float64)
    x_feat = compute_features(engine.rig, clip_angles, kind)
    ref = dtw_reference(q_feat, known[keep], x_feat, options)
    r = db.record(motion_id)
    plot_match(
        path,
        q.angles[keep],
        known[keep],
        clip_angles,
        ref.path,
        db.joint_names,
        list(np.flatnonzero(chosen)),
        f"best match {r.trial} ({r.label}), frames {ref.start}-{ref.end}, score {ref.cost:.4f}",
    )


def _classes(db: MotionDb, text: str) -> list[str]:
    from puppetcap.retrieval.search import RetrievalError

    if text == "all5":
        counts: dict[str, int] = {}
        for r in db.records:
            counts[r.label] = counts.get(r.label, 0) + 1
        return sorted(c for c, n in counts.items() if n >= 5)
    wanted = [c.strip() for c in text.split(",") if c.strip()]
    present = {r.label for r in db.records}
    missing = [c for c in wanted if c not in present]
    if missing:
        raise RetrievalError(
            f"classes in the database are {', '.join(sorted(present))}; "
            f"not found: {', '.join(missing)}",
            path=db.path,
            token="classes",
        )
    return wanted


def run_eval(args: argparse.Namespace) -> int:
    """``eval retrieval``."""
    from puppetcap.motiondb.storage import MotionDb
    from puppetcap.retrieval.evaluate import evaluate, paper_figure
    from puppetcap.retrieval.search import (
        MODES,
        VARIANTS,
        RetrievalError,
        SearchEngine,
        get_variant,
    )

    db = MotionDb(args.db)
    engine = SearchEngine(db)
    classes = _classes(db, args.classes)
    names = list(VARIANTS) if args.variant == "all" else args.variant.split(",")
    variants = [get_variant(n.strip()) for n in names]
    modes = [args.mode] if args.mode else list(MODES)
    occlusions = [args.occlude] if args.occlude is not None else [0, 2]
    if args.repeats < 1:
        raise RetrievalError(f"repeats must be >= 1, got {args.repeats}", token="repeats")
    by_class = {c: sum(r.label == c for r in db.records) for c in classes}
    per_class = {c: min(n, args.max_clips) if args.max_clips else n for c, n in by_class.items()}
    total = sum(per_class.values()) * len(modes) * len(occlusions) * args.repeats
    with Progress(
        TextColumn("evaluating"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=Console(stderr=True),
        transient=True,
    ) as progress:
        task = progress.add_task("", total=total)
        rows = evaluate(
            engine,
            classes,
            modes,
            occlusions,
            variants,
            via=args.via,
            seed=args.seed,
            repeats=args.repeats,
            progress=lambda: progress.advance(task),
            max_clips=args.max_clips,
            protocol=args.protocol,
        )
    if args.plot is not None:
        from puppetcap.retrieval.plots import plot_accuracy

        plot_accuracy(
            args.plot,
            rows,
            f"retrieval accuracy, {args.protocol}, via {args.via}, seed {args.seed}",
        )
    if args.json:
        sys.stdout.write(json.dumps({"rows": [r.to_dict() for r in rows]}, indent=2) + "\n")
        return 0
    table = Table(
        "variant",
        "class",
        "mode",
        "hidden",
        "n",
        "top-1",
        "top-3",
        "paper top-1",
        "paper top-3",
        title=f"{args.protocol} retrieval, via {args.via}",
    )
    for r in rows:
        paper = paper_figure(r.label, r.mode, r.occlude)
        table.add_row(
            r.variant,
            r.label,
            r.mode,
            str(r.occlude),
            str(r.n),
            f"{r.top1:.0%}",
            f"{r.top3:.0%}",
            f"{paper[0]:.0%}" if paper else "-",
            f"{paper[1]:.0%}" if paper and paper[1] is not None else "-",
        )
    console = Console(highlight=False)
    console.print(table)
    if len(classes) > 1:
        console.print(_summary_table(rows))
    if args.confusion:
        for t in _confusion_tables(rows):
            console.print(t)
    return 0


def _confusion_tables(rows: list[EvalRow]) -> list[Table]:
    """Top-1 classes per query class, and the sided classes' swaps apart."""
    from puppetcap.retrieval.confusion import side_confusions

    confusion = Table(
        "variant", "class", "mode", "hidden", "n", "top-1 classes (count)", title="top-1 confusion"
    )
    for r in rows:
        firsts = sorted(r.top1_classes.items(), key=lambda kv: (-kv[1], kv[0]))
        confusion.add_row(
            r.variant,
            r.label,
            r.mode,
            str(r.occlude),
            str(r.n),
            ", ".join(f"{c} {n}" for c, n in firsts),
        )
    tables = [confusion]
    sided = side_confusions(rows)
    if sided:
        sides = Table(
            "variant",
            "class",
            "mode",
            "hidden",
            "n",
            "right class",
            "left/right swapped",
            "one/both arms",
            "other",
            title="sided classes: top-1 outcomes (left/right confusions apart)",
        )
        for c in sided:
            sides.add_row(
                c.variant,
                c.label,
                c.mode,
                str(c.occlude),
                str(c.n),
                f"{c.correct / c.n:.0%}",
                f"{c.side_swap / c.n:.0%}",
                f"{c.one_both / c.n:.0%}",
                f"{c.other / c.n:.0%}",
            )
        tables.append(sides)
    return tables


def _summary_table(rows: list[EvalRow]) -> Table:
    """Accuracy over all the classes' queries, per variant, mode and occlusion."""
    totals: dict[tuple[str, str, int], list[float]] = {}
    for r in rows:
        t = totals.setdefault((r.variant, r.mode, r.occlude), [0.0, 0.0, 0.0])
        t[0] += r.n
        t[1] += r.top1 * r.n
        t[2] += r.top3 * r.n
    table = Table(
        "variant", "mode", "hidden", "n", "top-1", "top-3", title="over all the classes' queries"
    )
    for (variant, mode, occlude), (n, t1, t3) in totals.items():
        table.add_row(
            variant,
            mode,
            str(occlude),
            str(int(n)),
            f"{t1 / n:.0%}" if n else "-",
            f"{t3 / n:.0%}" if n else "-",
        )
    return table
