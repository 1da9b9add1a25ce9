"""Commands ``markers`` (printable sheets) and ``calibrate-camera``."""

from __future__ import annotations

import argparse
import time
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rich.console import Console

from puppetcap.capture.errors import CaptureError
from puppetcap.options import int_option

if TYPE_CHECKING:
    from numpy.typing import NDArray

_err = Console(stderr=True)


def register(commands: argparse._SubParsersAction) -> None:
    """Add ``markers`` and ``calibrate-camera``."""
    markers = commands.add_parser(
        "markers",
        help="print a rig's markers or the ChArUco board (true-scale PDF)",
        description="A true-scale PDF of the rig's markers (labels, cut lines, scale bar), "
        "or with --charuco the camera calibration board.",
    )
    markers.add_argument("--rig", default="humanoid-10")
    markers.add_argument("--charuco", action="store_true", help="the calibration board instead")
    markers.add_argument("--paper", default="a4", choices=("a4", "letter"))
    markers.add_argument("-o", "--output", type=Path, required=True, metavar="OUT.pdf")
    markers.set_defaults(handler=_markers)

    calib = commands.add_parser(
        "calibrate-camera",
        help="calibrate a camera from ChArUco board views",
        description="Intrinsics from views of the board printed by `puppetcap markers --charuco`; "
        "writes OpenCV FileStorage YAML.",
    )
    source = calib.add_mutually_exclusive_group(required=True)
    source.add_argument("--camera", type=int_option(0, 999), metavar="N", help="live camera index")
    source.add_argument(
        "--images",
        type=Path,
        nargs="+",
        metavar="DIR",
        help="directory of images; two directories (the same moments, sorted by name, from "
        "two cameras) also calibrate the second camera's pose (stereo) into the same file",
    )
    source.add_argument("--video", type=Path, metavar="FILE", help="video file")
    calib.add_argument("-o", "--output", type=Path, required=True, metavar="camera.yaml")
    calib.add_argument(
        "--every",
        type=int_option(1, 10**6),
        default=10,
        metavar="N",
        help="video/camera: use every N-th frame (default 10)",
    )
    calib.add_argument(
        "--views",
        type=int_option(1, 1000),
        default=25,
        metavar="N",
        help="camera: number of views to grab (default 25)",
    )
    calib.set_defaults(handler=_calibrate)


def _markers(args: argparse.Namespace) -> int:
    from puppetcap.capture.sheets import charuco_page, marker_pages, save_pdf
    from puppetcap.io_utils import check_output_suffix, prepare_output

    check_output_suffix(args.output, (".pdf",), "a PDF")
    prepare_output(args.output)
    if args.charuco:
        fig, _ = charuco_page(args.paper)
        save_pdf([fig], args.output)
        _err.print(f"ChArUco board ({args.paper}) -> {args.output}; print at 100 % scale")
        return 0
    from puppetcap.rig.model import load_rig

    rig = load_rig(args.rig)
    pages = marker_pages(rig, args.paper)
    save_pdf(pages, args.output)
    _err.print(
        f"{rig.n_markers} markers on {len(pages)} page(s) ({args.paper}) -> {args.output}; "
        "print at 100 % scale and check the 100 mm bar"
    )
    return 0


def _image_files(directory: Path) -> Iterator[NDArray[Any]]:
    import cv2

    from puppetcap.native import native_stderr_silenced

    if directory.is_file():
        raise CaptureError("is a file; expected a folder of board images", path=directory)
    if not directory.is_dir():
        raise CaptureError("no such folder (expected a folder of board images)", path=directory)
    files = sorted(
        p
        for p in directory.iterdir()
        if p.suffix.lower() in (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
    )
    if not files:
        raise CaptureError("no images (.png, .jpg, ...) in the directory", path=directory)
    for file in files:
        with native_stderr_silenced():
            image = cv2.imread(str(file), cv2.IMREAD_GRAYSCALE)
        if image is None:
            raise CaptureError("cannot be read as an image", path=file)
        yield image


def _video_frames(path: Path, every: int) -> Iterator[NDArray[Any]]:
    from puppetcap.video import read_frames

    for k, frame in enumerate(read_frames(path)):
        if k % max(every, 1) == 0:
            yield frame


def _camera_frames(index: int, every: int, views: int) -> Iterator[NDArray[Any]]:
    import cv2

    capture = cv2.VideoCapture(index)
    if not capture.isOpened():
        raise CaptureError(f"cannot open camera {index}", token=f"--camera {index}")
    _err.print(f"grabbing {views} views, one every {every} frames: move and tilt the board")
    try:
        grabbed, k = 0, 0
        while grabbed < views:
            ok, frame = capture.read()
            if not ok:
                raise CaptureError(f"camera {index} stopped giving frames")
            if k % max(every, 1) == 0:
                grabbed += 1
                yield frame
            k += 1
            time.sleep(0.0)
    finally:
        capture.release()


def _calibrate(args: argparse.Namespace) -> int:
    from puppetcap.capture.calibration import calibrate_from_images
    from puppetcap.capture.camera import save_camera
    from puppetcap.io_utils import prepare_output

    prepare_output(args.output)

    if args.images is not None and len(args.images) > 2:
        raise CaptureError(
            f"--images: expected one folder or two (two cameras), got {len(args.images)}",
            token="--images",
        )
    if args.images is not None and len(args.images) == 2:
        return _calibrate_stereo(args)
    if args.images is not None:
        frames = _image_files(args.images[0])
    elif args.video is not None:
        frames = _video_frames(args.video, args.every)
    else:
        frames = _camera_frames(args.camera, args.every, args.views)
    result = calibrate_from_images(frames)
    save_camera(result.camera, args.output)
    fx, fy = result.camera.focal_length
    cx, cy = result.camera.principal_point
    Console().print(
        f"calibrated from {result.views_used}/{result.views_total} views: "
        f"RMS reprojection error {result.rms_px:.3f} px, fx {fx:.1f} fy {fy:.1f} px, "
        f"principal point ({cx:.1f}, {cy:.1f}), max tilt {result.max_tilt_deg:.0f} deg "
        f"-> {args.output}"
    )
    return 0


def _calibrate_stereo(args: argparse.Namespace) -> int:
    import numpy as np

    from puppetcap.capture.calibration import calibrate_stereo
    from puppetcap.capture.camera import save_stereo

    result = calibrate_stereo(_image_files(args.images[0]), _image_files(args.images[1]))
    save_stereo(
        result.first.camera,
        result.second.camera,
        result.camera1_from_camera0,
        args.output,
        result.rms_px,
    )
    baseline = float(np.linalg.norm(result.camera1_from_camera0[:3, 3]))
    turn = float(
        np.degrees(
            np.arccos(np.clip((np.trace(result.camera1_from_camera0[:3, :3]) - 1) / 2, -1, 1))
        )
    )
    Console().print(
        f"two cameras: RMS {result.first.rms_px:.3f} / {result.second.rms_px:.3f} px each, "
        f"stereo {result.rms_px:.3f} px from {result.pairs_used} common views; second camera "
        f"{baseline * 100:.1f} cm away, turned {turn:.0f} deg -> {args.output}"
    )
    return 0
