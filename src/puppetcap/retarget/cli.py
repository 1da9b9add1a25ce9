"""Command ``puppetcap retarget``: put a motion on a character model.

``retarget MOTION [--db DB] --to MODEL (.glb|.gltf|.bvh) -o OUT (.glb|.gltf|.bvh)
[--map MAP.yaml] [--timing TRACK.json] [--fps N] [--name NAME] [--no-ik]``

MOTION is a BVH/AMC file, or with ``--db`` a database motion id ``ID[:START-END]``.
A glTF output is the model with the motion added as a new animation (everything else in
the file kept); a BVH output holds the target's skeleton and the retargeted motion.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rich.console import Console
from rich.table import Table

from puppetcap.retarget.errors import RetargetError

OUTPUT_SUFFIXES = (".glb", ".gltf", ".bvh")


def register(commands: argparse._SubParsersAction, groups: object) -> None:
    """Add ``retarget`` to the ``puppetcap`` command line."""
    parser = commands.add_parser(
        "retarget",
        help="transfer a motion onto a character model (.glb/.gltf/.bvh)",
        description="Retarget a motion file or database motion onto a rigged character: "
        "automatic bone mapping, rest-pose-aware rotation transfer, root scaling and "
        "foot planting.",
    )
    parser.add_argument(
        "motion", metavar="MOTION", help="a .bvh/.amc file, or ID[:START-END] with --db"
    )
    parser.add_argument("--db", metavar="DB", default=None, help="motion database directory")
    parser.add_argument(
        "--asf", metavar="ASF", default=None, help="ASF skeleton for an .amc MOTION"
    )
    parser.add_argument(
        "--to",
        metavar="MODEL",
        type=Path,
        required=True,
        help="target character (.glb, .gltf or .bvh), or 'mannequin' (built in)",
    )
    parser.add_argument(
        "-o",
        "--output",
        metavar="OUT",
        type=Path,
        required=True,
        help="output file (.glb/.gltf: model with the animation added; .bvh)",
    )
    parser.add_argument(
        "--map",
        metavar="MAP.yaml",
        type=Path,
        default=None,
        help="bone mapping overrides (canonical_joint: bone name)",
    )
    parser.add_argument(
        "--timing",
        metavar="TRACK.json",
        type=Path,
        default=None,
        help="time-warp the motion to the tempo of a puppet track (DTW)",
    )
    parser.add_argument("--fps", type=float, default=None, help="output frame rate (frames/s)")
    parser.add_argument("--name", default=None, help="animation name in a glTF output")
    parser.add_argument("--no-ik", action="store_true", help="do not plant the feet")
    parser.set_defaults(handler=run_retarget)

    model = commands.add_parser("model", help="built-in characters")
    models = model.add_subparsers(dest="model_command", metavar="COMMAND", required=True)
    mannequin = models.add_parser(
        "mannequin",
        help="write the built-in mannequin character (.glb/.gltf)",
        description="A skinned, shaded humanoid made by puppetcap (T-pose, +Y up, facing "
        "+Z, metres), with segments sized from its skeleton; bone names any retarget maps.",
    )
    mannequin.add_argument("-o", "--output", type=Path, required=True, metavar="OUT.glb")
    mannequin.add_argument(
        "--height", type=float, default=1.75, help="standing height, metres (default 1.75)"
    )
    mannequin.set_defaults(handler=run_model_mannequin)


def run_model_mannequin(args: argparse.Namespace) -> int:
    """Run ``puppetcap model mannequin``."""
    from puppetcap.formats.gltf import write_gltf
    from puppetcap.retarget.mannequin import mannequin_document, mannequin_skeleton

    if args.output.suffix.lower() not in (".glb", ".gltf"):
        raise RetargetError(
            f"output must end in .glb or .gltf, got {args.output.name!r}",
            path=args.output,
            token=args.output.suffix,
        )
    man = mannequin_skeleton(args.height)
    write_gltf(mannequin_document(man, args.output), args.output)
    Console(file=sys.stdout).print(
        f"mannequin: {man.skeleton.n_joints} bones, {args.height:g} m -> {args.output}"
    )
    return 0


def run_retarget(args: argparse.Namespace) -> int:
    """Run ``puppetcap retarget``."""
    from puppetcap.formats.gltf import add_animation, write_gltf
    from puppetcap.formats.io import save_motion
    from puppetcap.retarget.bone_map import load_map_file
    from puppetcap.retarget.core import retarget
    from puppetcap.retarget.sources import frame_range_ok, load_source_motion, load_target
    from puppetcap.skeleton.kinematics import resample

    out_suffix = args.output.suffix.lower()
    if out_suffix not in OUTPUT_SUFFIXES:
        raise RetargetError(
            f"output must end in {', '.join(OUTPUT_SUFFIXES)}, got {args.output.name!r}",
            path=args.output,
            token=args.output.suffix,
        )
    if args.fps is not None and not args.fps > 0:
        raise RetargetError(f"--fps must be positive, got {args.fps}", token="--fps")
    target = load_target(args.to)
    if out_suffix in (".glb", ".gltf") and target.doc is None:
        raise RetargetError(
            "a glTF output needs a glTF target model (--to MODEL.glb)", path=args.to
        )
    source = frame_range_ok(load_source_motion(args.motion, args.db, args.asf))
    overrides = load_map_file(args.map) if args.map is not None else {"source": {}, "target": {}}
    timing_note = ""
    if args.timing is not None:
        from puppetcap.retarget.timewarp import warp_to_track

        warped = warp_to_track(source, args.timing)
        source = warped.motion
        timing_note = f"time-warped to {args.timing.name} ({warped.kernel})"
    if args.fps is not None:
        source = resample(source, args.fps)
    result = retarget(
        source,
        target.skeleton,
        source_overrides=overrides["source"],
        target_overrides=overrides["target"],
        plant=not args.no_ik,
        source_path=args.motion,
        target_path=args.to,
        map_path=args.map,
    )
    name = args.name or result.motion.name or "puppetcap"
    result.motion.name = name
    if out_suffix == ".bvh":
        save_motion(args.output, result.motion)
    else:
        model_doc = target.doc
        rig = target.rig
        if model_doc is None or rig is None:
            raise RetargetError("a glTF output needs a glTF target model", path=args.to)
        write_gltf(add_animation(model_doc, rig, result.motion, name), args.output)
    console = Console(file=sys.stdout)
    table = Table(title=f"retargeted {name} -> {args.output}", show_header=False)
    motion = result.motion
    table.add_row("frames", f"{motion.n_frames} at {motion.fps:.4g} fps ({motion.duration:.2f} s)")
    table.add_row("mapped joints", ", ".join(result.target_map))
    table.add_row(
        "scale", f"stride x{result.transfer.scale:.3f}, height x{result.transfer.height_scale:.3f}"
    )
    table.add_row(
        "foot contacts",
        f"left {result.contacts.left.mean():.0%}, "
        f"right {result.contacts.right.mean():.0%} of frames"
        + (" (not planted: --no-ik)" if args.no_ik else ""),
    )
    if timing_note:
        table.add_row("timing", timing_note)
    console.print(table)
    return 0
