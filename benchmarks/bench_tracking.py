"""Per-frame time of ``track`` vs bare full-frame ``cv2.aruco`` detection, one thread.

Frames: the virtual studio rendering CMU 10_04 (walk) and 10_01 (kick) with the
humanoid-10 puppet at 640x480 and 1280x720 (rendered first, not timed). Timed on the same
frames in the same run:

- ``track``: :meth:`PuppetPipeline.process` per frame (detection in crops around last
  frame's markers with periodic full-frame search, both IPPE poses and their resolution,
  the pose stage's joint angles and occlusion handling), once with each corner
  refinement: ``edges`` (the default, line fits to the markers' edges) and ``subpix``
  (``cv2.cornerSubPix``, the tracker's refinement before edges);
- its detection stage alone (``PuppetPipeline.stage_seconds["detect"]``: crops, one
  detector call on the tiled crops or a full-frame search, corner refinement), and its
  other stages (``ippe``: both poses of every marker and the joint choice; ``filter``:
  One Euro smoothing; ``pose``: the pose stage), measured inside the same ``track`` run;
- baseline: ``cv2.aruco.ArucoDetector(dictionary, DetectorParameters())`` on the whole
  grey frame (detection only, OpenCV defaults, no sub-pixel refinement);
- the two corner refinements alone, per marker, on the corners the full-frame detector
  finds in the same frames (:func:`refine_corners_by_edges_batch`, all markers of a frame
  in one call, vs :func:`refine_corners_subpix`).

Detection rate: detected markers the ground truth marks visible / visible markers.
Targets: 640x480 at <= 8 ms per frame, faster than the baseline, no loss in detection
rate; the edge refinement at <= 0.3 ms per marker.

Then the accuracy table of ``puppetcap eval tracking`` (the same code, default
refinement): detection rate, false detections and joint-angle error against ground truth
with 0 and 2 hidden markers, on virtual-studio renders of the default clips (walk, kick,
throw), 60 frames each.
"""

from __future__ import annotations

import time

import cv2
import numpy as np

from puppetcap.capture.detect import (
    MarkerDetector,
    refine_corners_by_edges_batch,
    tracking_parameters,
)
from puppetcap.capture.tracking import refine_corners_subpix
from puppetcap.evaluation.tracking import DEFAULT_CLIPS, evaluate_tracking
from puppetcap.formats.io import load_motion
from puppetcap.paths import resolve_data_dir
from puppetcap.pipeline import PuppetPipeline
from puppetcap.rig import load_rig
from puppetcap.sim.studio import Studio, StudioSettings

CLIPS = ("cmu/bvh/10_04.bvh", "cmu/bvh/10_01.bvh")
FRAMES_PER_CLIP = 45
REPEATS = 3
REFINEMENTS = ("edges", "subpix")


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


def _measure(rendered) -> dict[str, dict[str, float]]:
    """Figures per corner refinement; the trackers and the baseline run interleaved."""
    rig, clips = rendered
    bare = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), cv2.aruco.DetectorParameters()
    )
    track_times: dict[str, list[float]] = {r: [] for r in REFINEMENTS}
    track_rates: dict[str, list[float]] = {r: [] for r in REFINEMENTS}
    full: dict[str, list[bool]] = {r: [] for r in REFINEMENTS}
    stages: dict[str, dict[str, list[float]]] = {r: {} for r in REFINEMENTS}
    bare_times, bare_rates = [], []
    for studio, grays in clips:
        truth = studio.ground_truth
        assert truth is not None
        found_t: dict[str, list[set[int]]] = {}
        for _ in range(REPEATS):
            for refinement in REFINEMENTS:
                tracker = PuppetPipeline(
                    rig, studio.camera, smooth=True, corner_refinement=refinement
                )
                found = []
                start = time.perf_counter()
                for g in grays:
                    frame = tracker.process(g)
                    found.append({o.detection.marker_id for o in frame.markers.observations})
                    full[refinement].append(frame.markers.full_search)
                track_times[refinement].append((time.perf_counter() - start) / len(grays))
                for name, seconds in tracker.stage_seconds.items():
                    stages[refinement].setdefault(name, []).append(seconds / len(grays))
                found_t[refinement] = found
            found_b = []
            start = time.perf_counter()
            for g in grays:
                _, ids, _ = bare.detectMarkers(g)
                found_b.append(set() if ids is None else set(ids.ravel().tolist()))
            bare_times.append((time.perf_counter() - start) / len(grays))
        for refinement in REFINEMENTS:
            track_rates[refinement].append(_rate(found_t[refinement], truth.visible, rig))
        bare_rates.append(_rate(found_b, truth.visible, rig))
    out = {}
    for refinement in REFINEMENTS:
        row = {
            "track_ms": 1000 * float(np.median(track_times[refinement])),
            "bare_ms": 1000 * float(np.median(bare_times)),
            "track_rate": float(np.mean(track_rates[refinement])),
            "bare_rate": float(np.mean(bare_rates)),
            "full_search": float(np.mean(full[refinement])),
        }
        row.update(
            {f"{name}_ms": 1000 * float(np.median(v)) for name, v in stages[refinement].items()}
        )
        out[refinement] = row
    return out


