"""Per-frame time of ``track`` vs bare full-frame ``cv2.aruco`` detection, one thread.

Frames: the virtual studio rendering CMU 10_04 (walk) and 10_01 (kick) with the
humanoid-10 puppet at 640x480 and 1280x720 (rendered first, not timed). Timed on the same
frames in the same run:

- ``track``: :meth:`MarkerTracker.process` per frame (detection in crops around last
  frame's markers with periodic full-frame search, both IPPE poses and their resolution,
  the pose stage's joint angles and occlusion handling);
- baseline: ``cv2.aruco.ArucoDetector(dictionary, DetectorParameters())`` on the whole
  grey frame (detection only, OpenCV defaults).

Detection rate: detected markers the ground truth marks visible / visible markers.
Target: 640x480 at <= 8 ms per frame, faster than the baseline, no loss in detection rate.
"""

from __future__ import annotations

import time

import cv2
import numpy as np

from puppetcap.capture.tracking import MarkerTracker
from puppetcap.formats.io import load_motion
from puppetcap.paths import resolve_data_dir
from puppetcap.rig import load_rig
from puppetcap.sim.studio import Studio, StudioSettings

CLIPS = ("cmu/bvh/10_04.bvh", "cmu/bvh/10_01.bvh")
FRAMES_PER_CLIP = 45
REPEATS = 3


def _frames(size: tuple[int, int]):
    rig = load_rig("humanoid-10")
    data = resolve_data_dir()
    out = []
    for clip in CLIPS:
        motion = load_motion(data / clip).slice_frames(1)
        settings = StudioSettings(width=size[0], height=size[1])
        studio = Studio(rig, motion, settings, max_frames=FRAMES_PER_CLIP)
        grays = [cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f, _ in studio.frames()]
        out.append((studio, grays))
    return rig, out


def _rate(found: list[set[int]], visible: np.ndarray, rig) -> float:
    ids = np.array(rig.marker_ids)
    hits = sum(int(np.isin(ids[visible[k]], list(f)).sum()) for k, f in enumerate(found))
    return hits / max(int(visible.sum()), 1)


def _measure(size: tuple[int, int]) -> dict[str, float]:
    rig, clips = _frames(size)
    bare = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), cv2.aruco.DetectorParameters()
    )
    track_times, bare_times, track_rates, bare_rates, full = [], [], [], [], []
    for studio, grays in clips:
        truth = studio.ground_truth
        assert truth is not None
        for _ in range(REPEATS):
            tracker = MarkerTracker(rig, studio.camera, smooth=True)
            found_t = []
            start = time.perf_counter()
            for g in grays:
                frame = tracker.process(g)
                found_t.append({o.detection.marker_id for o in frame.observations})
                full.append(frame.full_search)
            track_times.append((time.perf_counter() - start) / len(grays))
            found_b = []
            start = time.perf_counter()
            for g in grays:
                _, ids, _ = bare.detectMarkers(g)
                found_b.append(set() if ids is None else set(ids.ravel().tolist()))
            bare_times.append((time.perf_counter() - start) / len(grays))
        track_rates.append(_rate(found_t, truth.visible, rig))
        bare_rates.append(_rate(found_b, truth.visible, rig))
    return {
        "track_ms": 1000 * float(np.median(track_times)),
        "bare_ms": 1000 * float(np.median(bare_times)),
        "track_rate": float(np.mean(track_rates)),
        "bare_rate": float(np.mean(bare_rates)),
        "full_search": float(np.mean(full)),
    }


def main() -> None:
    cv2.setNumThreads(1)
    print(
        f"{'size':>10} {'track ms':>9} {'bare ms':>8} {'ratio':>6} {'track det':>9} "
        f"{'bare det':>8} {'full-frame searches':>19}"
    )
    for size in ((640, 480), (1280, 720)):
        r = _measure(size)
        print(
            f"{size[0]:>5}x{size[1]:<4} {r['track_ms']:9.2f} {r['bare_ms']:8.2f} "
            f"{r['track_ms'] / r['bare_ms']:6.2f} {r['track_rate']:9.3f} {r['bare_rate']:8.3f} "
            f"{r['full_search']:19.2f}"
        )
    print(
        "ratio = track / bare (below 1: track is faster); target 640x480 <= 8 ms, ratio < 1, "
        "track det >= bare det"
    )


if __name__ == "__main__":
    main()
