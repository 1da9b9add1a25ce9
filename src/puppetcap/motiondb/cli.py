"""Commands ``puppetcap db build | add | remove | info``.

``db build SOURCE... -o DB [--rig humanoid-10] [--fps 30] [--labels FILE]`` indexes BVH and
ASF/AMC files and folders; ``db add DB SOURCE...`` appends without a rebuild;
``db remove DB ID...`` drops motions by id; ``db info DB [--json]`` summarises. Files that
fail are listed (file: reason) on stderr and skipped, with their count.

Sharded databases (:mod:`puppetcap.motiondb.shards`): ``db build ... --shards N`` and
``db shard DB -n N -o DIR`` make them; ``db add``, ``db remove`` and ``db info`` take them
as well (add and remove keep the shards balanced; info lists the shards and, with
``--verify``, checks their checksums).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from rich.console import Console
from rich.table import Table

from puppetcap.errors import PuppetcapError
from puppetcap.options import int_option
from puppetcap.progress import counted_progress

if TYPE_CHECKING:
    from puppetcap.commands import CommandGroups
    from puppetcap.motiondb.build import BuildReport


def register(commands: argparse._SubParsersAction, groups: CommandGroups) -> None:
    """Add the ``db`` sub-commands."""
    db = groups.group("db")
    build = db.add_parser(
        "build",
        help="build a motion database from BVH / ASF+AMC files and folders",
        description="Convert each motion to the rig's joint angles at a common rate and store "
        "it with its description and class.",
        arguments=_build_arguments,
    )
    build.set_defaults(handler=run_build)

    add = db.add_parser("add", help="add motion files to a database (no rebuild)")
    add.add_argument("db", metavar="DB", type=Path)
    add.add_argument("sources", nargs="+", metavar="SOURCE")
    add.add_argument("--labels", type=Path, default=None, metavar="FILE")
    add.set_defaults(handler=run_add)

    remove = db.add_parser("remove", help="remove motions from a database by id")
    remove.add_argument("db", metavar="DB", type=Path)
    remove.add_argument("ids", nargs="+", type=int_option(0, 2**63 - 1), metavar="ID")
    remove.set_defaults(handler=run_remove)

    info = db.add_parser("info", help="summarise a motion database")
    info.add_argument("db", metavar="DB", type=Path)
    info.add_argument("--json", action="store_true", help="print JSON")
    info.add_argument("--motions", action="store_true", help="also list every motion")
    info.add_argument(
        "--verify", action="store_true", help="sharded: check every shard's checksums"
    )
    info.set_defaults(handler=run_info)

    shard = db.add_parser(
        "shard",
        help="split a database into N balanced shards (a sharded database)",
        description="Each shard is a normal database; a manifest names the shards and their "
        "checksums. Motion ids are kept.",
    )
    shard.add_argument("db", metavar="DB", type=Path)
    shard.add_argument("-n", "--shards", type=int, required=True, metavar="N")
    shard.add_argument("-o", "--output", required=True, type=Path, metavar="DIR")
    shard.set_defaults(handler=run_shard)

    grow = db.add_parser(
        "grow",
        help="grow a larger database from a database's real clips (for measuring scale)",
        description="Copies of the clips mirrored left/right, re-timed and time-warped "
        "(seeded) until the database holds about --frames frames.",
    )
    grow.add_argument("db", metavar="DB", type=Path)
    grow.add_argument("--frames", type=int, required=True, metavar="N")
    grow.add_argument("-o", "--output", required=True, type=Path, metavar="OUT")
    grow.add_argument("--seed", type=int, default=0)
    grow.add_argument("--shards", type=int, default=None, metavar="N", help="write N shards")
    grow.set_defaults(handler=run_grow)


def _build_arguments(build: argparse.ArgumentParser) -> None:
    from puppetcap.motiondb.build import DEFAULT_FPS, MAX_FPS
    from puppetcap.options import float_option

    build.add_argument("sources", nargs="+", metavar="SOURCE", help="files or folders")
    build.add_argument("-o", "--output", required=True, metavar="DB", type=Path)
    build.add_argument("--rig", default="humanoid-10", help="rig name or YAML file")
    build.add_argument(
        "--fps",
        type=float_option(0.0, MAX_FPS, low_open=True),
        default=DEFAULT_FPS,
        help=f"database frame rate (up to {MAX_FPS:g})",
    )
    build.add_argument(
        "--labels",
        type=Path,
        default=None,
        metavar="FILE",
        help="CSV with columns trial, description[, class]",
    )
    build.add_argument(
        "--shards",
        type=int,
        default=None,
        metavar="N",
        help="write a sharded database of N balanced shards (see `db shard`)",
    )


def _progress_files(
    sources: list[str],
    verb: str,
    work: Callable[[list[Path], Callable[[Path], None]], BuildReport],
) -> BuildReport:
    from puppetcap.formats.io import find_motion_files

    files = find_motion_files(sources)
    if not files:
        raise PuppetcapError(f"no .bvh or .amc files found in {', '.join(sources)}")
    with counted_progress(f"{verb} [progress.description]{{task.description}}") as progress:
        task = progress.add_task("", total=len(files))

        def step(path: Path) -> None:
            progress.update(task, advance=1, description=path.name)

        return work(files, step)


def _report(report: BuildReport, verb: str) -> int:
    for s in report.skipped:
        sys.stderr.write(f"skipped {s.path}: {s.reason}\n")
    sys.stdout.write(
        f"{verb} {report.added} motions in {report.path}; skipped {len(report.skipped)} file(s)\n"
    )
    return 0


def run_build(args: argparse.Namespace) -> int:
    """``db build``."""
    from puppetcap.motiondb.build import build_database
    from puppetcap.motiondb.shards import build_sharded_database

    if args.shards is not None:
        report = _progress_files(
            args.sources,
            "indexing",
            lambda files, step: build_sharded_database(
                args.sources,
                args.output,
                args.shards,
                rig_name=args.rig,
                fps=args.fps,
                labels=args.labels,
                progress=step,
                files=files,
            ),
        )
    else:
        report = _progress_files(
            args.sources,
            "indexing",
            lambda files, step: build_database(
                args.sources,
                args.output,
                rig_name=args.rig,
                fps=args.fps,
                labels=args.labels,
                progress=step,
                files=files,
            ),
        )
    if report.added == 0:
        raise PuppetcapError(
            f"no motion could be read ({len(report.skipped)} skipped)", path=args.output
        )
    return _report(report, "stored")


def run_add(args: argparse.Namespace) -> int:
    """``db add``."""
    from puppetcap.motiondb.build import add_files
    from puppetcap.motiondb.shards import add_files_to_shards, is_sharded

    add = add_files_to_shards if is_sharded(args.db) else add_files
    report = _progress_files(
        args.sources,
        "adding",
        lambda files, step: add(
            args.db, args.sources, labels=args.labels, progress=step, files=files
        ),
    )
    return _report(report, "added")


def run_remove(args: argparse.Namespace) -> int:
    """``db remove``."""
    from puppetcap.motiondb.shards import is_sharded, remove_from_shards
    from puppetcap.motiondb.storage import remove_motions

    remove = remove_from_shards if is_sharded(args.db) else remove_motions
    removed = remove(args.db, args.ids)
    for r in removed:
        sys.stdout.write(f"removed {r.id} {r.trial} ({r.label})\n")
    return 0


def run_info(args: argparse.Namespace) -> int:
    """``db info``."""
    from puppetcap.motiondb.shards import is_sharded
    from puppetcap.motiondb.storage import MotionDb

    if is_sharded(args.db):
        from puppetcap.motiondb.shards_cli import run_sharded_info

        return run_sharded_info(args)
    db = MotionDb(args.db)
    summary = db.summary()
    motions = [
        {
            "id": r.id,
            "trial": r.trial,
            "class": r.label,
            "description": r.description,
            "frames": r.n_frames,
            "source": r.source,
        }
        for r in db.records
    ]
    if args.json:
        if args.motions:
            summary["motion_list"] = motions
        sys.stdout.write(json.dumps(summary, indent=2) + "\n")
        return 0
    console = Console(highlight=False)
    sys.stdout.write(
        f"{db.path}: {len(db.records)} motions, {db.total_frames} frames "
        f"({db.total_frames / db.fps / 60:.1f} min at {db.fps:g} fps), "
        f"rig {db.rig}, {db.frames.nbytes / 1e6:.1f} MB of frames\n"
    )
    table = Table("class", "motions")
    counts: dict[str, int] = {}
    for r in db.records:
        counts[r.label] = counts.get(r.label, 0) + 1
    for label, count in sorted(counts.items()):
        table.add_row(label, str(count))
    console.print(table)
    if args.motions:
        listing = Table("id", "trial", "class", "frames", "description")
        for m in motions:
            listing.add_row(
                str(m["id"]),
                str(m["trial"]),
                str(m["class"]),
                str(m["frames"]),
                str(m["description"]),
            )
        console.print(listing)
    return 0


def run_shard(args: argparse.Namespace) -> int:
    """``db shard``."""
    from puppetcap.motiondb.shards_cli import run_shard as run

    return run(args)


def run_grow(args: argparse.Namespace) -> int:
    """``db grow``."""
    from puppetcap.motiondb.shards_cli import run_grow as run

    return run(args)
