"""Regenerate docs/puppet.md's pictures and its readability table from the virtual studio.

Every picture is rendered by the virtual studio from the ``wooden-mannequin-30cm`` rig:

- ``puppet-markers.png``: the mannequin in its rest pose (T-pose) from the front, each
  marker labelled with its id, segment and printed size (``puppetcap rig preview``);
- ``puppet-mounting.png``: the same from above and to the side, no labels: the marker cards
  on the fronts of the limbs and blocks;
- ``puppet-in-motion.png``: four frames of a soccer kick (CMU 10_01, its fastest stretch)
  filmed through the virtual webcam at the recommended distance and exposure, at the
  camera's own pixels, each marker the tracker found outlined in green with its id;
- ``puppet-readability.png``: the measurement of :mod:`puppetcap.evaluation.readability`
  (detection rate against the markers' size in pixels, and against the exposure under two
  lights), whose table is printed too.

Usage: ``.venv/bin/python scripts/puppet_docs.py [--out docs/images] [--frames 12]
[--no-sweep]`` (``make docs-images``). The sweep takes a few minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import cv2
import numpy as np

from puppetcap.capture.overlay import draw_detections
from puppetcap.evaluation.readability import ReadabilityRow, readability_sweep
from puppetcap.evaluation.tracking import stage_clip
from puppetcap.io_utils import atomic_path, atomic_write_text
from puppetcap.paths import resolve_data_dir
from puppetcap.pipeline.frames import PuppetPipeline
from puppetcap.rig.model import load_rig
from puppetcap.sim.preview import render_rig_preview
from puppetcap.sim.studio import StudioSettings
from puppetcap.sim.webcam import Webcam, WebcamSettings

RIG = "wooden-mannequin-30cm"
#: The clips of the pictures and the sweep, with the frame (30 fps) where a fast stretch
#: starts: a soccer kick's swing and a throw's release.
CLIPS = (("cmu/bvh/10_01.bvh", 140), ("cmu/bvh/79_91.bvh", 110))
#: Camera distance recommended in docs/puppet.md at 640x480 (metres, camera to pelvis).
RECOMMENDED_DISTANCE = 0.35
#: Exposure recommended there, as a fraction of the frame interval (1/240 s at 30 fps).
RECOMMENDED_SHUTTER = 0.125


def write_png(path: Path, image: np.ndarray, step: int = 1) -> None:
    """Write ``image`` (BGR) as a PNG, atomically; ``step`` > 1 rounds levels (smaller file)."""
    if step > 1:
        image = (image // step) * step + step // 2
    with atomic_path(path, (".png",), what="a PNG") as tmp:
        cv2.imwrite(str(tmp), image, [cv2.IMWRITE_PNG_COMPRESSION, 9])


def in_motion(data: Path, frames: int = 16) -> np.ndarray:
    """Four frames of the kick through the virtual webcam, found markers outlined."""
    rig = load_rig(RIG)
    clip, first = CLIPS[0]
    settings = StudioSettings(
        camera_distance=RECOMMENDED_DISTANCE, shutter=RECOMMENDED_SHUTTER, blur_samples=4, seed=1
    )
    studio = stage_clip(rig, data / clip, 0, settings, frames, first)
    webcam = Webcam(WebcamSettings(seed=1))
    pipeline = PuppetPipeline(rig, webcam.calibrated_camera(studio.camera), fps=settings.fps)
    shots = []
    picks = set(np.linspace(3, frames - 1, 4).round().astype(int).tolist())
    for image, k in studio.frames(webcam=webcam):
        result = pipeline.process(image)
        if k in picks:
            shot = image.copy()
            draw_detections(shot, [obs.detection for obs in result.markers.observations])
            cv2.putText(
                shot,
                f"frame {first + k}: {len(result.markers.observations)} found",
                (156, 45),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.5,
                (255, 255, 255),
                1,
                cv2.LINE_AA,
            )
            shots.append(shot)
    # the middle of each frame at the camera's own pixels (the puppet fills it)
    crops = [shot[30:450, 150:490] for shot in shots]
    return np.hstack(crops)


def plot_readability(rows: list[ReadabilityRow], path: Path) -> None:
    """Plot the detection rate against marker pixels (distances) and exposure (two lights)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (near, fast) = plt.subplots(1, 2, figsize=(9, 3.6))
    for resolution in sorted({r.resolution for r in rows if r.sweep == "distance"}):
        chosen = [r for r in rows if r.sweep == "distance" and r.resolution == resolution]
        px = [r.marker_px for r in chosen]
        near.plot(px, [r.detection_rate for r in chosen], "o-", label=resolution)
        for r in chosen:
            near.annotate(f"{r.distance_m * 100:.0f} cm", (r.marker_px, r.detection_rate),
                          textcoords="offset points", xytext=(4, -10), fontsize=7)  # fmt: skip
    near.set_xlabel("side of an 18 mm marker, pixels")
    near.set_ylabel("visible markers detected")
    near.set_ylim(0, 1.02)
    near.set_title("camera distance (1/60 s, bright)", fontsize=10)
    near.legend(fontsize=8)
    for light in sorted({r.light for r in rows if r.sweep == "exposure"}, reverse=True):
        chosen = [r for r in rows if r.sweep == "exposure" and r.light == light]
        label = "bright (desk lamp)" if light >= 1 else f"dim ({light:g} of the light)"
        fast.plot([1 / r.shutter_s for r in chosen], [r.detection_rate for r in chosen], "o-",
                  label=label)  # fmt: skip
    fast.set_xscale("log", base=2)
    ticks = sorted({round(1 / r.shutter_s) for r in rows if r.sweep == "exposure"})
    fast.set_xticks(ticks, [f"1/{t}" for t in ticks])
    fast.set_xlabel("exposure, seconds")
    fast.set_ylim(0, 1.02)
    distance = next((r.distance_m for r in rows if r.sweep == "exposure"), float("nan"))
    fast.set_title(f"exposure in fast motion ({distance * 100:.0f} cm)", fontsize=10)
    fast.legend(fontsize=8)
    fig.suptitle(f"{RIG} through the virtual webcam (640x480 unless marked)", fontsize=10)
    fig.tight_layout()
    with atomic_path(path, (".png",), what="a PNG plot") as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)