def _refine_ms_per_marker(rendered) -> dict[str, float]:
    """Each refinement alone: ms per marker, median over frames of the time per frame."""
    rig, clips = rendered
    detector = MarkerDetector(
        rig.marker_dictionary, refine="none", parameters=tracking_parameters()
    )
    refiners = {"edges": refine_corners_by_edges_batch, "subpix": refine_corners_subpix}
    times: dict[str, list[float]] = {name: [] for name in refiners}
    for _, grays in clips:
        for g in grays:
            corners = np.array([d.corners for d in detector.detect(g)])
            if not len(corners):
                continue
            for name, refine in refiners.items():
                start = time.perf_counter()
                for _ in range(REPEATS):
                    refine(g, corners)
                times[name].append((time.perf_counter() - start) / REPEATS / len(corners))
    return {name: 1000 * float(np.median(v)) for name, v in times.items()}


def main() -> None:
    cv2.setNumThreads(1)
    refine_corners_by_edges_batch(np.zeros((16, 16), np.uint8), np.zeros((1, 4, 2)))  # load
    print(
        f"{'size':>10} {'refine':>6} {'bare ms':>8} {'detect ms':>9} {'det/bare':>8} "
        f"{'track ms':>8} {'trk/bare':>8} {'ippe':>5} {'filter':>6} {'pose':>5} "
        f"{'track det':>9} {'bare det':>8} {'full-frame':>10}"
    )
    per_marker = {}
    for size in ((640, 480), (1280, 720)):
        rendered = _frames(size)
        for refinement, r in _measure(rendered).items():
            print(
                f"{size[0]:>5}x{size[1]:<4} {refinement:>6} {r['bare_ms']:8.2f} "
                f"{r['detect_ms']:9.2f} {r['detect_ms'] / r['bare_ms']:8.2f} "
                f"{r['track_ms']:8.2f} {r['track_ms'] / r['bare_ms']:8.2f} {r['ippe_ms']:5.2f} "
                f"{r['filter_ms']:6.2f} {r['pose_ms']:5.2f} {r['track_rate']:9.3f} "
                f"{r['bare_rate']:8.3f} {r['full_search']:10.2f}"
            )
        per_marker[size] = _refine_ms_per_marker(rendered)
    print(
        "detect = track's detection stage alone, track = whole track (detect + ippe + filter +"
        " pose), ms per frame, medians of runs; ratios against bare full-frame detection on the"
        " same frames (below 1: faster); full-frame = share of frames searched in full; refine ="
        " the tracker's corner refinement (edges: the default). "
        "Target: 640x480 track <= 8 ms, faster than bare, track det >= bare det."
    )
    print(f"\n{'size':>10} {'edges ms/marker':>15} {'subpix ms/marker':>16} {'edges/subpix':>12}")
    for size, r in per_marker.items():
        print(
            f"{size[0]:>5}x{size[1]:<4} {r['edges']:15.3f} {r['subpix']:16.3f} "
            f"{r['edges'] / r['subpix']:12.2f}"
        )
    print("corner refinement alone, same corners and frames. Target: edges <= 0.3 ms per marker.")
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
