"""``puppetcap rig ...`` commands: list and draw rigs, calibrate a rig from a track file."""

from __future__ import annotations

import argparse
import sys

from rich.console import Console
from rich.table import Table

from puppetcap.options import float_option, int_option


def register(commands: argparse._SubParsersAction, groups: object) -> None:
    """Add ``rig list``, ``rig show`` and ``rig calibrate`` to the shared ``rig`` group."""
    rig = groups.group("rig")  # type: ignore[attr-defined]
    listing = rig.add_parser("list", help="list the built-in rigs and their segments")
    listing.set_defaults(handler=_list)
    show = rig.add_parser("show", help="draw a rig's rest pose with its markers (PNG)")
    show.add_argument("rig", help="built-in rig name or rig YAML path")
    show.add_argument("-o", "--output", required=True, metavar="PNG", help="image to write")
    show.set_defaults(handler=_show)
    cal = rig.add_parser(
        "calibrate",
        help="estimate joint positions, bone lengths and marker placements from a capture",
        description=(
            "Calibrate a rig from a track file (written by `puppetcap track`): the first "
            "frames show the puppet held still in its rest pose (T-pose for humanoids), the "
            "rest show it moved through other poses. Writes a rig YAML file."
        ),
    )
    cal.add_argument("track", metavar="TRACK.json", help="track file with marker poses")
    cal.add_argument("--rig", default=None, help="nominal rig: built-in name or YAML path "
                     "(default: the rig named in the track file)")  # fmt: skip
    cal.add_argument("-o", "--output", required=True, metavar="RIG.yaml", help="output rig file")
    group = cal.add_mutually_exclusive_group()
    group.add_argument("--rest-seconds", type=float_option(0.0, 3600.0, low_open=True),
                       default=None, metavar="S",
                       help="length of the rest-pose part at the start (default 1 s)")  # fmt: skip
    group.add_argument("--rest-frames", type=int_option(1, 10**7), default=None, metavar="N",
                       help="number of rest-pose frames at the start")  # fmt: skip
    cal.add_argument("--name", default=None, help="name of the calibrated rig")
    cal.set_defaults(handler=_calibrate)


def _list(args: argparse.Namespace) -> int:
    from puppetcap.rig.model import builtin_rig_names, load_rig

    console = Console()
    for name in builtin_rig_names():
        rig = load_rig(name)
        table = Table(title=f"{name} ({rig.marker_dictionary})")
        for col in ("segment", "parent", "dof", "marker", "size mm", "length mm"):
            table.add_column(col)
        for seg in rig.segments:
            parent = "-" if seg.parent < 0 else rig.segments[seg.parent].name
            table.add_row(
                seg.name, parent, str(seg.dof), str(seg.marker_id),
                f"{seg.marker_size * 1e3:.0f}", f"{seg.length * 1e3:.0f}",
            )  # fmt: skip
        console.print(table)
    return 0


def _show(args: argparse.Namespace) -> int:
    from puppetcap.io_utils import check_output_suffix, prepare_output
    from puppetcap.rig.model import load_rig
    from puppetcap.rig.plot import plot_rig

    check_output_suffix(args.output, (".png",), "a PNG")
    prepare_output(args.output)
    plot_rig(load_rig(args.rig), args.output)
    return 0


def _calibrate(args: argparse.Namespace) -> int:
    import numpy as np

    from puppetcap.io_utils import check_output_suffix, prepare_output
    from puppetcap.pose.track import check_track_rig, read_track
    from puppetcap.rig.calibrate import calibrate_rig
    from puppetcap.rig.model import RigError, load_rig, save_rig
    from puppetcap.skeleton.rotations import matrix_angle

    check_output_suffix(args.output, (".yaml", ".yml"), "a rig file")
    prepare_output(args.output)
    track = read_track(args.track)
    rig = load_rig(args.rig if args.rig is not None else track.rig)
    if args.rig is not None:
        check_track_rig(track, args.track, rig, "--rig")
    if args.rest_frames is not None:
        n_rest = args.rest_frames
    else:
        seconds = 1.0 if args.rest_seconds is None else args.rest_seconds
        n_rest = max(1, round(seconds * track.fps))
    if track.n_frames == 0:
        raise RigError("expected at least one frame with markers, found none", path=args.track)
    cfm = np.full((track.n_frames, rig.n_segments, 4, 4), np.nan)
    for f, frame in enumerate(track.frames):
        for marker in frame.markers:
            s = rig.segment_of_marker(marker.marker_id)
            if s is not None:
                cfm[f, s] = marker.camera_from_marker
    report = calibrate_rig(rig, cfm, n_rest, name=args.name)
    save_rig(report.rig, args.output)
    console = Console(file=sys.stdout)
    table = Table(
        title=f"{report.rig.name}: {report.n_rest_frames} rest + {report.n_moved_frames} moved "
        f"frames -> {args.output}"
    )
    for col in ("segment", "joint moved mm", "length mm", "marker moved mm", "marker turned deg",
                "joint rms mm"):  # fmt: skip
        table.add_column(col, justify="right")
    for old, new, res in zip(rig.segments, report.rig.segments, report.joint_residual, strict=True):
        turned = np.degrees(
            matrix_angle(old.segment_from_marker[:3, :3], new.segment_from_marker[:3, :3])
        )
        marker_moved = new.segment_from_marker[:3, 3] - old.segment_from_marker[:3, 3]
        table.add_row(
            new.name,
            f"{np.linalg.norm(new.position - old.position) * 1e3:.1f}",
            f"{old.length * 1e3:.1f} -> {new.length * 1e3:.1f}",
            f"{np.linalg.norm(marker_moved) * 1e3:.1f}",
            f"{turned:.1f}",
            "-" if not np.isfinite(res) else f"{res * 1e3:.1f}",
        )
    console.print(table)
    return 0
