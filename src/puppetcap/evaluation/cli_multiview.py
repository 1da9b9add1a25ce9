"""``eval coverage`` and ``eval multiview``: more views of each segment, measured.

See :mod:`puppetcap.evaluation.multiview`. Building the parser stays cheap: the harnesses
are imported inside the handlers.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import signal
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from rich.console import Console
from rich.table import Table

from puppetcap.evaluation.errors import EvaluationError
from puppetcap.options import int_option, seed_option
from puppetcap.progress import counted_progress

if TYPE_CHECKING:
    from puppetcap.commands import CommandGroups
    from puppetcap.evaluation.multiview import Setup, SetupResult


def register(commands: argparse._SubParsersAction, groups: CommandGroups) -> None:
    """Add ``eval coverage`` and ``eval multiview`` to the ``eval`` group."""
    group = groups.group("eval")
    cov = group.add_parser(
        "coverage",
        help="per segment, the fraction of a motion's frames with no marker seen",
        description="Render the motion in the virtual studio for each rig and number of "
        "cameras and report, per segment, the fraction of frames in which none of its "
        "markers is visible: where a second camera or more markers would help.",
    )
    cov.add_argument("motions", nargs="+", type=Path, metavar="MOTION", help="BVH/AMC clips")
    cov.add_argument(
        "--rigs", default="humanoid-10,humanoid-10x2", help="comma-separated rigs (names or YAML)"
    )
    cov.add_argument("--cameras", default="1,2", help="camera counts, from 1,2 (default both)")
    cov.add_argument(
        "--frames",
        type=int_option(0, 100000),
        default=0,
        help="at most N frames per clip at 10 fps (default 0: all)",
    )
    cov.add_argument("--plot", type=Path, default=None, metavar="OUT.png")
    cov.add_argument("--json", action="store_true")
    cov.set_defaults(handler=_coverage)

    mv = group.add_parser(
        "multiview",
        help="the four setups (1-2 cameras, single/multi-face rig): tracking and retrieval",
        description="Over the same clips and seeds, for humanoid-10 and a multi-face rig "
        "(humanoid-10x2, or --multi-face-rig) with one and two cameras: tracking error "
        "(walk+kick+throw, run, dance; 0 and 2 hidden) and retrieval through the studio "
        "(continuous, leave-one-out, 0 and 2 hidden).",
    )
    mv.add_argument("--db", type=Path, default=None, metavar="DB", help="database (retrieval)")
    mv.add_argument("--classes", default="all5", help="classes, or all5 (default)")
    mv.add_argument(
        "--max-clips", type=int_option(1, 10**6), default=None, help="at most N clips per class"
    )
    mv.add_argument(
        "--frames", type=int_option(1, 10000), default=60, help="frames tracked per clip"
    )
    mv.add_argument("--setups", default="0,1,2,3", help="which setups (0-3, default all)")
    mv.add_argument(
        "--multi-face-rig",
        default=None,
        metavar="RIG",
        help="the multi-face rig of setups 1 and 3, a name or YAML with humanoid-10's "
        "segments (default humanoid-10x2; humanoid-10x4 has markers round every segment)",
    )
    mv.add_argument("--seed", type=seed_option, default=0)
    mv.add_argument(
        "--jobs", type=int_option(1, 4), default=1, help="setups run in parallel processes"
    )
    mv.add_argument(
        "--variant",
        default="default",
        help="retrieval variants, comma-separated, each searched with the same queries "
        "(default: default)",
    )
    mv.add_argument(
        "--exposure",
        default=None,
        metavar="SECONDS",
        help="the webcam's exposure time, e.g. 1/240 (default: the studio's, half a frame)",
    )
    mv.add_argument(
        "--decompose",
        action="store_true",
        help="also search every studio query with parts of it the truth (the true angles, "
        "direct input, the truth where the studio knew the joint, its observed joints with "
        "the truth elsewhere, its query, without its predicted joints): where it loses; "
        "with the joint errors per joint state (needs --db)",
    )
    mv.add_argument("--json", action="store_true")
    mv.add_argument(
        "--save", type=Path, default=None, metavar="OUT.json", help="also write the JSON here"
    )
    mv.set_defaults(handler=_multiview)


def _int_list(text: str, option: str, allowed: tuple[int, ...]) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        values = []
    if not values or any(v not in allowed for v in values):
        raise EvaluationError(
            f"{option}: expected comma-separated values from {allowed}, got {text!r}",
            token=option,
        )
    return values


def _coverage(args: argparse.Namespace) -> int:
    import numpy as np

    from puppetcap.evaluation.multiview import marker_coverage, plot_coverage
    from puppetcap.formats.io import load_motion
    from puppetcap.io_utils import check_output_suffix, prepare_output
    from puppetcap.rig.model import load_rig

    cameras = _int_list(args.cameras, "--cameras", (1, 2))
    rigs = [load_rig(name.strip()) for name in args.rigs.split(",") if name.strip()]
    if not rigs:
        raise EvaluationError("--rigs: expected at least one rig", token="--rigs")
    names = rigs[0].names
    for rig in rigs[1:]:
        if rig.names != names:
            raise EvaluationError(
                f"--rigs: {rig.name} has other segments than {rigs[0].name}", token="--rigs"
            )
    if args.plot is not None:
        check_output_suffix(args.plot, (".png",), "--plot")
        prepare_output(args.plot)
    motions = [load_motion(path) for path in args.motions]
    setups = [(rig, c) for rig in rigs for c in cameras]
    unseen = np.zeros((len(setups), len(names)))
    with counted_progress("rendering") as progress:
        task = progress.add_task("", total=None)
        for k, (rig, c) in enumerate(setups):
            frames = 0
            for motion in motions:
                part, n = marker_coverage(
                    rig, motion, c, args.frames, lambda done, total: progress.advance(task)
                )
                unseen[k] += part * n
                frames += n
            unseen[k] /= max(frames, 1)
    labels = [f"{rig.name}, {c} cam" for rig, c in setups]
    if args.plot is not None:
        plot_coverage(
            args.plot,
            names,
            labels,
            unseen,
            f"frames with no marker seen ({len(motions)} clip(s))",
        )
    if args.json:
        rows = [
            {
                "rig": rig.name,
                "cameras": c,
                "unseen": dict(zip(names, unseen[k].round(4), strict=True)),
            }
            for k, (rig, c) in enumerate(setups)
        ]
        sys.stdout.write(json.dumps({"rows": rows}, default=float) + "\n")
        return 0
    table = Table(title="fraction of frames with no marker of the segment seen")
    table.add_column("segment")
    for label in labels:
        table.add_column(label, justify="right")
    for s, name in enumerate(names):
        table.add_row(name, *(f"{unseen[k, s]:.1%}" for k in range(len(setups))))
    table.add_row("mean", *(f"{unseen[k].mean():.1%}" for k in range(len(setups))))
    Console().print(table)
    return 0


def _worker_signals() -> None:
    """Workers die quietly on SIGTERM (the parent's terminate) and leave Ctrl-C to it."""
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _exposure(text: str | None) -> float | None:
    """``--exposure``: seconds as ``1/240`` or ``0.004``, in (0, 1] s; None if not given."""
    if text is None:
        return None
    numerator, _, denominator = text.partition("/")
    try:
        value = float(numerator) / (float(denominator) if denominator else 1.0)
    except (ValueError, ZeroDivisionError):
        value = float("nan")
    if not 0.0 < value <= 1.0:
        raise EvaluationError(
            f"--exposure: expected seconds in (0, 1] such as 1/240, got {text!r}",
            token="--exposure",
        )
    return value


#: One setup's work: setup, data, database, classes, frames, seed, clips, variants,
#: exposure, decompose.
_Job = tuple[
    "Setup", Path, Path | None, list[str], int, int, int | None, list[str], float | None, bool
]


def _check_multi_face_rig(name: str) -> None:
    """Raise an :class:`EvaluationError` unless rig ``name`` has humanoid-10's skeleton.

    The setups film it and search a humanoid-10 database with its joint angles, as the
    studio does (:meth:`~puppetcap.rig.model.Rig.same_skeleton`).
    """
    from puppetcap.rig.model import load_rig

    rig, base = load_rig(name), load_rig("humanoid-10")
    if not base.same_skeleton(rig):
        raise EvaluationError(
            f"--multi-face-rig: expected a rig with humanoid-10's segments and joints "
            f"({', '.join(base.names)}), got {rig.name!r} with {', '.join(rig.names)}",
            token="--multi-face-rig",
        )


def _run_setup(job: _Job, progress: Callable[[], None] | None = None) -> SetupResult:
    from puppetcap.evaluation.multiview import compare_setup

    setup, data_dir, db, classes, frames, seed, max_clips, variants, exposure, decompose = job
    return compare_setup(
        setup,
        data_dir,
        db,
        classes,
        frames=frames,
        seed=seed,
        max_clips=max_clips,
        variants=variants,
        exposure_s=exposure,
        decompose=decompose,
        progress=progress,
    )


def _multiview(args: argparse.Namespace) -> int:
    from puppetcap.evaluation.classes import database_classes
    from puppetcap.evaluation.multiview import SETUPS, four_setups
    from puppetcap.io_utils import atomic_write_text, check_output_suffix, prepare_output
    from puppetcap.motiondb.storage import MotionDb
    from puppetcap.paths import resolve_data_dir
    from puppetcap.retrieval.variants import get_variant

    setups = SETUPS if args.multi_face_rig is None else four_setups(args.multi_face_rig)
    if args.multi_face_rig is not None:
        _check_multi_face_rig(args.multi_face_rig)
    chosen = _int_list(args.setups, "--setups", tuple(range(len(setups))))
    variants = [name.strip() for name in args.variant.split(",") if name.strip()]
    if not variants:
        raise EvaluationError("--variant: expected at least one variant", token="--variant")
    for name in variants:
        get_variant(name)
    exposure = _exposure(args.exposure)
    if args.decompose and args.db is None:
        raise EvaluationError("--decompose: needs --db (it decomposes retrieval)", token="--db")
    if args.save is not None:
        check_output_suffix(args.save, (".json",), "--save")
        prepare_output(args.save)
    data_dir = resolve_data_dir(getattr(args, "data", None))
    classes: list[str] = []
    # tracking renders at the studio's 30 fps, retrieval queries at the database's rate
    fastest = 30.0
    if args.db is not None:
        db = MotionDb(args.db)
        classes = database_classes(db, args.classes)
        fastest = max(fastest, db.fps)
    if exposure is not None and exposure * fastest > 1.0:
        raise EvaluationError(
            f"--exposure: at most a frame interval (1/{fastest:g} s), got {args.exposure}",
            token="--exposure",
        )
    jobs = [
        (
            setups[k],
            data_dir,
            args.db,
            classes,
            args.frames,
            args.seed,
            args.max_clips,
            variants,
            exposure,
            args.decompose,
        )
        for k in chosen
    ]
    results: list[SetupResult] = []
    with counted_progress("{task.description}") as progress:
        task = progress.add_task("setups", total=len(jobs))
        if args.jobs > 1:
            pool = multiprocessing.get_context("fork").Pool(args.jobs, initializer=_worker_signals)
            try:
                for result in pool.imap(_run_setup, jobs):
                    results.append(result)
                    progress.advance(task)
                pool.close()
            except BaseException:
                # Ctrl-C or SIGTERM: stop the workers now, nothing is written
                pool.terminate()
                raise
            finally:
                pool.join()
        else:
            # one process: its tracked frames and retrieval queries counted as they go
            steps = progress.add_task("tracked frames, queries", total=None)
            for job in jobs:
                results.append(_run_setup(job, lambda: progress.advance(steps)))
                progress.advance(task)
    text = json.dumps({"setups": [r.as_dict() for r in results]}) + "\n"
    if args.save is not None:
        atomic_write_text(args.save, text)
    if args.json:
        sys.stdout.write(text)
        return 0
    console = Console(width=max(Console().width, 180))
    console.print(_multiview_table(results, args))
    for result in results:
        if result.decomposition is not None:
            for table in _decomposition_tables(result, args):
                console.print(table)
    return 0


def _multiview_table(results: list[SetupResult], args: argparse.Namespace) -> Table:
    table = Table(
        title=f"four setups, seed {args.seed}, {args.frames} frames per tracked clip"
        + (f", retrieval {args.max_clips} clip(s) per class" if args.max_clips else "")
        + (f", exposure {args.exposure} s" if args.exposure else ""),
        caption="tracking: joint error median / p95, degrees, at 0 and 2 hidden segments; "
        "retrieval: through the studio, continuous, leave-one-out, top-1 / top-3 % "
        "(one row per retrieval variant, the same queries)",
    )
    table.add_column("setup")
    groups = list(results[0].tracking) if results else []
    for group in groups:
        table.add_column(f"{group} 0h", justify="right")
        table.add_column(f"{group} 2h", justify="right")
    table.add_column("variant")
    table.add_column("retrieval 0h", justify="right")
    table.add_column("retrieval 2h", justify="right")
    table.add_column("run top-1 0h / 2h", justify="right")
    for r in results:
        tracking = []
        for group in groups:
            by_hidden = {s.hidden: s for s in r.tracking[group]}
            for h in (0, 2):
                s = by_hidden.get(h)
                tracking.append(f"{s.median_deg:.2f} / {s.p95_deg:.1f}" if s else "-")
        for k, variant in enumerate(r.variants or ["-"]):
            first = k == 0
            cells = [r.setup.label if first else "", *(tracking if first else [""] * len(tracking))]
            cells.append(variant)
            for h in (0, 2):
                t1, t3, n = r.retrieval_summary(h, variant=variant)
                cells.append(f"{t1:.1%} / {t3:.1%} (n={n})" if n else "-")
            runs = [r.retrieval_summary(h, "run", variant) for h in (0, 2)]
            cells.append(
                " / ".join(f"{t1:.0%}" if n else "-" for t1, _, n in runs)
                + (f" (n={runs[0][2]})" if runs[0][2] else "")
            )
            table.add_row(*cells)
    return table


def _decomposition_tables(result: SetupResult, args: argparse.Namespace) -> list[Table]:
    """One setup's decomposition: the cases' accuracy, then the joint errors per state."""
    from puppetcap.evaluation.decompose import CASES

    decomposition = result.decomposition
    if decomposition is None:
        return []
    variants = list(dict.fromkeys(r.variant for r in decomposition.rows))
    hidden = sorted({r.occlude for r in decomposition.rows})
    cases = Table(
        title=f"where the studio loses: {result.setup.label}, seed {args.seed}"
        + (f", {args.max_clips} clip(s) per class" if args.max_clips else ""),
        caption="every studio query searched again (same variant, same exclusions), parts of "
        "it replaced by the truth; continuous, leave-one-out, top-1 / top-3 %; per class: "
        "queries with the class first / queries",
    )
    cases.add_column("query")
    if len(variants) > 1:
        cases.add_column("variant")
    for h in hidden:
        cases.add_column(f"{h} hidden", justify="right")
    for h in hidden:
        cases.add_column(f"top-1 by class, {h} hidden")
    for case, text in CASES:
        for k, variant in enumerate(variants):
            cells = [text if k == 0 else ""] + ([variant] if len(variants) > 1 else [])
            rows = [decomposition.row(case, h, variant) for h in hidden]
            cells += [f"{r.top1:.1%} / {r.top3:.1%} (n={r.n})" for r in rows]
            cells += [
                ", ".join(f"{c} {r.top1_by_class[c]}/{r.n_by_class[c]}" for c in r.n_by_class)
                for r in rows
            ]
            cases.add_row(*cells)
    errors = Table(
        title=f"the studio's joint errors per joint state: {result.setup.label}",
        caption="geodesic angle between the true and the tracked joint rotation, non-root "
        "joints, every frame; share: of all non-root joint-frames",
    )
    errors.add_column("state")
    for h in hidden:
        errors.add_column(f"{h} hidden: mean / median deg", justify="right")
        errors.add_column("share", justify="right")
    for state in dict.fromkeys(e.state for e in decomposition.errors):
        cells = [state]
        for h in hidden:
            e = next(x for x in decomposition.errors if x.state == state and x.occlude == h)
            cells.append(
                f"{e.mean_deg:.1f} / {e.median_deg:.1f}" if e.n and state != "unknown" else "-"
            )
            cells.append(f"{e.share:.1%}")
        errors.add_row(*cells)
    return [cases, errors]
