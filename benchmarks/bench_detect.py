"""Single-marker detection and pose side by side: puppetcap, the AprilTag 3 library, plain OpenCV.

All detectors see the same images:

- rendered: one 65 mm AprilTag 36h11 (id 3) on a printed sheet, 640x480, 60 deg horizontal
  field of view, a lens with distortion (k1 -0.1, k2 0.03), turned about its vertical (y)
  and horizontal (x) axis from -80 to +80 deg (from face-on, i.e. from the line of sight)
  in 5 deg steps, at three placements (0.25 m, 0.35 m, 0.45 m: 145, 100 and 80 px a side
  face-on; off-centre and rolled), :func:`puppetcap.sim.marker_scene.render_marker`;
  ``clean``: stored as they are (8 bits), the true intrinsics given; ``webcam``: through
  :class:`puppetcap.sim.webcam.Webcam` (defocus, camera shake, vignetting, auto-exposure,
  white balance, light-dependent noise, JPEG 75, rolling shutter with the marker turning at
  up to 40 deg/s, motion blur over a 10 ms exposure) and the intrinsics of a calibration
  with residual error (focal 0.5 %, principal point 2 px, k1 0.01; the same for all
  detectors);
- real: the shared NASA Swarmathon photos (47 reference tags, the AprilTag 3 library's own
  corners; no intrinsics, so no pose).

Detectors:

- ``puppetcap``: what ``puppetcap detect IMAGE --calib --marker-size`` does (its default
  detector and pose, :func:`puppetcap.capture.single.detect_with_poses`);
- ``pc opencv``, ``pc apriltag3``, ``pc apriltag3 raw``: puppetcap with ``--detector
  opencv`` (OpenCV contours, AprilTag quad fit on crops, edge fit), ``--detector
  apriltag3`` (the library's quads, puppetcap's edge fit) and the library's corners with
  puppetcap's pose;
- ``AprilTag 3``: ``pupil_apriltags.Detector(families="tag36h11")`` with its default
  settings and its own pose (``estimate_tag_pose``, pinhole intrinsics: it has no
  distortion model);
- ``plain OpenCV``: ``cv2.aruco.ArucoDetector`` (default parameters, ``CORNER_REFINE_SUBPIX``)
  and ``cv2.solvePnP(..., SOLVEPNP_IPPE_SQUARE)`` with the distortion.

Per detector: views found (id right, corners within 5 px of the truth), found up to 75 deg,
false detections (any other), corner error (mean distance to the true corners, median),
rotation error median and p95 (absolute: angle between estimated and true rotation;
pairwise, as the issue measures the real series: for every pair of found views of one
sweep, the angle of the relative rotation against the difference of the true angles) and
ms per image (one thread). Targets (issue 15): with webcam effects puppetcap's median and
p95 at most AprilTag 3's, every view up to 75 deg found, no false detections.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from puppetcap.capture.apriltag3 import corners_from_library, library_detector
from puppetcap.capture.camera import CameraModel
from puppetcap.capture.single import detect_with_poses
from puppetcap.paths import resolve_data_dir
from puppetcap.render.lens import distort_image
from puppetcap.sim.marker_scene import marker_sheet, render_marker, true_corners, view_pose
from puppetcap.sim.webcam import Webcam, WebcamSettings, rolling_shutter

SIZE = 0.065
MARKER_ID = 3
DICTIONARY = "apriltag_36h11"
ANGLES_DEG = np.arange(-80, 81, 5)
PLACEMENTS = (
    (0.25, -0.3, (-0.03, 0.02)),
    (0.35, 0.0, (0.01, -0.005)),
    (0.45, 0.35, (0.06, 0.035)),
)
FPS = 30.0
EXPOSURE_S = 0.010
MAX_SPEED = np.radians(40.0)
#: The AprilTag library's tag frame (with its corner order) -> puppetcap's marker frame.
APRILTAG_TO_MARKER = np.diag([-1.0, 1.0, -1.0])

Detection = tuple[int, np.ndarray, np.ndarray | None]


def _camera() -> CameraModel:
    width, height = 640, 480
    f = 0.5 * width / np.tan(np.radians(30.0))
    matrix = np.array([[f, 0.0, 319.5], [0.0, f, 239.5], [0.0, 0.0, 1.0]])
    return CameraModel(matrix, np.array([-0.1, 0.03, 0.0, 0.0, 0.0]), width, height)


@dataclass
class View:
    image: np.ndarray
    corners: np.ndarray
    rotation: np.ndarray
    angle_deg: float
    sweep: tuple[str, int]


@dataclass(frozen=True)
class _Placement:
    axis: str
    distance: float
    roll: float
    offset: tuple[float, float]

    def pose(self, angle: float) -> np.ndarray:
        return view_pose(self.axis, angle, self.distance, roll=self.roll, offset=self.offset)


def _render_view(
    camera: CameraModel,
    webcam: Webcam,
    place: _Placement,
    angle: float,
    speed: float,
    light: float,
    moving: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """One frame (BGR) and the true ``camera_from_marker`` it shows."""
    sheet = marker_sheet(DICTIONARY, MARKER_ID)
    if not moving:
        pose = place.pose(angle)
        return webcam.capture(render_marker(camera, pose, SIZE, sheet, light=light)), pose
    readout = webcam.settings.readout / FPS

    def render_at(t: float, start: int, stop: int) -> np.ndarray:
        instants = t + np.linspace(-EXPOSURE_S, 0.0, 3)
        images = [
            render_marker(
                camera,
                place.pose(angle + speed * float(u)),
                SIZE,
                sheet,
                light=light,
                distort=False,
                rows=(start, stop),
            )
            for u in instants
        ]
        return np.mean(images, axis=0)

    linear = distort_image(
        rolling_shutter(render_at, camera.height, readout),
        camera.camera_matrix,
        camera.distortion,
    )
    # the truth at the read-out time of the marker's middle row
    centre_y = true_corners(camera, place.pose(angle), SIZE)[:, 1].mean()
    t_row = (centre_y / (camera.height - 1) - 1.0) * readout
    return webcam.capture(linear), place.pose(angle + speed * t_row)


def _views(webcam: bool) -> tuple[list[View], CameraModel]:
    camera = _camera()
    cam = Webcam(WebcamSettings(seed=1) if webcam else WebcamSettings().without_effects())
    told = cam.calibrated_camera(camera) if webcam else camera
    rng = np.random.default_rng(7)
    out = []
    for axis in ("y", "x"):
        for p, (distance, roll, offset) in enumerate(PLACEMENTS):
            place = _Placement(axis, distance, roll, offset)
            for angle_deg in ANGLES_DEG:
                speed = rng.uniform(-MAX_SPEED, MAX_SPEED) if webcam else 0.0
                light = rng.uniform(0.6, 1.4)
                image, pose = _render_view(
                    camera, cam, place, np.radians(float(angle_deg)), speed, light, webcam
                )
                out.append(
                    View(
                        image,
                        true_corners(camera, pose, SIZE),
                        pose[:3, :3],
                        float(angle_deg),
                        (axis, p),
                    )
                )
    return out, told


def _puppetcap(
    detector: str | None, template: bool = True
) -> Callable[[np.ndarray, CameraModel], list[Detection]]:
    def run(image: np.ndarray, camera: CameraModel) -> list[Detection]:
        found = detect_with_poses(
            image, DICTIONARY, camera, SIZE, detector=detector, template=template
        )
        return [
            (f.detection.marker_id, f.detection.corners, f.pose.pose.camera_from_marker[:3, :3])
            for f in found
        ]

    return run


def _apriltag3_library() -> Callable[[np.ndarray, CameraModel], list[Detection]]:
    library = library_detector("tag36h11")  # the library's defaults (a safe destructor)

    def run(image: np.ndarray, camera: CameraModel) -> list[Detection]:
        gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
        (fx, fy), (cx, cy) = camera.focal_length, camera.principal_point
        # the library's pixel corners are at integers: its principal point is 0.5 px on
        found = library.detect(
            gray, estimate_tag_pose=True, camera_params=(fx, fy, cx + 0.5, cy + 0.5), tag_size=SIZE
        )
        return [
            (
                int(d.tag_id),
                corners_from_library(d.corners),
                np.asarray(d.pose_R) @ APRILTAG_TO_MARKER,
            )
            for d in found
        ]

    return run


def _plain_opencv() -> Callable[[np.ndarray, CameraModel], list[Detection]]:
    from puppetcap.capture.dictionaries import get_dictionary
    from puppetcap.capture.ippe import marker_object_points

    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    detector = cv2.aruco.ArucoDetector(get_dictionary(DICTIONARY), params)

    def run(image: np.ndarray, camera: CameraModel) -> list[Detection]:
        quads, ids, _ = detector.detectMarkers(image)
        out: list[Detection] = []
        if ids is None:
            return out
        for quad, marker_id in zip(quads, ids.ravel(), strict=True):
            corners = quad.reshape(4, 2).astype(np.float64)
            ok, rvec, _ = cv2.solvePnP(
                marker_object_points(SIZE),
                corners,
                camera.camera_matrix,
                camera.distortion,
                flags=cv2.SOLVEPNP_IPPE_SQUARE,
            )
            out.append((int(marker_id), corners, cv2.Rodrigues(rvec)[0] if ok else None))
        return out

    return run


def _geodesic_deg(a: np.ndarray, b: np.ndarray) -> float:
    cos = (np.trace(a.T @ b) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


@dataclass
class Score:
    found: int = 0
    total: int = 0
    found_75: int = 0
    total_75: int = 0
    false: int = 0
    seconds: float = 0.0
    corner_px: list[float] = field(default_factory=list)
    absolute_deg: list[float] = field(default_factory=list)
    pairwise_deg: list[float] = field(default_factory=list)


def _score(run, views: list[View], camera: CameraModel) -> Score:
    score = Score()
    by_sweep: dict[tuple[str, int], list[tuple[float, np.ndarray]]] = {}
    run(views[0].image, camera)  # warm-up (compilation, caches)
    for view in views:
        start = time.perf_counter()
        found = run(view.image, camera)
        score.seconds += time.perf_counter() - start
        score.total += 1
        steep = abs(view.angle_deg) <= 75
        score.total_75 += steep
        hit = None
        for marker_id, corners, rotation in found:
            error = float(np.linalg.norm(corners - view.corners, axis=1).mean())
            if marker_id == MARKER_ID and error < 5.0 and hit is None:
                hit = (error, rotation)
            else:
                score.false += 1
        if hit is None:
            continue
        score.found += 1
        score.found_75 += steep
        score.corner_px.append(hit[0])
        if hit[1] is not None:
            score.absolute_deg.append(_geodesic_deg(hit[1], view.rotation))
            by_sweep.setdefault(view.sweep, []).append((view.angle_deg, hit[1]))
    for series in by_sweep.values():
        for i in range(len(series)):
            for j in range(i + 1, len(series)):
                relative = _geodesic_deg(series[i][1], series[j][1])
                score.pairwise_deg.append(abs(relative - abs(series[i][0] - series[j][0])))
    return score


def _stats(values: list[float]) -> str:
    if not values:
        return "      -      -"
    return f"{np.median(values):7.2f} {np.percentile(values, 95):6.2f}"


def _reference(txt: Path) -> list[tuple[int, np.ndarray]]:
    rows = []
    for line in txt.read_text().splitlines():
        numbers = [float(v) for v in re.findall(r"-?\d+(?:\.\d+)?", line)]
        if len(numbers) == 9:
            rows.append(
                (int(numbers[0]), corners_from_library(np.array(numbers[1:]).reshape(4, 2)))
            )
    return rows


def _photos(detectors: dict[str, Callable]) -> None:
    folder = resolve_data_dir() / "photos" / "apriltag-swarmathon"
    photos = []
    for jpg in sorted(folder.glob("*.jpg")):
        image = cv2.imread(str(jpg))
        photos.append((image, _reference(jpg.with_suffix(".txt"))))
    print("\nreal photos (NASA Swarmathon, 47 reference tags = the AprilTag 3 library's corners)")
    print(
        f"{'detector':<20} {'found':>6} {'corner med px':>14} {'p95':>6} "
        f"{'wrong id':>9} {'ms/img':>7}"
    )
    for name, run in detectors.items():
        found = wrong = total = 0
        errors: list[float] = []
        seconds = 0.0
        for image, reference in photos:
            height, width = image.shape[:2]
            f = float(width)
            camera = CameraModel(
                np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1.0]]),
                np.zeros(5),
                width,
                height,
            )
            start = time.perf_counter()
            detections = run(image, camera)
            seconds += time.perf_counter() - start
            wrong += sum(1 for marker_id, _, _ in detections if marker_id != 0)
            for ref_id, ref in reference:
                total += 1
                near = [
                    c
                    for marker_id, c, _ in detections
                    if marker_id == ref_id and np.linalg.norm(c.mean(0) - ref.mean(0)) < 6
                ]
                if near:
                    found += 1
                    errors.append(float(np.linalg.norm(near[0] - ref, axis=1).mean()))
        print(
            f"{name:<20} {found:>3}/{total:<2} {np.median(errors):14.2f} "
            f"{np.percentile(errors, 95):6.2f} "
            f"{wrong:>9} {1000 * seconds / len(photos):7.1f}"
        )


def main() -> None:
    detectors = {
        "puppetcap": _puppetcap(None),
        "pc opencv": _puppetcap("opencv"),
        "pc apriltag3": _puppetcap("apriltag3"),
        "pc opencv, edges": _puppetcap("opencv", template=False),
        "pc apriltag3, edges": _puppetcap("apriltag3", template=False),
        "pc apriltag3 raw": _puppetcap("apriltag3-raw", template=False),
        "AprilTag 3": _apriltag3_library(),
        "plain OpenCV": _plain_opencv(),
    }
    results: dict[str, dict[str, Score]] = {}
    for condition in ("clean", "webcam"):
        views, camera = _views(condition == "webcam")
        print(
            f"\nrendered, {condition}: {len(views)} views (-80..80 deg about y and x, "
            f"{len(PLACEMENTS)} placements)"
        )
        print(
            f"{'detector':<20} {'found':>7} {'<=75':>7} {'false':>5} {'corner px':>9} "
            f"{'abs med':>7} {'p95':>6} {'pair med':>8} {'p95':>6} {'ms/img':>7}"
        )
        results[condition] = {}
        for name, run in detectors.items():
            s = _score(run, views, camera)
            results[condition][name] = s
            corner = f"{np.median(s.corner_px):9.3f}" if s.corner_px else "        -"
            print(
                f"{name:<20} {s.found:>3}/{s.total:<3} {s.found_75:>3}/{s.total_75:<3} "
                f"{s.false:>5} "
                f"{corner} {_stats(s.absolute_deg)} {_stats(s.pairwise_deg)} "
                f"{1000 * s.seconds / max(s.total, 1):7.1f}"
            )
    mine, theirs = results["webcam"]["puppetcap"], results["webcam"]["AprilTag 3"]
    for kind in ("absolute_deg", "pairwise_deg"):
        a, b = getattr(mine, kind), getattr(theirs, kind)
        print(
            f"webcam {kind[:-4]}: puppetcap / AprilTag 3 median {np.median(a) / np.median(b):.2f}, "
            f"p95 {np.percentile(a, 95) / np.percentile(b, 95):.2f} (target <= 1)"
        )
    print(
        f"webcam: puppetcap found {mine.found_75}/{mine.total_75} views up to 75 deg, "
        f"{mine.false} false (targets: all, 0)"
    )
    _photos(detectors)


if __name__ == "__main__":
    main()
