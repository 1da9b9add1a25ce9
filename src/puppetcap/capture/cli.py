"""Commands ``markers``, ``calibrate-camera``, ``detect``, ``track`` and ``eval tracking``.

``detect IMAGE --dict NAME [--calib camera.yaml --marker-size METRES] [--json]`` lists the
markers in one image (id, corners; with a calibration and size also pose and reprojection
error) and with ``--overlay OUT.png`` draws them. ``track (VIDEO | --camera N) --rig RIG
[--calib camera.yaml] -o TRACK.json [--preview OUT.mp4]`` tracks the rig's markers and
solves joint angles per frame. ``eval tracking`` scores tracking on virtual-studio renders.
``markers`` prints true-scale marker sheets and the ChArUco board; ``calibrate-camera``
calibrates from views of that board.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rich.console import Console
from rich.table import Table

from puppetcap.capture.errors import CaptureError

if TYPE_CHECKING:
    from puppetcap.capture.camera import CameraModel

_err = Console(stderr=True)


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def register(commands: argparse._SubParsersAction, groups: Any) -> None:
    """Add the capture commands to the ``puppetcap`` command line."""
    detect = commands.add_parser(
        "detect",
        help="find square markers in an image",
        description="Markers in one image: id, sub-pixel corners, and pose with a calibration.",
    )
    detect.add_argument("image", type=Path, metavar="IMAGE")
    detect.add_argument(
        "--dict",
        dest="dictionary",
        required=True,
        metavar="NAME",
        help="OpenCV dictionary name: 4x4_50, 6x6_250, apriltag_36h11, ...",
    )
    detect.add_argument(
        "--calib",
        type=Path,
        metavar="camera.yaml",
        help="OpenCV FileStorage calibration (for poses)",
    )
    detect.add_argument(
        "--marker-size",
        type=_positive_float,
        metavar="METRES",
        help="side of the black square, metres (for poses)",
    )
    detect.add_argument(
        "--upsample",
        type=int,
        default=None,
        metavar="N",
        help="detect on the image enlarged N times (default: 2 below 1000 px wide)",
    )
    detect.add_argument("--json", action="store_true", help="print a JSON list")
    detect.add_argument("--overlay", type=Path, metavar="OUT.png", help="draw the detections")
    detect.set_defaults(handler=_detect)

    from puppetcap.capture import cli_print

    cli_print.register(commands)


def camera_for(calib: Path | None, width: int, height: int, *, quiet: bool = False) -> CameraModel:
    """Return the calibration from ``calib`` (rescaled to the frame size) or the default."""
    from puppetcap.capture.camera import default_camera, load_camera

    if calib is not None:
        camera = load_camera(calib)
        if camera.width * height != camera.height * width:
            raise CaptureError(
                f"calibration is for {camera.width}x{camera.height}, images are {width}x{height} "
                "(different aspect ratio)",
                path=calib,
            )
        return camera.for_size(width, height)
    camera = default_camera(width, height)
    if not quiet:
        _err.print(
            f"[yellow]no --calib: using default intrinsics for {width}x{height} "
            f"(focal length {camera.focal_length[0]:.0f} px = image width, no distortion); "
            "poses are approximate[/yellow]"
        )
    return camera


def _detect(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np

    from puppetcap.capture.detect import MarkerDetector
    from puppetcap.capture.dictionaries import dictionary_constant
    from puppetcap.capture.ippe import marker_pose_candidates
    from puppetcap.capture.overlay import draw_detections

    dictionary_constant(args.dictionary)
    if not args.image.is_file():
        raise FileNotFoundError(2, "No such file", str(args.image))
    image = cv2.imread(str(args.image), cv2.IMREAD_COLOR)
    if image is None:
        raise CaptureError("cannot be read as an image (expected PNG, JPEG, ...)", path=args.image)
    if (args.calib is None) != (args.marker_size is None) and args.calib is not None:
        raise CaptureError(
            "--calib needs --marker-size METRES to compute poses", token="--marker-size"
        )
    height, width = image.shape[:2]
    upsample = args.upsample if args.upsample is not None else (2 if width < 1000 else 1)
    detections = MarkerDetector(args.dictionary, upsample=upsample).detect(image)
    camera = None
    if args.marker_size is not None:
        camera = camera_for(args.calib, width, height, quiet=args.json)
    rows = []
    for det in detections:
        row: dict[str, Any] = {"id": det.marker_id, "corners": np.round(det.corners, 3).tolist()}
        if camera is not None:
            pose = marker_pose_candidates(det.corners, camera, args.marker_size)[0]
            row["rotation"] = np.round(pose.camera_from_marker[:3, :3], 7).tolist()
            row["translation"] = np.round(pose.camera_from_marker[:3, 3], 6).tolist()
            row["reprojection_error"] = round(pose.reprojection_error, 4)
        rows.append(row)
    if args.overlay is not None:
        from puppetcap.io_utils import atomic_path

        drawn = image.copy()
        draw_detections(drawn, detections)
        with atomic_path(args.overlay) as tmp:
            cv2.imwrite(str(tmp), drawn)
    if args.json:
        sys.stdout.write(json.dumps(rows) + "\n")
        return 0
    out = Console()
    table = Table(title=f"{len(rows)} markers in {args.image.name} ({args.dictionary})")
    table.add_column("id", justify="right")
    table.add_column("centre (px)")
    table.add_column("side (px)", justify="right")
    if camera is not None:
        table.add_column("distance (m)", justify="right")
        table.add_column("reproj (px)", justify="right")
    for det, row in zip(detections, rows, strict=True):
        cells = [
            str(det.marker_id),
            f"{det.centre[0]:.1f}, {det.centre[1]:.1f}",
            f"{det.side_px:.1f}",
        ]
        if camera is not None:
            cells += [
                f"{np.linalg.norm(row['translation']):.3f}",
                f"{row['reprojection_error']:.2f}",
            ]
        table.add_row(*cells)
    out.print(table)
    return 0
