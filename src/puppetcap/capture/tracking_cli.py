"""``puppetcap track``: files or a live camera in, track JSON and preview video out."""

from __future__ import annotations

import argparse
import contextlib
from typing import Any

import cv2
from numpy.typing import NDArray
from rich.console import Console

from puppetcap.capture.camera import CameraModel
from puppetcap.capture.errors import CaptureError
from puppetcap.capture.overlay import draw_tracked_frame
from puppetcap.capture.trackfile import track_frame, write_tracked
from puppetcap.capture.tracking import MarkerTracker
from puppetcap.io_utils import check_output_suffix, prepare_output
from puppetcap.pose.track import TrackFrame
from puppetcap.progress import Progress
from puppetcap.rig.model import Rig, load_rig
from puppetcap.sim.video import FrameWriter, check_frame_output, read_frames, video_fps

_err = Console(stderr=True)

#: Live mode keys: space records one keyframe; holding "c" records continuous frames.
KEYFRAME_KEY = ord(" ")
CONTINUOUS_KEY = ord("c")
QUIT_KEYS = (ord("q"), 27)


def run_track(args: argparse.Namespace) -> int:
    """Run the ``track`` command (arguments already checked for VIDEO xor --camera)."""
    from puppetcap.capture.cli import camera_for

    check_output_suffix(args.output, (".json",), "a track file")
    prepare_output(args.output)
    if args.preview is not None:
        check_frame_output(args.preview)
    rig = load_rig(args.rig)
    if args.camera is not None:
        return _track_live(args, rig)
    fps = video_fps(args.video)
    frames = read_frames(args.video)
    first = next(frames, None)
    if first is None:
        raise CaptureError("no frames", path=args.video)
    height, width = first.shape[:2]
    # the default-camera notice comes with the summary: bad input stays one line
    camera = camera_for(args.calib, width, height, quiet=True)
    tracker = MarkerTracker(
        rig, camera, smooth=not args.keyframes, fps=fps, use_prior=not args.keyframes
    )
    results: list[TrackFrame] = []
    preview = FrameWriter(args.preview, fps) if args.preview is not None else None
    with Progress(console=_err, transient=True) as progress:
        task = progress.add_task("tracking", total=None)
        if preview is not None:
            preview.__enter__()
        try:
            image: NDArray[Any] | None = first
            while image is not None:
                frame = tracker.process(image)
                results.append(track_frame(frame, frame.index / fps))
                if preview is not None:
                    drawn = image.copy()
                    draw_tracked_frame(drawn, rig, camera, frame)
                    preview.write(drawn)
                progress.advance(task)
                image = next(frames, None)
        except BaseException as exc:
            if preview is not None:
                preview.__exit__(type(exc), exc, exc.__traceback__)
            raise
        if preview is not None:
            preview.__exit__(None, None, None)
    write_tracked(args.output, rig, camera, fps, results)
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
    from puppetcap.capture.cli import camera_for

    capture = cv2.VideoCapture(args.camera)
    if not capture.isOpened():
        raise CaptureError(f"cannot open camera {args.camera}", token=f"--camera {args.camera}")
    try:
        ok, image = capture.read()
        if not ok:
            raise CaptureError(
                f"camera {args.camera} gives no frames", token=f"--camera {args.camera}"
            )
        height, width = image.shape[:2]
        camera: CameraModel = camera_for(args.calib, width, height)
        fps = capture.get(cv2.CAP_PROP_FPS) or 30.0
        tracker = MarkerTracker(rig, camera, smooth=True, fps=fps)
        keyframer = MarkerTracker(rig, camera, smooth=False, use_prior=False)
        results: list[TrackFrame] = []
        _err.print("live: space = record keyframe, hold c = record continuous, q = quit")
        while ok:
            frame = tracker.process(image)
            drawn = image.copy()
            draw_tracked_frame(drawn, rig, camera, frame)
            try:
                cv2.imshow("puppetcap track", drawn)
                key = cv2.waitKey(1) & 0xFF
            except cv2.error:
                raise CaptureError(
                    "live mode needs a display (this OpenCV build has no GUI); record a video "
                    "and track the file instead",
                    token="--camera",
                ) from None
            if key in QUIT_KEYS:
                break
            if key == KEYFRAME_KEY:
                results.append(track_frame(keyframer.process(image), frame.index / fps))
            elif key == CONTINUOUS_KEY:
                results.append(track_frame(frame, frame.index / fps))
            ok, image = capture.read()
    finally:
        capture.release()
        with contextlib.suppress(cv2.error):
            cv2.destroyAllWindows()
    write_tracked(args.output, rig, camera, fps, results)
    _err.print(f"{len(results)} recorded frames -> {args.output}")
    return 0
