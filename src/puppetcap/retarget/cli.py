"""Command ``puppetcap retarget``: put a motion on a character model.

``retarget MOTION [--db DB] --to MODEL (.glb|.gltf|.bvh) -o OUT (.glb|.gltf|.bvh|.fbx)
[--map MAP.yaml] [--timing TRACK.json] [--fps N] [--name NAME] [--no-ik]
[--keep-animations]``

MOTION is a BVH/AMC file, or with ``--db`` a database motion id ``ID[:START-END]``.
A glTF output is the model with the motion as its first and only animation (named after
the source and frames; ``--keep-animations`` keeps the model's own clips after it),
posed at the motion's first frame; an FBX output is that file written by Blender's own
exporter (the ``fbx`` extra); a BVH output holds the target's skeleton and the motion.
See :mod:`puppetcap.retarget.export`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rich.console import Console
from rich.table import Table

from puppetcap.options import float_option
from puppetcap.retarget.errors import RetargetError

OUTPUT_SUFFIXES = (".glb", ".gltf", ".bvh", ".fbx")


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
        help="output file (.glb/.gltf: the model with the motion as its animation; "
        ".fbx: the same through Blender, needs puppetcap[fbx]; .bvh)",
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
    parser.add_argument(
        "--fps",
        type=float_option(0.0, 1000.0, low_open=True),
        default=None,
        help="output frame rate (frames/s, up to 1000)",
    )
    parser.add_argument(
        "--name",
        default=None,
        help="animation name in a glTF/FBX output (default: source and frames, e.g. 10_01:0-300)",
    )
    parser.add_argument(
        "--keep-animations",
        action="store_true",
        help="keep the model's own animations after the motion (glTF/FBX output)",
    )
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
    from puppetcap.retarget.bone_map import load_map_file
    from puppetcap.retarget.core import retarget
    from puppetcap.retarget.export import write_export
    from puppetcap.retarget.sources import frame_range_ok, load_source_motion, load_target
    from puppetcap.skeleton.kinematics import resample

    out_suffix = args.output.suffix.lower()
    if out_suffix not in OUTPUT_SUFFIXES:
        raise RetargetError(
            f"output must end in {', '.join(OUTPUT_SUFFIXES)}, got {args.output.name!r}",
            path=args.output,
            token=args.output.suffix,
        )
    if out_suffix == ".fbx":
        from puppetcap.retarget.fbx import INSTALL_HINT, find_bpy_python

        if find_bpy_python() is None:
            raise RetargetError(INSTALL_HINT, path=args.output, token=".fbx")
    from puppetcap.io_utils import prepare_output

    prepare_output(args.output)
    target = load_target(args.to)
    if out_suffix != ".bvh" and target.doc is None:
        raise RetargetError(
            f"a {out_suffix} output needs a glTF target model (--to MODEL.glb)", path=args.to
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
    with Console(file=sys.stderr).status(
        "Blender is writing the FBX" if out_suffix == ".fbx" else f"writing {args.output.name}"
    ):
        write_export(
            args.output, target, result.motion, name=name, keep_animations=args.keep_animations
        )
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
    if out_suffix != ".bvh" and target.doc is not None:
        old = len(target.doc.gltf.get("animations", []))
        kept = f", then the model's {old} own" if args.keep_animations and old else ""
        table.add_row("animation", f"{name}: the first{kept or ' and only'}")
    console.print(table)
    return 0
