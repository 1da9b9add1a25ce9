"""Command ``puppetcap render``: offscreen previews of characters and motions.

``render (OUT.glb | MOTION.bvh | ID --db DB) -o PREVIEW (.mp4|.gif|.png) [--size WxH]
[--animation NAME] [--sheet N] [--fps N]``

A glTF input is drawn as its skinned character playing one of its animations (default the
last one, which is the one ``puppetcap retarget`` adds); a BVH/AMC file or a database
motion is drawn as shaded bones. A ``.png`` gets the middle frame, or with ``--sheet N`` a
contact sheet of N frames.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

if TYPE_CHECKING:
    from puppetcap.render.preview import Subject

_SIZE = re.compile(r"^(\d+)[xX](\d+)$")


def register(commands: argparse._SubParsersAction, groups: object) -> None:
    """Add ``render`` to the ``puppetcap`` command line."""
    parser = commands.add_parser(
        "render",
        help="render a preview (.mp4/.gif/.png) of a character or motion",
        description="Offscreen software rendering with ground grid, shadows and a camera "
        "that follows the character; works without a GPU or display.",
    )
    parser.add_argument(
        "input",
        metavar="INPUT",
        help="a .glb/.gltf model, a .bvh/.amc file, or a motion id with --db",
    )
    parser.add_argument("--db", metavar="DB", default=None, help="motion database directory")
    parser.add_argument(
        "-o",
        "--output",
        metavar="PREVIEW",
        type=Path,
        required=True,
        help="output .mp4, .gif or .png",
    )
    parser.add_argument("--size", default="640x480", help="frame size WxH (default 640x480)")
    parser.add_argument(
        "--animation",
        default=None,
        help="animation name or index in a glTF input (default: the last)",
    )
    parser.add_argument(
        "--sheet", type=int, default=0, help="for .png: a contact sheet of this many frames"
    )
    parser.add_argument(
        "--fps",
        type=float,
        default=None,
        help="frame rate of a .gif/.mp4 (default: the motion's, at most 30)",
    )
    parser.set_defaults(handler=run_render)


def parse_size(text: str) -> tuple[int, int]:
    """``"640x480"`` -> (640, 480).

    Raises
    ------
    RenderError
        If the text is not WxH with both between 16 and 8192.
    """
    from puppetcap.render.errors import RenderError

    match = _SIZE.match(text.strip())
    if not match:
        raise RenderError(f"--size: expected WxH such as 640x480, got {text!r}", token="--size")
    width, height = int(match.group(1)), int(match.group(2))
    if not (16 <= width <= 8192 and 16 <= height <= 8192):
        raise RenderError(
            f"--size: each side must be 16 to 8192 pixels, got {text}", token="--size"
        )
    return width, height


def load_subject(input_: str, db: str | None, animation: str | None) -> Subject:
    """Return what to draw for the INPUT argument."""
    from puppetcap.formats.gltf import load_gltf_skeleton, read_animation
    from puppetcap.render.preview import character_subject, skeleton_subject
    from puppetcap.retarget.sources import MODEL_SUFFIXES, load_source_motion

    path = Path(input_)
    if db is None and path.suffix.lower() in MODEL_SUFFIXES:
        doc, rig = load_gltf_skeleton(path)
        motion = read_animation(doc, rig, animation)
        return character_subject(doc, rig, motion)
    return skeleton_subject(load_source_motion(input_, db))


def run_render(args: argparse.Namespace) -> int:
    """Run ``puppetcap render``."""
    from puppetcap.render.errors import RenderError
    from puppetcap.render.preview import OUTPUT_SUFFIXES, write_preview

    size = parse_size(args.size)
    if args.output.suffix.lower() not in OUTPUT_SUFFIXES:
        raise RenderError(
            f"expected an output ending in {', '.join(OUTPUT_SUFFIXES)}, got {args.output.name!r}",
            path=args.output,
            token=args.output.suffix,
        )
    if args.sheet < 0:
        raise RenderError(f"--sheet must be >= 0, got {args.sheet}", token="--sheet")
    subject = load_subject(args.input, args.db, args.animation)
    console = Console(file=sys.stderr)
    with Progress(
        TextColumn("rendering"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total}"),
        TimeRemainingColumn(),
        console=console,
        transient=True,
    ) as progress:
        rate = args.fps or min(30.0, 1.0 / subject.frame_time)
        total = max(1, int((subject.n_frames - 1) * subject.frame_time * rate) + 1)
        task = progress.add_task("render", total=total)
        n = write_preview(
            args.output,
            subject,
            size,
            fps=args.fps,
            sheet=args.sheet,
            on_frame=lambda _frame: progress.advance(task),
        )
    Console(file=sys.stdout).print(f"wrote {args.output} ({n} frame(s), {size[0]}x{size[1]})")
    return 0
