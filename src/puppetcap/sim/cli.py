"""Commands ``puppetcap simulate`` and ``rig preview`` (the virtual studio's pictures).

``simulate``: render the puppet performing a motion, with ground truth.

``simulate MOTION (.bvh|.amc) --rig RIG -o OUT (.mp4|.y4m|DIR of PNG) [--size 640x480]
[--fps N] [--occlude SEGMENTS | --occlude-random N] [--seed N] [--ground-truth GT.json]
[--keyframes N] [--frames N]``.

``rig preview RIG -o OUT.png [--size 800x600] [--yaw DEG] [--pitch DEG] [--zoom-out F]
[--no-labels]``: the rig's puppet in its rest pose, each marker labelled with its id,
segment and printed size (where each marker goes; ``rig show`` draws the bones instead).
"""

from __future__ import annotations

import argparse
import contextlib
from pathlib import Path
from typing import Any

from rich.console import Console

from puppetcap.options import (
    check_allocation,
    float_option,
    int_option,
    seed_option,
)
from puppetcap.options import parse_size as parse_checked_size
from puppetcap.progress import Progress
from puppetcap.sim.errors import SimError

#: Highest ``--fps`` (frames per second).
MAX_FPS = 240.0
#: Largest ``--size`` side (pixels).
MAX_SIDE = 4096
#: Bytes the studio takes per pixel of a frame while rendering (colour, depth, mask,
#: supersampling), estimated before allocating.
STUDIO_BYTES_PER_PIXEL = 96

_err = Console(stderr=True)


def register(commands: argparse._SubParsersAction, groups: Any) -> None:
    """Add ``simulate`` and ``rig preview``."""
    preview = groups.group("rig").add_parser(
        "preview",
        help="render the rig's puppet with each marker labelled (virtual studio, PNG)",
        description="The rig's puppet in its rest pose, filmed by the virtual studio; each "
        "marker labelled with its id, segment and printed size.",
    )
    preview.add_argument("rig", help="built-in rig name or rig YAML path")
    preview.add_argument("-o", "--output", type=Path, required=True, metavar="PNG")
    preview.add_argument("--size", default="800x600", metavar="WxH", help="even sides, 64 to 4096")
    preview.add_argument(
        "--yaw", type=float_option(-180.0, 180.0), default=0.0, metavar="DEG",
        help="turn the camera about the puppet (degrees, 0 = facing its front)",
    )  # fmt: skip
    preview.add_argument(
        "--pitch", type=float_option(-80.0, 80.0), default=0.0, metavar="DEG",
        help="raise the camera above the puppet (degrees)",
    )  # fmt: skip
    preview.add_argument(
        "--zoom-out", type=float_option(1.0, 10.0), default=1.25, metavar="F",
        help="camera distance as a multiple of the tightest framing (default 1.25)",
    )  # fmt: skip
    preview.add_argument("--no-labels", action="store_true", help="the picture only")
    preview.set_defaults(handler=_preview)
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
    sim.add_argument("--size", default="640x480", metavar="WxH", help="even sides, 64 to 4096")
    sim.add_argument(
        "--fps", type=float_option(0.0, MAX_FPS, low_open=True), default=30.0, help="up to 240"
    )
    hide = sim.add_mutually_exclusive_group()
    hide.add_argument(
        "--occlude",
        metavar="SEGMENTS",
        help="comma-separated segment names whose markers are covered",
    )
    hide.add_argument(
        "--occlude-random",
        type=int_option(0, 1000),
        default=0,
        metavar="N",
        help="cover N random markers (changed every second / keyframe)",
    )
    sim.add_argument("--seed", type=seed_option, default=0)
    sim.add_argument("--ground-truth", type=Path, metavar="GT.json")
    sim.add_argument(
        "--keyframes",
        type=int_option(0, 100000),
        default=0,
        metavar="N",
        help="render N still poses sampled from the motion instead of a video "
        "(at most the motion's frames)",
    )
    sim.add_argument(
        "--frames",
        type=int_option(0, 10**7),
        default=0,
        metavar="N",
        help="render at most N frames (default: the whole motion)",
    )
    sim.add_argument(
        "--second-camera",
        metavar="AZ[,EL]",
        default=None,
        help="film with a second camera too: the first turned AZ degrees round the puppet "
        "(positive: towards its left) and EL degrees up (default 0); needs --second-output",
    )
    sim.add_argument("--second-output", type=Path, metavar="OUT2", help="the second camera's video")
    sim.add_argument(
        "--second-ground-truth", type=Path, metavar="GT2.json", help="the second camera's truth"
    )
    sim.add_argument(
        "--stereo-calib",
        type=Path,
        metavar="stereo.yaml",
        help="write both cameras' true intrinsics and relative pose (OpenCV YAML, as "
        "`calibrate-camera --images DIR0 DIR1` does) for `track OUT OUT2 --calib`",
    )
    sim.set_defaults(handler=_simulate)


