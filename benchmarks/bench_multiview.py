"""Per-frame time of tracking with two 640x480 cameras and with a multi-face rig.

Frames: the virtual studio rendering CMU 10_04 (walk) and 10_01 (kick) at 640x480, filmed
by two cameras (the second 60 degrees round the puppet, 20 degrees up: the setup of
``puppetcap eval multiview``), with ``humanoid-10``, ``humanoid-10x2`` and ``humanoid-10x4``
(rendered first, not timed). Timed on the same frames in the same run, one thread
(``cv2.setNumThreads(1)``; first the cameras one after the other):

- baseline: today's ``track``, :meth:`PuppetPipeline.process` on camera 0's frames with
  ``humanoid-10``;
- ``humanoid-10x2``, one camera;
- ``humanoid-10``, two cameras (both trackers, then both cameras' markers fused per
  segment by the pose stage);
- ``humanoid-10x2``, two cameras;
- ``humanoid-10x4`` (markers round every segment), one and two cameras;
- both two-camera rows again with the second camera tracked in a thread beside the first
  (``PuppetPipeline(parallel_cameras=True)``; OpenCV releases the GIL);
- one- and two-camera rows without the rig-held refinement of the chosen marker poses
  (``PuppetPipeline(rig_refinement=False)``), its cost;
- fast motion: the Bandai run ``dataset-1_dash_active_001`` (whose blurred markers the
  tracker follows by their pattern, :mod:`puppetcap.capture.tracking`) with ``humanoid-10``
  and one and two cameras, each also with following off (``FOLLOW_MAX_FRAMES = 0``), the
  cost of following. Walk and kick never follow a marker.

Printed per row: ms per frame (pair), the ratio to the baseline and to the same rig with
one camera, the stage times, and for two cameras whether the target is met; then the
load average at the start and the end of the run.

Target: whole tracking with two 640x480 cameras at <= 16 ms per frame pair on 2 cores.
"""

from __future__ import annotations

import os
import time

import cv2
import numpy as np

from puppetcap.capture import tracking
from puppetcap.evaluation.multiview import studio_settings
from puppetcap.formats.io import load_motion
from puppetcap.paths import resolve_data_dir
from puppetcap.pipeline import PuppetPipeline
from puppetcap.rig import load_rig
from puppetcap.sim.studio import Studio

CLIPS = ("cmu/bvh/10_04.bvh", "cmu/bvh/10_01.bvh")
FAST_CLIPS = ("bandai/dataset-1/data/dataset-1_dash_active_001.bvh",)
FRAMES_PER_CLIP = 45
REPEATS = 3
TARGET_MS = 16.0


def _render(
    rig_name: str, clips: tuple[str, ...] = CLIPS
) -> list[tuple[Studio, list[tuple[np.ndarray, ...]]]]:
    rig = load_rig(rig_name)
    data = resolve_data_dir()
    out = []
    for clip in clips:
        motion = load_motion(data / clip).slice_frames(1)
        studio = Studio(rig, motion, studio_settings(2), max_frames=FRAMES_PER_CLIP)
        frames = [
            tuple(cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in images)
            for images, _ in studio.multi_frames()
        ]
        out.append((studio, frames))
    return out


def _time(
    rig_name: str,
    clips,
    cameras: int,
    parallel: bool = False,
    refine: bool = True,
    follow: bool = True,
) -> tuple[float, dict[str, float]]:
    """Median ms per frame (pair) over clips and repeats, and the stage times."""
    rig = load_rig(rig_name)
    max_followed = tracking.FOLLOW_MAX_FRAMES
    tracking.FOLLOW_MAX_FRAMES = max_followed if follow else 0
    try:
        return _time_clips(rig, clips, cameras, parallel, refine)
    finally:
        tracking.FOLLOW_MAX_FRAMES = max_followed


