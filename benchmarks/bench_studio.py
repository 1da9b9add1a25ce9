"""Virtual-studio queries (``eval retrieval --via studio``): seconds per query.

A continuous query is about 4 s of puppet movement (120 frames at 30 fps) rendered with
motion blur at 640x480 and tracked by the real detector, tracker and pose stage; a key-pose
query is 5 stills. Target (session 2): a continuous query in <= 5 s, so the whole
walk/kick/throw evaluation (88 clips) runs in minutes.

Baselines measured in the same run: the same query with each blur instant rendered in full
(``StudioSettings(interleaved_blur=False)``, the previous renderer's work), and, per frame,
bare full-frame ``cv2.aruco`` detection of the rendered images (the floor any tracked query
pays).
"""

from __future__ import annotations

import time
from dataclasses import replace

import cv2
import numpy as np

from puppetcap.capture.detect import as_gray, detector_parameters
from puppetcap.capture.dictionaries import get_dictionary
from puppetcap.evaluation.retrieval import synthesise_input
from puppetcap.evaluation.studio_input import DEFAULT_SETTINGS, studio_query
from puppetcap.formats.io import load_motion
from puppetcap.motiondb.build import motion_angles
from puppetcap.paths import resolve_data_dir
from puppetcap.rig import load_rig
from puppetcap.sim.studio import Studio

FPS = 30.0
CLIPS = ("cmu/bvh/10_01.bvh", "cmu/bvh/79_91.bvh")


def _best(fn, repeats: int = 2) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    data = resolve_data_dir()
    rig = load_rig("humanoid-10")
    dictionary = get_dictionary(rig.marker_dictionary)
    bare = cv2.aruco.ArucoDetector(dictionary, detector_parameters())
    full_blur = replace(DEFAULT_SETTINGS, interleaved_blur=False)
    print(
        f"{'clip':>10} {'mode':>10} {'frames':>6} {'query s':>8} {'full-blur s':>11} "
        f"{'speed-up':>8} {'bare det s':>10} {'query/bare':>10}"
    )
    for clip in CLIPS:
        angles = motion_angles(rig, load_motion(data / clip), FPS)
        for mode in ("keyframe", "continuous"):
            puppet = synthesise_input(angles, FPS, rig, mode, np.random.default_rng(0))
            studio_query(rig, puppet[:4], FPS, mode, 0, np.random.default_rng(1))  # compile

            def run(settings=DEFAULT_SETTINGS, puppet=puppet, mode=mode) -> None:
                studio_query(rig, puppet, FPS, mode, 0, np.random.default_rng(1), settings)

            query_s = _best(run)
            full_s = _best(lambda run=run: run(full_blur), repeats=1)
            studio = Studio.from_joint_angles(
                rig,
                puppet,
                FPS,
                replace(DEFAULT_SETTINGS, fps=FPS),
                stills=mode == "keyframe",
            )
            grays = [as_gray(image) for image, _ in studio.frames()]
            start = time.perf_counter()
            for g in grays:
                bare.detectMarkers(g)
            bare_s = time.perf_counter() - start
            print(
                f"{clip.split('/')[-1][:10]:>10} {mode:>10} {len(puppet):6d} {query_s:8.2f} "
                f"{full_s:11.2f} {full_s / query_s:7.1f}x {bare_s:10.3f} "
                f"{query_s / bare_s:9.1f}x"
            )
