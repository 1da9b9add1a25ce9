"""``puppetcap track`` and ``puppetcap rig calibrate``.

``track``: a video file or a live camera in, a track file and a preview video out, through
:class:`puppetcap.pipeline.PuppetPipeline`. Two videos (or ``--camera 0,1``) with a
two-camera calibration (``calibrate-camera --images DIR0 DIR1``) are tracked together:
frames paired by timestamp (:func:`puppetcap.pipeline.frames.pair_streams`), both
cameras' markers fused per segment in camera 0's frame; the track file holds camera 0's
markers, the fused angles and states, and both cameras in its ``camera`` object.
``rig calibrate``: a rig from a track file.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rich.console import Console
from rich.table import Table

from puppetcap.options import float_option, int_option
from puppetcap.pipeline.errors import PipelineError
from puppetcap.progress import Progress

if TYPE_CHECKING:
    from puppetcap.capture.camera import CameraModel
    from puppetcap.commands import CommandGroups
    from puppetcap.pose.trackfile import TrackFrame
    from puppetcap.rig.model import Rig

_err = Console(stderr=True)

#: Live mode keys: space records one keyframe; holding "c" records continuous frames.
KEYFRAME_KEY = ord(" ")
CONTINUOUS_KEY = ord("c")
QUIT_KEYS = (ord("q"), 27)


#: A marker pose farther than this from the camera (metres) is not a real observation.
MAX_MARKER_DISTANCE_M = 1e3


def register(commands: argparse._SubParsersAction, groups: CommandGroups) -> None:
    """Add ``track`` and ``rig calibrate``."""
    track = commands.add_parser(
        "track",
        help="track a rig's markers in a video or live camera",
        description="Per frame marker observations and joint angles with states.",
    )
    track.add_argument(
        "video",
        type=Path,
        nargs="*",
        metavar="VIDEO",
        help="a video file (.mp4, .y4m, ...) or a directory of PNG frames; two for two "
        "cameras (needs a two-camera --calib)",
    )
    track.add_argument(
        "--camera",
        type=_camera_indices,
        metavar="N[,M]",
        help="live camera index instead (two, e.g. 0,1, for two cameras)",
    )
    track.add_argument("--rig", required=True, help="rig name or YAML file")
    track.add_argument("--calib", type=Path, metavar="camera.yaml")
    track.add_argument("-o", "--output", type=Path, required=True, metavar="TRACK.json")
    track.add_argument(
        "--preview",
        type=Path,
        metavar="OUT.mp4",
        help="video with markers, axes and skeleton drawn",
    )
    track.add_argument(
        "--keyframes",
        action="store_true",
        help="treat every frame as a keyframe (no smoothing, no prior)",
    )
    track.add_argument(
        "--no-rig-refinement",
        dest="rig_refinement",
        action="store_false",
        help="keep each marker's own pose instead of holding a frame's poses to the rig's "
        "joints (record a `rig calibrate` capture of an uncalibrated puppet this way)",
    )
    track.set_defaults(handler=_track)

    rig = groups.group("rig")
    cal = rig.add_parser(
        "calibrate",
        help="estimate joint positions, bone lengths and marker placements from a capture",
        description=(
            "Calibrate a rig from a track file (written by `puppetcap track`): the first "
            "frames show the puppet held still in its rest pose (T-pose for humanoids), the "
            "rest show it moved through other poses. Joint centres come from the marker "
            "poses, then (when the track file has the markers' corners and the camera, as "
            "`puppetcap track` writes them) the whole puppet is fitted to the corners. "
            "Writes a rig YAML file."
        ),
    )
    cal.add_argument("track", metavar="TRACK.json", help="track file with marker poses")
    cal.add_argument("--rig", default=None, help="nominal rig: built-in name or YAML path "
                     "(default: the rig named in the track file)")  # fmt: skip
    cal.add_argument("-o", "--output", required=True, metavar="RIG.yaml", help="output rig file")
    group = cal.add_mutually_exclusive_group()
    group.add_argument("--rest-seconds", type=float_option(0.0, 3600.0, low_open=True),
                       default=None, metavar="S",
                       help="length of the rest-pose part at the start, by the frames' times "
                       "(default: until the puppet moves, as the studio splits it)")  # fmt: skip
    group.add_argument("--rest-frames", type=int_option(1, 10**7), default=None, metavar="N",
                       help="number of rest-pose frames at the start")  # fmt: skip
    cal.add_argument("--name", default=None, help="name of the calibrated rig")
    cal.add_argument("--pivots-only", action="store_true",
                     help="no fit on the marker corners (joint centres from poses)")  # fmt: skip
    cal.set_defaults(handler=_calibrate)


def _camera_indices(text: str) -> tuple[int, ...]:
    """``--camera N`` or ``N,M``: camera indices 0-999, one or two."""
    parse = int_option(0, 999)
    parts = text.split(",")
    if not 1 <= len(parts) <= 2:
        raise argparse.ArgumentTypeError(f"expected N or N,M (one or two cameras), got {text!r}")
    return tuple(parse(part.strip()) for part in parts)


def _track(args: argparse.Namespace) -> int:
    videos = list(args.video or [])
    if bool(videos) == (args.camera is not None):
        raise PipelineError("give either a VIDEO or --camera N (one of them)", token="VIDEO")
    if len(videos) > 2:
        raise PipelineError(
            f"expected one video or two (two cameras), got {len(videos)}", token="VIDEO"
        )
    args.video = videos[0] if videos else None
    args.second_video = videos[1] if len(videos) == 2 else None
    cameras = len(videos) if videos else len(args.camera)
    if cameras == 2 and args.calib is None:
        raise PipelineError(
            "two cameras need their two-camera calibration: --calib from "
            "`puppetcap calibrate-camera --images DIR0 DIR1 -o stereo.yaml`",
            token="--calib",
        )
    return run_track(args)


def _more_cameras(
    args: argparse.Namespace, width: int, height: int
) -> tuple[tuple[CameraModel, Any], ...]:
    """Return the second camera and its pose in camera 0's frame, from the stereo ``--calib``."""
    from puppetcap.capture.camera import load_stereo

    _, second, camera0_from_camera1 = load_stereo(args.calib)
    if second.width * height != second.height * width:
        raise PipelineError(
            f"the second camera's calibration is for {second.width}x{second.height}, its "
            f"images are {width}x{height}",
            path=args.calib,
        )
    return ((second.for_size(width, height), camera0_from_camera1),)


