"""Per-frame time of ``track`` vs bare full-frame ``cv2.aruco`` detection, one thread.

Frames: the virtual studio rendering CMU 10_04 (walk) and 10_01 (kick) with the
humanoid-10 puppet at 640x480 and 1280x720 (rendered first, not timed). Timed on the same
frames in the same run:

- ``track``: :meth:`MarkerTracker.process` per frame (detection in crops around last
  frame's markers with periodic full-frame search, both IPPE poses and their resolution,
  the pose stage's joint angles and occlusion handling);
- its detection stage alone (``MarkerTracker.stage_seconds["detect"]``: crops, one
  detector call on the tiled crops or a full-frame search, ``cornerSubPix`` refinement),
  and its other stages (``ippe``: both poses of every marker and the joint choice;
  ``filter``: One Euro smoothing; ``pose``: the pose stage), measured inside the same
  ``track`` run;
- baseline: ``cv2.aruco.ArucoDetector(dictionary, DetectorParameters())`` on the whole
  grey frame (detection only, OpenCV defaults, no sub-pixel refinement).

Detection rate: detected markers the ground truth marks visible / visible markers.
Target: 640x480 at <= 8 ms per frame, faster than the baseline, no loss in detection rate.

Then the accuracy table of ``puppetcap eval tracking`` (the same code): detection rate, false
detections and joint-angle error against ground truth with 0 and 2 hidden markers, on
virtual-studio renders of the default clips (walk, kick, throw), 60 frames each.
"""

from __future__ import annotations

import time

import cv2
import numpy as np

from puppetcap.capture.evaluate import DEFAULT_CLIPS, evaluate_tracking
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
    stages: dict[str, list[float]] = {}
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
            for name, seconds in tracker.stage_seconds.items():
                stages.setdefault(name, []).append(seconds / len(grays))
            found_b = []
            start = time.perf_counter()
            for g in grays:
                _, ids, _ = bare.detectMarkers(g)
                found_b.append(set() if ids is None else set(ids.ravel().tolist()))
            bare_times.append((time.perf_counter() - start) / len(grays))
        track_rates.append(_rate(found_t, truth.visible, rig))
        bare_rates.append(_rate(found_b, truth.visible, rig))
    out = {
        "track_ms": 1000 * float(np.median(track_times)),
        "bare_ms": 1000 * float(np.median(bare_times)),
        "track_rate": float(np.mean(track_rates)),
        "bare_rate": float(np.mean(bare_rates)),
        "full_search": float(np.mean(full)),
    }
    out.update({f"{name}_ms": 1000 * float(np.median(v)) for name, v in stages.items()})
    return out


def main() -> None:
    cv2.setNumThreads(1)
    print(
        f"{'size':>10} {'bare ms':>8} {'detect ms':>9} {'det/bare':>8} {'track ms':>8} "
        f"{'trk/bare':>8} {'ippe':>5} {'filter':>6} {'pose':>5} {'track det':>9} "
        f"{'bare det':>8} {'full-frame':>10}"
    )
    for size in ((640, 480), (1280, 720)):
        r = _measure(size)
        print(
            f"{size[0]:>5}x{size[1]:<4} {r['bare_ms']:8.2f} {r['detect_ms']:9.2f} "
            f"{r['detect_ms'] / r['bare_ms']:8.2f} {r['track_ms']:8.2f} "
            f"{r['track_ms'] / r['bare_ms']:8.2f} {r['ippe_ms']:5.2f} {r['filter_ms']:6.2f} "
            f"{r['pose_ms']:5.2f} {r['track_rate']:9.3f} {r['bare_rate']:8.3f} "
            f"{r['full_search']:10.2f}"
        )
    print(
        "detect = track's detection stage alone, track = whole track (detect + ippe + filter +"
        " pose), ms per frame, medians of runs; ratios against bare full-frame detection on the"
        " same frames (below 1: faster); full-frame = share of frames searched in full. "
        "Target: 640x480 track <= 8 ms, faster than bare, track det >= bare det."
    )
    print_accuracy()


def print_accuracy(frames: int = 60) -> None:
    """The ``eval tracking`` table: 0 and 2 hidden markers on the default clips."""
    data = resolve_data_dir()
    rows = evaluate_tracking(
        load_rig("humanoid-10"), [data / c for c in DEFAULT_CLIPS], (0, 2), max_frames=frames
    )
    print(
        f"\naccuracy on virtual-studio renders ({', '.join(DEFAULT_CLIPS)}; {frames} frames each)"
    )
    print(f"{'hidden':>6} {'frames':>6} {'det rate':>8} {'false':>5} {'median':>7} {'p95':>7}")
    for r in rows:
        d = r.as_dict()
        print(
            f"{d['hidden']:>6} {d['frames']:>6} {d['detection_rate']:8.3f} "
            f"{d['false_detections']:>5} {d['median_deg']:7.2f} {d['p95_deg']:7.2f}"
        )


if __name__ == "__main__":
    main()