def _time_clips(rig, clips, cameras: int, parallel: bool, refine: bool):
    """Return :func:`_time`'s figures with the tracker's settings as they are."""
    times, stages = [], {}
    for studio, frames in clips:
        more = tuple(
            (studio.camera, studio.camera_from_world @ np.linalg.inv(c))
            for c in studio.cameras_from_world[1:cameras]
        )
        for _ in range(REPEATS):
            pipeline = PuppetPipeline(
                rig,
                studio.camera,
                smooth=True,
                more_cameras=more,
                parallel_cameras=parallel,
                rig_refinement=refine,
            )
            start = time.perf_counter()
            for images in frames:
                pipeline.process(*images[:cameras])
            times.append((time.perf_counter() - start) / len(frames))
            for name, seconds in pipeline.stage_seconds.items():
                stages.setdefault(name, []).append(seconds / len(frames))
    return 1000 * float(np.median(times)), {
        k: 1000 * float(np.median(v)) for k, v in stages.items()
    }


def main() -> None:
    cv2.setNumThreads(1)
    load_start = os.getloadavg()
    rendered = {name: _render(name) for name in ("humanoid-10", "humanoid-10x2", "humanoid-10x4")}
    rendered["run"] = _render("humanoid-10", FAST_CLIPS)
    # (clips, rig, cameras, threads, refinement, following)
    rows = [
        ("walk+kick", "humanoid-10", 1, False, True, True),
        ("walk+kick", "humanoid-10x2", 1, False, True, True),
        ("walk+kick", "humanoid-10", 2, False, True, True),
        ("walk+kick", "humanoid-10x2", 2, False, True, True),
        ("walk+kick", "humanoid-10x4", 1, False, True, True),
        ("walk+kick", "humanoid-10x4", 2, False, True, True),
        ("walk+kick", "humanoid-10", 2, True, True, True),
        ("walk+kick", "humanoid-10x2", 2, True, True, True),
        ("walk+kick", "humanoid-10x4", 2, True, True, True),
        ("walk+kick", "humanoid-10", 1, False, False, True),
        ("walk+kick", "humanoid-10x2", 2, False, False, True),
        ("run", "humanoid-10", 1, False, True, True),
        ("run", "humanoid-10", 1, False, True, False),
        ("run", "humanoid-10", 2, False, True, True),
        ("run", "humanoid-10", 2, False, True, False),
    ]
    print(
        f"{'clips':>9} {'rig':>14} {'cameras':>7} {'threads':>7} {'refine':>6} {'follow':>6} "
        f"{'ms/pair':>7} "
        f"{'/baseline':>9} {'/1 camera':>9} {'detect':>6} {'ippe':>5} {'filter':>6} "
        f"{'pose':>5} {'target':>7}"
    )
    baseline = None
    one_camera: dict[str, float] = {}
    for clips, name, cameras, parallel, refine, follow in rows:
        frames = rendered["run" if clips == "run" else name]
        ms, stages = _time(name, frames, cameras, parallel, refine, follow)
        baseline = baseline or ms
        one_camera.setdefault(f"{clips} {name}", ms)
        verdict = ("met" if ms <= TARGET_MS else "missed") if cameras == 2 else ""
        print(
            f"{clips:>9} {name:>14} {cameras:>7} {2 if parallel else 1:>7} "
            f"{'yes' if refine else 'no':>6} {'yes' if follow else 'no':>6} "
            f"{ms:7.2f} {ms / baseline:9.2f} {ms / one_camera[f'{clips} {name}']:9.2f} "
            f"{stages['detect']:6.2f} {stages['ippe']:5.2f} {stages['filter']:6.2f} "
            f"{stages['pose']:5.2f} {verdict:>7}"
        )
    load_end = os.getloadavg()
    print(
        "whole tracking per frame (pair), ms, 640x480, OpenCV single-threaded; threads 2 = the "
        "second camera tracked in a thread beside the first (stage times add both "
        "cameras'); refine no = without the rig-held refinement of the marker poses; "
        "follow no = blurred markers not followed by their pattern; "
        f"medians over the clips (walk+kick: 2, run: 1) x {REPEATS} runs of "
        f"{FRAMES_PER_CLIP} frames; /baseline: against humanoid-10 with one camera on "
        "walk+kick (today's track), /1 camera: against the same clips and rig with one "
        "camera and following, both in this run."
    )
    print(
        f"target: whole tracking with two 640x480 cameras <= {TARGET_MS:.0f} ms per frame pair "
        f"on 2 cores; load average {load_start[0]:.2f} at the start, {load_end[0]:.2f} at "
        f"the end ({os.cpu_count()} cores)"
    )


if __name__ == "__main__":
    main()
