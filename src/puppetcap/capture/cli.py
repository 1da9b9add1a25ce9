"""Commands ``markers``, ``calibrate-camera``, ``detect``, ``track`` and ``eval tracking``.

``detect IMAGE --dict NAME [--calib camera.yaml --marker-size METRES] [--detector NAME]
[--json]`` lists the markers in one image (id, corners; with a calibration and size also
pose, reprojection error, and whether the two pose solutions are ``ambiguous`` with both
candidates' errors: :mod:`puppetcap.capture.single`) and with ``--overlay OUT.png`` draws
them. ``track (VIDEO | --camera N) --rig RIG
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
from puppetcap.options import float_option, int_option

if TYPE_CHECKING:
    from puppetcap.capture.camera import CameraModel

_err = Console(stderr=True)

#: Largest ``--upsample`` of ``detect``.
MAX_UPSAMPLE = 8
#: Bytes marker detection takes per pixel of the (enlarged) image: grey copies, thresholded
#: scales, contours; estimated before allocating.
DETECT_BYTES_PER_PIXEL = 24
#: Image suffixes OpenCV writes (``--overlay``).
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")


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
        type=float_option(0.0, 10.0, low_open=True),
        metavar="METRES",
        help="side of the black square, metres (for poses)",
    )
    detect.add_argument(
        "--upsample",
        type=int_option(1, MAX_UPSAMPLE),
        default=None,
        metavar="N",
        help=f"detect on the image enlarged N times, 1 to {MAX_UPSAMPLE} "
        "(default: by width and detector, up to 3)",
    )
    detect.add_argument(
        "--detector",
        default="auto",
        choices=("auto", "opencv", "apriltag3", "apriltag3-raw", "both"),
        help="marker finder: the AprilTag 3 library (apriltag3), OpenCV's contours "
        "(opencv), the library's corners unrefined (apriltag3-raw), or the library plus "
        "what only OpenCV finds (both); auto (default): both for AprilTag dictionaries, "
        "opencv for the others",
    )
    detect.add_argument(
        "--no-template",
        action="store_true",
        help="keep the detector's corners (default: align each marker's pattern to the image)",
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

    from puppetcap.capture.dictionaries import dictionary_constant
    from puppetcap.capture.marker_pose import estimate_marker_pose
    from puppetcap.capture.overlay import draw_detections
    from puppetcap.capture.single import detect_markers, resolve_detector_name
    from puppetcap.io_utils import check_output_suffix, prepare_output
    from puppetcap.native import native_stderr_silenced
    from puppetcap.options import check_allocation
    from puppetcap.textio import check_input_file

    dictionary_constant(args.dictionary)
    resolve_detector_name(args.detector, args.dictionary)
    check_input_file(args.image, "an image (PNG, JPEG, ...)")
    if args.overlay is not None:
        check_output_suffix(args.overlay, IMAGE_SUFFIXES, "an --overlay image")
        prepare_output(args.overlay)
    try:
        with native_stderr_silenced():
            image = cv2.imread(str(args.image), cv2.IMREAD_COLOR)
    except cv2.error:
        image = None
    if image is None:
        raise CaptureError("cannot be read as an image (expected PNG, JPEG, ...)", path=args.image)
    if (args.calib is None) != (args.marker_size is None) and args.calib is not None:
        raise CaptureError(
            "--calib needs --marker-size METRES to compute poses", token="--marker-size"
        )
    height, width = image.shape[:2]
    check_allocation(
        width * height * (args.upsample or 3) ** 2 * DETECT_BYTES_PER_PIXEL,
        f"--upsample {args.upsample or 3} of a {width}x{height} image",
        token="--upsample",
    )
    detections = detect_markers(
        image,
        args.dictionary,
        detector=args.detector,
        upsample=args.upsample,
        template=not args.no_template,
    )
    camera = None
    if args.marker_size is not None:
        camera = camera_for(args.calib, width, height, quiet=args.json)
    rows = []
    for det in detections:
        row: dict[str, Any] = {"id": det.marker_id, "corners": np.round(det.corners, 3).tolist()}
        if camera is not None:
            estimate = estimate_marker_pose(det.corners, camera, args.marker_size)
            pose = estimate.pose
            row["rotation"] = np.round(pose.camera_from_marker[:3, :3], 7).tolist()
            row["translation"] = np.round(pose.camera_from_marker[:3, 3], 6).tolist()
            row["reprojection_error"] = round(pose.reprojection_error, 4)
            row["ambiguous"] = estimate.ambiguous
            row["candidates"] = [
                {
                    "rotation": np.round(c.camera_from_marker[:3, :3], 7).tolist(),
                    "translation": np.round(c.camera_from_marker[:3, 3], 6).tolist(),
                    "reprojection_error": round(c.reprojection_error, 4),
                }
                for c in estimate.candidates
            ]
        rows.append(row)
    if args.overlay is not None:
        from puppetcap.io_utils import atomic_path

        drawn = image.copy()
        draw_detections(drawn, detections)
        with atomic_path(args.overlay, IMAGE_SUFFIXES, what="an --overlay image") as tmp:
            if not cv2.imwrite(str(tmp), drawn):
                raise CaptureError("cannot write the overlay image", path=args.overlay)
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
        table.add_column("other solution (px)", justify="right")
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
                f"{row['candidates'][1]['reprojection_error']:.2f}"
                + (" ambiguous" if row["ambiguous"] else ""),
            ]
        table.add_row(*cells)
    out.print(table)
    return 0
