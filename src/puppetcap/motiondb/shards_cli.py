"""Handlers of ``db shard``, ``db grow`` and ``db info`` of a sharded database.

They are registered in :mod:`puppetcap.motiondb.cli`.
"""

from __future__ import annotations

import argparse
import json
import sys

from rich.console import Console
from rich.table import Table

from puppetcap.motiondb.errors import ShardError
from puppetcap.motiondb.grow import grow_database, grow_sharded_database
from puppetcap.motiondb.shards import ShardedDb, shard_database, verify_shard
from puppetcap.progress import counted_progress


def run_shard(args: argparse.Namespace) -> int:
    """``db shard DB -n N -o DIR``."""
    with counted_progress("sharding") as progress:
        task = progress.add_task("", total=args.shards)
        sharded = shard_database(
            args.db,
            args.shards,
            args.output,
            progress=lambda done, total: progress.update(task, completed=done),
        )
    sizes = ", ".join(f"{s.frames}" for s in sharded.shards)
    sys.stdout.write(
        f"wrote {len(sharded.shards)} shards to {sharded.path} "
        f"({sum(s.motions for s in sharded.shards)} motions; frames per shard {sizes})\n"
    )
    return 0


def run_sharded_info(args: argparse.Namespace) -> int:
    """``db info`` of a sharded database: totals, classes and the shards."""
    sharded = ShardedDb(args.db)
    if args.verify:
        for info in sharded.shards:
            verify_shard(sharded.path, info, checksums=True)
    summary = sharded.summary()
    summary["verified"] = bool(args.verify)
    if args.json:
        if args.motions:
            summary["motion_list"] = [
                {"id": r.id, "trial": r.trial, "class": r.label, "frames": r.n_frames}
                for r in sharded.catalog().records
            ]
        sys.stdout.write(json.dumps(summary, indent=2) + "\n")
        return 0
    frames = sharded.total_frames
    fps = sharded.manifest.fps
    sys.stdout.write(
        f"{sharded.path}: sharded, {len(sharded.shards)} shards, {summary['motions']} motions, "
        f"{frames} frames ({frames / fps / 60:.1f} min at {fps:g} fps), rig "
        f"{sharded.manifest.rig}, {int(str(summary['bytes'])) / 1e6:.1f} MB of frames"
        f"{'; checksums verified' if args.verify else ''}\n"
    )
    console = Console(highlight=False)
    shards = Table("shard", "motions", "frames", "generation", "sha256 frames.f32")
    for s in sharded.shards:
        shards.add_row(
            s.name,
            str(s.motions),
            str(s.frames),
            s.generation,
            s.sha256.get("frames.f32", "")[:16],
        )
    console.print(shards)
    classes = Table("class", "motions")
    counts = summary["classes"]
    if isinstance(counts, dict):
        for label, count in counts.items():
            classes.add_row(str(label), str(count))
    console.print(classes)
    return 0


def run_grow(args: argparse.Namespace) -> int:
    """``db grow DB --frames N -o OUT [--seed S] [--shards N]``."""
    target = args.output
    if args.shards is not None and (target.exists() and any(target.iterdir())):
        raise ShardError("exists and is not empty; not overwriting", path=target)
    with counted_progress("growing") as progress:
        task = progress.add_task("", total=args.frames)

        def step(frames: int) -> None:
            progress.update(task, completed=min(frames, args.frames))

        if args.shards is None:
            grow_database(args.db, target, args.frames, seed=args.seed, progress=step)
        else:
            grow_sharded_database(
                args.db, target, args.frames, args.shards, seed=args.seed, progress=step
            )
    if args.shards is None:
        from puppetcap.motiondb.storage import MotionDb

        db = MotionDb(target)
        motions, frames = len(db.records), db.total_frames
    else:
        sharded = ShardedDb(target)
        motions = sum(s.motions for s in sharded.shards)
        frames = sharded.total_frames
    sys.stdout.write(f"grew {target}: {motions} motions, {frames} frames\n")
    return 0