def run_track(args: argparse.Namespace) -> int:
    """Run the ``track`` command (arguments already checked for VIDEO xor --camera)."""
    from puppetcap.capture.cli import camera_for
    from puppetcap.io_utils import check_output_suffix, prepare_output
    from puppetcap.pipeline.frames import (
        PuppetPipeline,
        pair_streams,
        track_file_frame,
        write_track_file,
    )
    from puppetcap.pipeline.overlay import draw_puppet_frame
    from puppetcap.rig.model import load_rig
    from puppetcap.video import FrameWriter, check_frame_output, read_frames, video_fps

    check_output_suffix(args.output, (".json",), "a track file")
    prepare_output(args.output)
    if args.preview is not None:
        check_frame_output(args.preview)
    rig = load_rig(args.rig)
    if args.camera is not None:
        return _track_live(args, rig)
    fps = video_fps(args.video)
    frames: Any = read_frames(args.video)
    second_video = getattr(args, "second_video", None)
    more: tuple[tuple[CameraModel, Any], ...] = ()
    if second_video is not None:
        second_frames = read_frames(second_video)
        second_first = next(second_frames, None)
        if second_first is None:
            raise PipelineError("no frames", path=second_video)
        more = _more_cameras(args, second_first.shape[1], second_first.shape[0])
        frames = pair_streams(
            frames,
            fps,
            itertools.chain([second_first], second_frames),
            video_fps(second_video),
        )
    first = next(frames, None)
    if first is None:
        raise PipelineError("no frames" if not more else "no frames to pair", path=args.video)
    images = first if more else (first,)
    height, width = images[0].shape[:2]
    # the default-camera notice comes with the summary: bad input stays one line
    camera = camera_for(args.calib, width, height, quiet=True)
    pipeline = PuppetPipeline(
        rig,
        camera,
        smooth=not args.keyframes,
        fps=fps,
        use_prior=not args.keyframes,
        more_cameras=more,
        rig_refinement=args.rig_refinement,
    )
    results: list[TrackFrame] = []
    preview = FrameWriter(args.preview, fps) if args.preview is not None else None
    with Progress(console=_err, transient=True) as progress:
        task = progress.add_task("tracking", total=None)
        if preview is not None:
            preview.__enter__()
        try:
            image: Any = first
            while image is not None:
                group = image if more else (image,)
                frame = pipeline.process(*group)
                results.append(track_file_frame(frame, frame.index / fps))
                if preview is not None:
                    drawn = group[0].copy()
                    draw_puppet_frame(drawn, rig, camera, frame)
                    preview.write(drawn)
                progress.advance(task)
                image = next(frames, None)
        except BaseException as exc:
            if preview is not None:
                preview.__exit__(type(exc), exc, exc.__traceback__)
            raise
        if preview is not None:
            preview.__exit__(None, None, None)
    write_track_file(args.output, rig, camera, fps, results, more)
    seen = sum(len(r.markers) for r in results)
    if args.calib is None:
        camera_for(None, width, height)
    _err.print(
        f"{len(results)} frames, {seen / max(len(results), 1):.1f} markers per frame "
        f"-> {args.output}"
    )
    return 0


