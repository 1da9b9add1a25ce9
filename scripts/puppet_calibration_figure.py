"""Per-bone length errors of the puppet calibration, before and after the corner fit.

Films the perturbed puppet of the studio tests (``studio_browser.puppet_calibration_video``:
upper arms x1.12 / x0.9, thighs x0.88 / x1.1), tracks it as the studio does (JPEG quality
90, smoothed tracker with the prior, marker poses before smoothing and detected corners),
then solves with ``rig calibrate``'s pivot solver alone (before) and with the corner bundle
adjustment seeded by it (after, ``puppetcap.capture.rig_bundle``), once with the camera the
video was filmed with and once with the studio's uncalibrated default camera.

Usage: ``python scripts/puppet_calibration_figure.py [-o out/puppet-calibration.png]``
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))
import studio_browser as sb  # noqa: E402

from puppetcap.capture.camera import CameraModel, default_camera  # noqa: E402
from puppetcap.capture.rig_bundle import bundle_calibrate  # noqa: E402
from puppetcap.pipeline.frames import PuppetPipeline  # noqa: E402
from puppetcap.rig.calibrate import calibrate_rig  # noqa: E402
from puppetcap.rig.model import Rig, load_rig  # noqa: E402
from puppetcap.sim.studio import StudioSettings  # noqa: E402

#: Rest frames given to the solvers (the studio test: 0.8 x the 2 s rest at 30 fps).
N_REST = 48


def track(video: Path, rig: Rig, camera: CameraModel) -> tuple[np.ndarray, np.ndarray]:
    """Marker poses (n, n_segments, 4, 4) and corners (n, n_segments, 4, 2) from the rest on."""
    tracker = PuppetPipeline(rig, camera, smooth=True, fps=sb.FPS, use_prior=True)
    poses, corners = [], []
    for k, image in enumerate(sb.read_y4m(video)):
        if k < round(sb.PUPPET_GAP_S * sb.FPS):
            continue
        jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])[1]
        frame = tracker.process(cv2.imdecode(jpeg, cv2.IMREAD_COLOR))
        pose = np.full((rig.n_segments, 4, 4), np.nan)
        corner = np.full((rig.n_segments, 4, 2), np.nan)
        for obs in frame.markers.observations:
            pose[obs.segment] = (
                obs.pose.camera_from_marker if obs.unsmoothed is None else obs.unsmoothed
            )
            corner[obs.segment] = obs.detection.corners
        poses.append(pose)
        corners.append(corner)
    return np.array(poses), np.array(corners)


def errors_percent(rig: Rig, truth: Rig) -> list[float]:
    """Signed length error of each perturbed bone, percent of the truth."""
    return [
        100.0 * (rig.segments[rig.index(n)].length / truth.segments[truth.index(n)].length - 1)
        for n in sb.PUPPET_LENGTH_SCALE
    ]


def main() -> None:
    """Track, solve both ways, print the errors and save the figure."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "-o", "--output", type=Path, default=ROOT / "out" / "puppet-calibration.png"
    )
    args = parser.parse_args()
    video = sb.puppet_calibration_video(ROOT / "out" / "puppet-calibration-video")
    nominal, truth = load_rig("humanoid-10"), sb.perturbed_puppet()
    cameras = {
        "filmed camera": StudioSettings(width=sb.SIZE[0], height=sb.SIZE[1], seed=4).camera_model(),
        "default camera (uncalibrated)": default_camera(*sb.SIZE),
    }
    names = list(sb.PUPPET_LENGTH_SCALE)
    fig, axes = plt.subplots(1, len(cameras), figsize=(11, 4), sharey=True)
    for ax, (label, camera) in zip(axes, cameras.items(), strict=True):
        poses, corners = track(video, nominal, camera)
        pivot = calibrate_rig(nominal, poses, N_REST)
        bundle = bundle_calibrate(nominal, pivot, camera, corners, poses, N_REST)
        rows = {
            "nominal rig": errors_percent(nominal, truth),
            "before: pivots (rig calibrate)": errors_percent(pivot.rig, truth),
            "after: corner bundle adjustment": errors_percent(bundle.rig, truth),
        }
        for key, values in rows.items():
            sb.console.print(
                f"{label:30s} {key:34s} "
                + "  ".join(f"{n} {v:+6.2f} %" for n, v in zip(names, values, strict=True))
            )
        x = np.arange(len(names))
        for k, (key, values) in enumerate(rows.items()):
            ax.bar(x + (k - 1) * 0.27, np.abs(values), 0.27, label=key)
        ax.axhline(5.0, color="k", linestyle="--", linewidth=1)
        ax.set_xticks(x, names)
        ax.set_title(f"{label}: corner RMS {bundle.rms_px:.2f} px")
        ax.set_ylabel("bone length error, %")
    axes[0].legend(loc="upper left", fontsize=8)
    fig.suptitle("Puppet calibration from the studio test video (target: every bone within 5 %)")
    fig.tight_layout()
    args.output.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.output, dpi=110)
    sb.console.print(f"-> {args.output}")


if __name__ == "__main__":
    main()
