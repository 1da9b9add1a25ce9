"""Command ``puppetcap simulate``: render the puppet performing a motion, with ground truth.

``simulate MOTION (.bvh|.amc) --rig RIG -o OUT (.mp4|.y4m|DIR of PNG) [--size 640x480]
[--fps N] [--occlude SEGMENTS | --occlude-random N] [--seed N] [--ground-truth GT.json]
[--keyframes N] [--frames N]``.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import Progress

from puppetcap.sim.errors import SimError

_err = Console(stderr=True)


def register(commands: argparse._SubParsersAction, groups: Any) -> None:
    """Add ``simulate``."""
    sim = commands.add_parser(
        "simulate",
        help="render the marker puppet performing a motion (virtual studio)",
        description="Render the rig's puppet posed from a motion, seen by a simulated webcam.",
    )
    sim.add_argument("motion", type=Path, metavar="MOTION", help=".bvh or .amc file")
    sim.add_argument("--rig", default="humanoid-10", help="rig name or YAML (default humanoid-10)")
    sim.add_argument(
        "-o",
        "--output",
        type=Path,
        required=True,
        metavar="OUT",
        help=".mp4, .y4m, or a directory for PNG frames",
    )
    sim.add_argument("--size", default="640x480", metavar="WxH")
    sim.add_argument("--fps", type=float, default=30.0)
    hide = sim.add_mutually_exclusive_group()
    hide.add_argument(
        "--occlude",
        metavar="SEGMENTS",
        help="comma-separated segment names whose markers are covered",
    )
    hide.add_argument(
        "--occlude-random",
        type=int,
        default=0,
        metavar="N",
        help="cover N random markers (changed every second / keyframe)",
    )
    sim.add_argument("--seed", type=int, default=0)
    sim.add_argument("--ground-truth", type=Path, metavar="GT.json")
    sim.add_argument(
        "--keyframes",
        type=int,
        default=0,
        metavar="N",
        help="render N still poses sampled from the motion instead of a video",
    )
    sim.add_argument(
        "--frames",
        type=int,
        default=0,
        metavar="N",
        help="render at most N frames (default: the whole motion)",
    )
    sim.set_defaults(handler=_simulate)


def parse_size(text: str) -> tuple[int, int]:
    """``"640x480"`` -> (640, 480); even sizes only (for 4:2:0 video)."""
    match = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not match:
        raise SimError(
            f"--size: expected WIDTHxHEIGHT such as 640x480, got {text!r}", token="--size"
        )
    width, height = int(match.group(1)), int(match.group(2))
    if width < 64 or height < 64 or width % 2 or height % 2:
        raise SimError(
            f"--size: width and height must be even and at least 64, got {text!r}", token="--size"
        )
    return width, height


def _simulate(args: argparse.Namespace) -> int:
    from puppetcap.formats.io import load_motion
    from puppetcap.rig.model import load_rig
    from puppetcap.sim.studio import Studio, StudioSettings, save_ground_truth
    from puppetcap.video import FrameWriter

    width, height = parse_size(args.size)
    if not args.fps > 0:
        raise SimError(f"--fps must be positive, got {args.fps}", token="--fps")
    if args.keyframes < 0 or args.frames < 0 or args.occlude_random < 0:
        raise SimError("--keyframes, --frames and --occlude-random must not be negative")
    rig = load_rig(args.rig)
    hidden: tuple[int, ...] = ()
    if args.occlude:
        names = [n.strip() for n in args.occlude.split(",") if n.strip()]
        unknown = [n for n in names if n not in rig.names]
        if unknown:
            raise SimError(
                f"--occlude: no segment {unknown[0]!r} in rig {rig.name} "
                f"(segments: {', '.join(rig.names)})",
                token=unknown[0],
            )
        hidden = tuple(rig.index(n) for n in names)
    if args.occlude_random > rig.n_segments:
        raise SimError(
            f"--occlude-random: the rig has only {rig.n_segments} markers", token="--occlude-random"
        )
    motion = load_motion(args.motion).slice_frames(1)
    if args.frames:
        motion = motion.slice_frames(0, round(args.frames * motion.fps / args.fps) + 1)
    settings = StudioSettings(width=width, height=height, fps=args.fps, seed=args.seed)
    studio = Studio(
        rig,
        motion,
        settings,
        hidden_segments=hidden,
        random_hidden=args.occlude_random,
        keyframes=args.keyframes,
        max_frames=args.frames,
    )
    n = studio.n_frames
    fps = 1.0 if args.keyframes and args.output.suffix.lower() in (".mp4", ".y4m") else args.fps
    with Progress(console=_err, transient=True) as progress, FrameWriter(args.output, fps) as out:
        task = progress.add_task("rendering", total=n)
        for frame, _ in studio.frames():
            out.write(frame)
            progress.advance(task)
    truth = studio.ground_truth
    if args.ground_truth is not None and truth is not None:
        save_ground_truth(truth, args.ground_truth)
    _err.print(f"{n} frames {width}x{height} -> {args.output}")
    return 0
