"""Commands ``puppetcap info`` and ``puppetcap convert``.

``info FILE [--asf ASF] [--json] [--plot OUT.png]`` summarises a motion file: joints,
frames, frame rate, duration, the bounding box of all joints and end sites over all
frames (file units and metres) and, for BVH, the channel layout.
``convert IN (.bvh|.amc) [--asf ASF] -o OUT.bvh [--fps N]`` writes BVH, resampling with
slerp when ``--fps`` is given. A BVH converted without ``--fps`` is written back with its
own channels and values unchanged.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rich.console import Console
from rich.table import Table

from puppetcap.errors import PuppetcapError

if TYPE_CHECKING:
    from puppetcap.formats.bvh import BvhFile
    from puppetcap.skeleton.model import Motion

#: Decimal places of converted or resampled channel values (degrees, file units).
DEFAULT_PRECISION = 6


def register(commands: argparse._SubParsersAction, groups: object) -> None:
    """Add ``info`` and ``convert`` to the ``puppetcap`` command line."""
    info = commands.add_parser(
        "info",
        help="summarise a motion file (.bvh, .amc)",
        description="Joints, frames, frame rate, duration and bounding box of a motion file.",
    )
    info.add_argument("file", metavar="FILE", type=Path, help="a .bvh or .amc file")
    _add_common(info)
    info.add_argument("--json", action="store_true", help="print the summary as JSON")
    info.add_argument(
        "--plot",
        metavar="OUT.png",
        type=Path,
        default=None,
        help="also write a PNG of joint trajectories (height over time, top view)",
    )
    info.set_defaults(handler=run_info)

    convert = commands.add_parser(
        "convert",
        help="convert a motion file to BVH, optionally resampled",
        description="Convert a .bvh or .amc file to BVH; --fps resamples (slerp).",
    )
    convert.add_argument("input", metavar="IN", type=Path, help="a .bvh or .amc file")
    _add_common(convert)
    convert.add_argument(
        "-o", "--output", metavar="OUT.bvh", type=Path, required=True, help="BVH file to write"
    )
    convert.add_argument(
        "--fps", type=float, default=None, help="resample to this frame rate (frames/s)"
    )
    convert.add_argument(
        "--precision",
        type=int,
        default=None,
        help="decimal places of the channel values (default: 6 when converting or "
        "resampling; a BVH copied without --fps keeps its values exactly)",
    )
    convert.add_argument(
        "--rotation-order",
        default="ZYX",
        help="Euler order of every joint when the input is not BVH (default ZYX, as CMU BVH)",
    )
    convert.set_defaults(handler=run_convert)


def _add_common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--asf", metavar="ASF", type=Path, default=None, help="skeleton of an AMC file"
    )
    parser.add_argument(
        "--metres-per-unit",
        type=float,
        default=None,
        help="length unit of a BVH file in metres (default: guessed from the skeleton's size)",
    )


def _check_unit(value: float | None) -> None:
    if value is not None and not value > 0:
        raise PuppetcapError(
            f"expected a positive --metres-per-unit, found {value}", token="--metres-per-unit"
        )


def _channel_summary(bvh: BvhFile) -> list[dict[str, Any]]:
    layouts = Counter(joint.channels for joint in bvh.joints)
    return [
        {"channels": list(channels), "joints": count}
        for channels, count in sorted(layouts.items(), key=lambda item: -item[1])
    ]


def summarise(
    path: Path,
    motion: Motion,
    bvh: BvhFile | None,
) -> dict[str, Any]:
    """Return the facts ``puppetcap info`` shows, as a JSON-ready dict.

    Parameters
    ----------
    path : Path
    motion : Motion
    bvh : BvhFile or None
        The file as read, for BVH input (gives the channel layout).

    Returns
    -------
    dict
        Keys ``file, format, joints, joint_names, end_sites, frames, fps, frame_time_s,
        duration_s, metres_per_unit, bbox_min_units, bbox_max_units, bbox_min_m,
        bbox_max_m, size_m`` and, for BVH, ``channels`` and ``n_channels``.
    """
    import numpy as np

    from puppetcap.skeleton.kinematics import end_site_positions, forward_kinematics

    pose = forward_kinematics(motion)
    points = [pose.positions.reshape(-1, 3)]
    points += [p.reshape(-1, 3) for p in end_site_positions(motion, pose).values()]
    everything = np.concatenate(points, axis=0)
    unit = motion.skeleton.metres_per_unit
    if len(everything):
        lo, hi = everything.min(axis=0), everything.max(axis=0)
    else:
        lo = hi = np.zeros(3)
    summary: dict[str, Any] = {
        "file": str(path),
        "format": path.suffix.lower().lstrip("."),
        "joints": motion.skeleton.n_joints,
        "joint_names": list(motion.skeleton.names),
        "end_sites": len(motion.skeleton.end_sites),
        "frames": motion.n_frames,
        "fps": motion.fps,
        "frame_time_s": motion.frame_time,
        "duration_s": motion.duration,
        "metres_per_unit": unit,
        "bbox_min_units": lo.tolist(),
        "bbox_max_units": hi.tolist(),
        "bbox_min_m": (lo * unit).tolist(),
        "bbox_max_m": (hi * unit).tolist(),
        "size_m": ((hi - lo) * unit).tolist(),
    }
    if bvh is not None:
        summary["n_channels"] = bvh.n_channels
        summary["channels"] = _channel_summary(bvh)
    return summary


def _vector(values: list[float], digits: int) -> str:
    return "(" + ", ".join(f"{v:.{digits}f}" for v in values) + ")"


def _layout_text(channels: list[str]) -> str:
    """``["Xposition", "Zrotation", ...]`` as ``"position X, rotation Z..."`` in file order."""
    parts: list[str] = []
    for channel in channels:
        kind = channel[1:]
        if parts and parts[-1].startswith(kind):
            parts[-1] += channel[0]
        else:
            parts.append(f"{kind} {channel[0]}")
    return ", ".join(parts) if parts else "no channels"


def _print_summary(summary: dict[str, Any]) -> None:
    table = Table(title=summary["file"], show_header=False, title_justify="left")
    table.add_column("field", style="bold")
    table.add_column("value")
    table.add_row("format", summary["format"])
    table.add_row("joints", f"{summary['joints']} ({summary['end_sites']} end sites)")
    table.add_row("frames", str(summary["frames"]))
    table.add_row(
        "frame rate", f"{summary['fps']:.6g} fps (frame time {summary['frame_time_s']:.7g} s)"
    )
    table.add_row("duration", f"{summary['duration_s']:.3f} s")
    table.add_row("metres per unit", f"{summary['metres_per_unit']:.6g}")
    table.add_row(
        "bounding box (units)",
        f"{_vector(summary['bbox_min_units'], 3)} .. {_vector(summary['bbox_max_units'], 3)}",
    )
    table.add_row(
        "bounding box (m)",
        f"{_vector(summary['bbox_min_m'], 3)} .. {_vector(summary['bbox_max_m'], 3)}",
    )
    table.add_row("size (m)", _vector(summary["size_m"], 3))
    if "channels" in summary:
        layouts = "\n".join(
            f"{item['joints']} joints: {_layout_text(item['channels'])}"
            for item in summary["channels"]
        )
        table.add_row("channels", f"{summary['n_channels']} in all\n{layouts}")
    Console().print(table)


def _load(
    path: Path, asf: Path | None, metres_per_unit: float | None
) -> tuple[Motion, BvhFile | None]:
    from puppetcap.formats.bvh import read_bvh
    from puppetcap.formats.io import load_motion

    _check_unit(metres_per_unit)
    if path.suffix.lower() == ".bvh":
        if not path.is_file():
            return load_motion(path), None
        bvh = read_bvh(path)
        return bvh.to_motion(metres_per_unit), bvh
    return load_motion(path, asf=asf, metres_per_unit=metres_per_unit), None


def run_info(args: argparse.Namespace) -> int:
    """Run ``puppetcap info``."""
    motion, bvh = _load(args.file, args.asf, args.metres_per_unit)
    summary = summarise(args.file, motion, bvh)
    if args.plot is not None:
        from puppetcap.skeleton.plot import plot_trajectories

        plot_trajectories(motion, args.plot)
        summary["plot"] = str(args.plot)
    if args.json:
        sys.stdout.write(json.dumps(summary, indent=2) + "\n")
    else:
        _print_summary(summary)
        if args.plot is not None:
            Console().print(f"wrote {args.plot}")
    return 0


def run_convert(args: argparse.Namespace) -> int:
    """Run ``puppetcap convert``."""
    from puppetcap.formats.bvh_write import bvh_from_motion, write_bvh
    from puppetcap.formats.errors import FormatError
    from puppetcap.formats.io import WRITE_EXTENSIONS
    from puppetcap.skeleton.kinematics import resample

    output: Path = args.output
    if output.suffix.lower() not in WRITE_EXTENSIONS:
        raise FormatError(
            f"expected an output file ending in .bvh, found {output.suffix or '(none)'!r}",
            path=output,
            token=output.suffix,
        )
    if args.fps is not None and not args.fps > 0:
        raise PuppetcapError(f"expected a positive --fps, found {args.fps}", token="--fps")
    if args.precision is not None and args.precision < 0:
        raise PuppetcapError(
            f"expected --precision >= 0, found {args.precision}", token="--precision"
        )
    motion, bvh = _load(args.input, args.asf, args.metres_per_unit)
    precision: int | None = args.precision
    if bvh is not None and args.fps is None:
        result = bvh
    else:
        precision = DEFAULT_PRECISION if precision is None else precision
        if args.fps is not None:
            if motion.n_frames < 1:
                raise PuppetcapError(
                    "expected at least one frame to resample, found none", path=args.input
                )
            motion = resample(motion, args.fps)
        if bvh is not None:
            orders = [_full_order(joint.rotation_order) for joint in bvh.joints]
            result = bvh_from_motion(motion, orders)
        else:
            try:
                result = bvh_from_motion(motion, args.rotation_order)
            except ValueError as exc:
                raise PuppetcapError(
                    f"expected --rotation-order as a permutation of XYZ, "
                    f"found {args.rotation_order!r}",
                    token="--rotation-order",
                ) from exc
    write_bvh(output, result, precision=precision)
    Console(stderr=True).print(
        f"wrote {output}: {result.n_frames} frames at {result.fps:.6g} fps, "
        f"{len(result.joints)} joints, {result.n_channels} channels"
    )
    return 0


def _full_order(order: str) -> str:
    """Return a joint's rotation channel order completed to three axes (``""`` -> ``"XYZ"``)."""
    return order + "".join(axis for axis in "XYZ" if axis not in order)