def _second_camera(text: str | None) -> tuple[float, float] | None:
    if text is None:
        return None
    parts = text.split(",")
    check = float_option(-180.0, 180.0)
    if len(parts) > 2:
        raise SimError(f"--second-camera: expected AZ or AZ,EL in degrees, got {text!r}")
    try:
        values = [check(v.strip()) for v in parts]
    except argparse.ArgumentTypeError as exc:
        raise SimError(f"--second-camera: {exc}", token=text) from None
    return values[0], values[1] if len(values) == 2 else 0.0


def parse_size(text: str) -> tuple[int, int]:
    """``"640x480"`` -> (640, 480); even sides from 64 to :data:`MAX_SIDE` (4:2:0 video)."""
    return parse_checked_size(text, "--size", 64, MAX_SIDE, even=True)


def _simulate(args: argparse.Namespace) -> int:
    import numpy as np

    from puppetcap.formats.io import load_motion, require_frames
    from puppetcap.io_utils import check_output_suffix, prepare_output
    from puppetcap.rig.model import load_rig
    from puppetcap.sim.studio import Studio, StudioSettings, save_ground_truth
    from puppetcap.video import FrameWriter, check_frame_output

    width, height = parse_size(args.size)
    second = _second_camera(args.second_camera)
    extras = (args.second_output, args.second_ground_truth, args.stereo_calib)
    if second is None and any(e is not None for e in extras):
        raise SimError(
            "--second-output, --second-ground-truth and --stereo-calib need --second-camera",
            token="--second-camera",
        )
    if second is not None and args.second_output is None:
        raise SimError("--second-camera needs --second-output OUT2", token="--second-output")
    if second is not None:
        check_frame_output(args.second_output)
        if args.second_ground_truth is not None:
            check_output_suffix(args.second_ground_truth, (".json",), "--second-ground-truth")
            prepare_output(args.second_ground_truth)
        if args.stereo_calib is not None:
            check_output_suffix(args.stereo_calib, (".yaml", ".yml", ".xml"), "--stereo-calib")
            prepare_output(args.stereo_calib)
    check_allocation(
        width * height * STUDIO_BYTES_PER_PIXEL, f"--size {width}x{height}: a studio frame"
    )
    check_frame_output(args.output)
    if args.ground_truth is not None:
        check_output_suffix(args.ground_truth, (".json",), "--ground-truth")
        prepare_output(args.ground_truth)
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
    motion = require_frames(load_motion(args.motion), args.motion, 2, "to simulate").slice_frames(1)
    if args.keyframes > motion.n_frames:
        raise SimError(
            f"--keyframes: expected at most the motion's {motion.n_frames} frames, "
            f"found {args.keyframes}",
            path=args.motion,
            token="--keyframes",
        )
    if args.frames:
        motion = motion.slice_frames(0, round(args.frames * motion.fps / args.fps) + 1)
    settings = StudioSettings(
        width=width,
        height=height,
        fps=args.fps,
        seed=args.seed,
        second_camera_deg=None if second is None else second[0],
        second_camera_elevation_deg=0.0 if second is None else second[1],
    )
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
    with contextlib.ExitStack() as stack:
        progress = stack.enter_context(Progress(console=_err, transient=True))
        outputs = [stack.enter_context(FrameWriter(args.output, fps))]
        if second is not None:
            outputs.append(stack.enter_context(FrameWriter(args.second_output, fps)))
        task = progress.add_task("rendering", total=n)
        for images, _ in studio.multi_frames():
            for out, frame in zip(outputs, images, strict=True):
                out.write(frame)
            progress.advance(task)
    truths = studio.ground_truths
    if args.ground_truth is not None and truths:
        save_ground_truth(truths[0], args.ground_truth)
    if second is not None and args.second_ground_truth is not None and len(truths) > 1:
        save_ground_truth(truths[1], args.second_ground_truth)
    if second is not None and args.stereo_calib is not None:
        from puppetcap.capture.camera import save_stereo

        camera1_from_camera0 = studio.cameras_from_world[1] @ np.linalg.inv(
            studio.camera_from_world
        )
        save_stereo(studio.camera, studio.camera, camera1_from_camera0, args.stereo_calib)
    _err.print(f"{n} frames {width}x{height} -> {args.output}")
    return 0


def _preview(args: argparse.Namespace) -> int:
    import cv2

    from puppetcap.io_utils import atomic_path, check_output_suffix, prepare_output
    from puppetcap.rig.model import load_rig
    from puppetcap.sim.preview import render_rig_preview

    width, height = parse_size(args.size)
    check_allocation(
        width * height * STUDIO_BYTES_PER_PIXEL * 3, f"--size {width}x{height}: a preview"
    )
    check_output_suffix(args.output, (".png",), "a PNG")
    prepare_output(args.output)
    rig = load_rig(args.rig)
    image = render_rig_preview(
        rig,
        width=width,
        height=height,
        yaw_deg=args.yaw,
        pitch_deg=args.pitch,
        zoom_out=args.zoom_out,
        labels=not args.no_labels,
    )
    with atomic_path(args.output, (".png",), what="a PNG") as tmp:
        cv2.imwrite(str(tmp), image)
    _err.print(f"{rig.name}: {width}x{height} preview -> {args.output}")
    return 0