def markdown_table(rows: list[ReadabilityRow]) -> str:
    """Return the sweep as a Markdown table."""
    lines = [
        "| sweep | camera | distance | exposure | light | 18 mm marker | travel in exposure "
        "(median / p95) | detected | found | joint error median / p95 |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        lines.append(
            f"| {r.sweep} | {r.resolution} | {r.distance_m * 100:.0f} cm | "
            f"1/{1 / r.shutter_s:.0f} s | {r.light:g} | {r.marker_px:.1f} px | "
            f"{r.streak_px:.1f} / {r.streak_p95_px:.1f} px | {r.detection_rate:.2f} | "
            f"{r.found_rate:.2f} | {r.median_deg:.1f} / {r.p95_deg:.1f} deg |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Write the pictures (and run the sweep unless ``--no-sweep``)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    root = Path(__file__).resolve().parents[1]
    parser.add_argument("--out", type=Path, default=root / "docs" / "images")
    parser.add_argument("--frames", type=int, default=5, help="frames per clip in the sweep")
    parser.add_argument("--no-sweep", action="store_true", help="the pictures only")
    parser.add_argument("--data", type=Path, default=None)
    args = parser.parse_args(argv)
    data = resolve_data_dir(args.data)
    args.out.mkdir(parents=True, exist_ok=True)
    rig = load_rig(RIG)
    write_png(args.out / "puppet-markers.png", render_rig_preview(rig, zoom_out=1.25))
    write_png(
        args.out / "puppet-mounting.png",
        render_rig_preview(rig, yaw_deg=30, pitch_deg=15, zoom_out=1.3, labels=False),
    )
    # the webcam's noise makes a large PNG: 32 levels per channel instead of 256
    write_png(args.out / "puppet-in-motion.png", in_motion(data), step=8)
    if args.no_sweep:
        return 0
    clips = [data / clip for clip, _ in CLIPS]
    firsts = tuple(first for _, first in CLIPS)
    # (resolution, distances, exposures?): the exposure sweep at 640x480 only
    plan = (((640, 480), (0.3, 0.45, 0.6), True), ((1280, 720), (0.6,), False))
    shutters, lights = (0.125, 0.5, 1.0), (1.0, 0.25)
    total = sum(len(d) + (len(shutters) * len(lights) if e else 0) for _, d, e in plan)
    total *= len(clips) * args.frames
    done = [0]

    def tick() -> None:
        done[0] += 1
        if done[0] % (len(clips) * args.frames) == 0:
            sys.stderr.write(f"readability sweep: {done[0]} of {total} frames\n")

    rows: list[ReadabilityRow] = []
    for (width, height), distances, exposures in plan:
        rows += readability_sweep(
            rig,
            clips,
            firsts,
            resolutions=((width, height),),
            distances=distances,
            exposure_distance=RECOMMENDED_DISTANCE,
            shutters=shutters if exposures else (),
            lights=lights,
            max_frames=args.frames,
            progress=tick,
        )
    plot_readability(rows, args.out / "puppet-readability.png")
    (root / "out").mkdir(exist_ok=True)
    atomic_write_text(
        root / "out" / "puppet-readability.json",
        json.dumps([r.as_dict() for r in rows], indent=1) + "\n",
    )
    sys.stdout.write(markdown_table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