def _track_live(args: argparse.Namespace, rig: Rig) -> int:
    """Live camera: overlay in a window; space = keyframe, hold c = continuous, q = quit."""
    import cv2

    from puppetcap.capture.cli import camera_for
    from puppetcap.pipeline.frames import PuppetPipeline, track_file_frame, write_track_file
    from puppetcap.pipeline.overlay import draw_puppet_frame

    captures = []
    try:
        for index in args.camera:
            capture = cv2.VideoCapture(index)
            captures.append(capture)
            if not capture.isOpened():
                raise PipelineError(f"cannot open camera {index}", token=f"--camera {index}")
        grabbed = [capture.read() for capture in captures]
        for index, (ok, _) in zip(args.camera, grabbed, strict=True):
            if not ok:
                raise PipelineError(f"camera {index} gives no frames", token=f"--camera {index}")
        images = [image for _, image in grabbed]
        height, width = images[0].shape[:2]
        camera: CameraModel = camera_for(args.calib, width, height)
        more = (
            _more_cameras(args, images[1].shape[1], images[1].shape[0]) if len(images) == 2 else ()
        )
        fps = captures[0].get(cv2.CAP_PROP_FPS) or 30.0
        pipeline = PuppetPipeline(
            rig, camera, smooth=True, fps=fps, more_cameras=more,
            rig_refinement=args.rig_refinement,
        )  # fmt: skip
        keyframer = PuppetPipeline(
            rig, camera, smooth=False, use_prior=False, more_cameras=more,
            rig_refinement=args.rig_refinement,
        )  # fmt: skip
        results: list[TrackFrame] = []
        _err.print("live: space = record keyframe, hold c = record continuous, q = quit")
        ok = True
        while ok:
            frame = pipeline.process(*images)
            drawn = images[0].copy()
            draw_puppet_frame(drawn, rig, camera, frame)
            try:
                cv2.imshow("puppetcap track", drawn)
                key = cv2.waitKey(1) & 0xFF
            except cv2.error:
                raise PipelineError(
                    "live mode needs a display (this OpenCV build has no GUI); record a video "
                    "and track the file instead",
                    token="--camera",
                ) from None
            if key in QUIT_KEYS:
                break
            if key == KEYFRAME_KEY:
                results.append(track_file_frame(keyframer.process(*images), frame.index / fps))
            elif key == CONTINUOUS_KEY:
                results.append(track_file_frame(frame, frame.index / fps))
            # the cameras are read one after the other: their frames are the nearest pair
            grabbed = [capture.read() for capture in captures]
            ok = all(g[0] for g in grabbed)
            images = [image for _, image in grabbed]
    finally:
        for capture in captures:
            capture.release()
        with contextlib.suppress(cv2.error):
            cv2.destroyAllWindows()
    write_track_file(args.output, rig, camera, fps, results, more)
    _err.print(f"{len(results)} recorded frames -> {args.output}")
    return 0


def _calibrate(args: argparse.Namespace) -> int:
    import numpy as np

    from puppetcap.capture.camera import camera_from_dict
    from puppetcap.capture.rig_bundle import bundle_calibrate
    from puppetcap.io_utils import check_output_suffix, prepare_output
    from puppetcap.pose.trackfile import check_track_rig, read_track
    from puppetcap.rig.calibrate import calibrate_rig, recording_progress
    from puppetcap.rig.errors import RigError
    from puppetcap.rig.model import load_rig, save_rig
    from puppetcap.skeleton.rotations import matrix_angle

    check_output_suffix(args.output, (".yaml", ".yml"), "a rig file")
    prepare_output(args.output)
    track = read_track(args.track)
    rig = load_rig(args.rig if args.rig is not None else track.rig)
    if args.rig is not None:
        check_track_rig(track, args.track, rig, "--rig")
    if track.n_frames == 0:
        raise RigError("expected at least one frame with markers, found none", path=args.track)
    # primaries in segment order, then the extra markers (Rig.markers order)
    row_of = {marker_id: k for k, marker_id in enumerate(rig.all_marker_ids)}
    every = np.full((track.n_frames, rig.n_markers, 4, 4), np.nan)
    for f, frame in enumerate(track.frames):
        for marker in frame.markers:
            k = row_of.get(marker.marker_id)
            if k is not None:
                if not np.all(np.abs(marker.camera_from_marker[:3, 3]) < MAX_MARKER_DISTANCE_M):
                    raise RigError(
                        f"frame {f}, marker {marker.marker_id}: translation "
                        f"{marker.camera_from_marker[:3, 3].tolist()} m, expected a position "
                        f"within {MAX_MARKER_DISTANCE_M:g} m of the camera",
                        path=args.track,
                    )
                every[f, k] = marker.camera_from_marker
    corners = np.full((track.n_frames, rig.n_segments, 4, 2), np.nan)
    for f, frame in enumerate(track.frames):
        for marker in frame.markers:
            k = row_of.get(marker.marker_id)
            if k is not None and k < rig.n_segments and marker.corners is not None:
                corners[f, k] = marker.corners
    cfm = every[:, : rig.n_segments]
    times = np.array([frame.t for frame in track.frames])
    if args.rest_frames is not None:
        n_rest = args.rest_frames
    elif args.rest_seconds is not None:
        n_rest = max(1, int(np.searchsorted(times, times[0] + args.rest_seconds)))
    else:
        # the studio's split: the rest pose lasts until the puppet moves
        n_rest = max(
            1, recording_progress(cfm, times, [s.parent for s in rig.segments]).n_rest_frames
        )
    report = calibrate_rig(
        rig, cfm, n_rest, name=args.name, extra_camera_from_marker=every[:, rig.n_segments :]
    )
    fitted = report.rig
    corner_note = "joint centres from marker poses"
    with_corners = np.all(np.isfinite(corners), axis=(2, 3))
    if args.pivots_only:
        corner_note += " (--pivots-only)"
    elif track.camera is None or not np.any(with_corners):
        corner_note += " (the track file has no marker corners or no camera: no corner fit)"
    elif report.n_moved_frames > 0:
        camera = camera_from_dict(track.camera, str(args.track))
        bundle = bundle_calibrate(rig, report, camera, corners, cfm, n_rest, name=args.name)
        fitted = bundle.rig
        corner_note = (
            f"fitted to the marker corners: RMS {bundle.rms_px:.2f} px over {bundle.n_views} "
            f"views ({bundle.n_outlier_views} left out)"
        )
    save_rig(fitted, args.output)
    console = Console(file=sys.stdout)
    table = Table(
        title=f"{fitted.name}: {report.n_rest_frames} rest + {report.n_moved_frames} moved "
        f"frames -> {args.output}",
        caption=corner_note,
    )
    for col in ("segment", "joint moved mm", "length mm", "marker moved mm", "marker turned deg",
                "joint rms mm"):  # fmt: skip
        table.add_column(col, justify="right")
    for old, new, res in zip(rig.segments, fitted.segments, report.joint_residual, strict=True):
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
    if rig.multi_face:
        extra = Table(title="extra markers: placement on their segments")
        for col in ("marker", "segment", "views", "moved mm", "turned deg", "spread deg"):
            extra.add_column(col, justify="right")
        for k, (s, old_marker) in enumerate(rig.markers[rig.n_segments :]):
            new_marker = fitted.marker(old_marker.marker_id)
            if new_marker is None:
                continue
            old_pose, new_pose = old_marker.segment_from_marker, new_marker.segment_from_marker
            extra.add_row(
                str(old_marker.marker_id),
                rig.segments[s].name,
                str(int(report.extra_views[k])),
                f"{np.linalg.norm(new_pose[:3, 3] - old_pose[:3, 3]) * 1e3:.1f}",
                f"{np.degrees(matrix_angle(old_pose[:3, :3], new_pose[:3, :3])):.1f}",
                "-"
                if not np.isfinite(report.extra_residual[k])
                else f"{np.degrees(report.extra_residual[k]):.2f}",
            )
        console.print(extra)
        if report.extra_unseen:
            _err.print(
                "[yellow]never seen with their segment's primary marker (placement kept): "
                f"{', '.join(map(str, report.extra_unseen))}[/yellow]"
            )
    return 0
