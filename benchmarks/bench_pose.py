"""Pose solver: accuracy with 2 hidden markers, and time per frame of 10 markers.

Targets (issue 3): with the stated noise and any 2 hidden markers, median <= 3 deg and
95th percentile <= 8 deg over inferred joints; one frame of 10 markers in <= 0.2 ms,
occlusion solve included.

Accuracy: 5 database clips (CMU walk, salsa, playground; Bandai kick, walk), 20 frames
each, posed on humanoid-10 in front of a virtual camera, noise 1 mm / 1 deg RMS per marker
at frontal view (x 1/cos of the viewing angle, at most 5x), all 45 pairs hidden.

Speed: :func:`puppetcap.pose.solve_poses` over a batch of frames (numba kernel, angles and
quaternions included) with 0, 1 (a random bridged segment) and 2 (random pair) hidden
markers. Baseline in the same run: the identical kernel interpreted by Python
(``NUMBA_DISABLE_JIT=1`` in a subprocess), on fewer frames.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from puppetcap.evaluation.occlusion import evaluate_occlusion
from puppetcap.evaluation.synthetic import MarkerNoise, noisy_marker_poses, puppet_in_front
from puppetcap.formats.io import load_motion
from puppetcap.paths import resolve_data_dir
from puppetcap.pose import PoseTracker, solve_pose, solve_poses
from puppetcap.rig import load_rig, rig_pose_from_motion

CLIPS = (
    "cmu/bvh/10_04.bvh",
    "cmu/bvh/60_03.bvh",
    "cmu/bvh/01_01.bvh",
    "bandai/dataset-1/data/dataset-1_kick_normal_001.bvh",
    "bandai/dataset-1/data/dataset-1_walk_normal_001.bvh",
)


def _frames(n: int, n_hidden: int, seed: int = 0) -> np.ndarray:
    """Noisy marker poses (n, 10, 4, 4) from a CMU clip with ``n_hidden`` random markers NaN."""
    rig = load_rig("humanoid-10")
    rng = np.random.default_rng(seed)
    motion = load_motion(resolve_data_dir() / CLIPS[0])
    pose = rig_pose_from_motion(rig, motion)
    idx = rng.integers(0, pose.n_frames, n)
    cfs = puppet_in_front(pose.world_from_segment[idx])
    cfm = noisy_marker_poses(cfs @ rig.segment_from_marker, MarkerNoise(), rng)
    bridged = [s for s in range(10) if rig.children(s)]
    for f in range(n):
        if n_hidden == 1:
            cfm[f, rng.choice(bridged)] = np.nan
        elif n_hidden:
            cfm[f, rng.choice(10, size=n_hidden, replace=False)] = np.nan
    return cfm


def time_per_frame_ms(n: int, n_hidden: int, method: str = "general") -> float:
    """Best-of-3 wall time per frame of :func:`solve_poses`, milliseconds."""
    rig = load_rig("humanoid-10")
    cfm = _frames(n, n_hidden)
    solve_poses(rig, cfm[:2], method=method)  # compile / warm up
    best = np.inf
    for _ in range(3):
        start = time.perf_counter()
        solve_poses(rig, cfm, method=method)
        best = min(best, time.perf_counter() - start)
    return 1e3 * best / n


def single_frame_ms(n: int) -> tuple[float, float]:
    """Per-call time of :func:`solve_pose` and :meth:`PoseTracker.update`, 2 hidden, ms."""
    rig = load_rig("humanoid-10")
    cfm = _frames(n, 2, seed=1)
    frames = [
        {rig.marker_ids[s]: c[s] for s in range(10) if np.all(np.isfinite(c[s]))} for c in cfm
    ]
    solve_pose(rig, frames[0])
    start = time.perf_counter()
    for markers in frames:
        solve_pose(rig, markers)
    one = (time.perf_counter() - start) / n
    tracker = PoseTracker(rig)
    start = time.perf_counter()
    for markers in frames:
        tracker.update(markers)
    return 1e3 * one, 1e3 * (time.perf_counter() - start) / n


def _baseline(n: int) -> dict[str, float]:
    code = (
        "import json, bench_pose as b; "
        f"print(json.dumps({{str(k): b.time_per_frame_ms({n}, k) for k in (0, 1, 2)}}))"
    )
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    out = subprocess.run(
        [sys.executable, "-c", code],
        cwd=Path(__file__).resolve().parent,
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    result: dict[str, float] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


def main() -> None:
    rig = load_rig("humanoid-10")
    data = resolve_data_dir()
    motions = [load_motion(data / c) for c in CLIPS]
    noise = MarkerNoise()
    rows = evaluate_occlusion(rig, motions, noise, seed=0, frames_per_motion=20, max_hidden=2)
    print(f"accuracy, humanoid-10, {len(CLIPS)} clips x 20 frames, noise {noise.describe()}")
    for r in rows:
        if r.hidden == 2 and r.state in ("inferred", "observed"):
            print(
                f"  2 hidden, {r.method:7s} {r.state:9s} n={r.count:6d}  median {r.median_deg:.2f}"
                f" deg  p95 {r.p95_deg:.2f} deg"
            )
    general = next(r for r in rows if (r.hidden, r.method, r.state) == (2, "general", "inferred"))
    unknown = sum(
        r.count for r in rows if (r.hidden, r.method, r.state) == (2, "general", "unknown")
    )
    total = sum(r.count for r in rows if (r.hidden, r.method) == (2, "general"))
    print(
        f"  2 hidden, general: {unknown} of {total} joint-frames unknown "
        f"({100 * unknown / total:.1f} %: hidden leaves, segments not determined to 3 deg)"
    )
    print(
        f"  target median <= 3 deg: {general.median_deg:.2f} "
        f"({'met' if general.median_deg <= 3 else 'MISSED'}); "
        f"p95 <= 8 deg: {general.p95_deg:.2f} ({'met' if general.p95_deg <= 8 else 'MISSED'})"
    )
    n_fast, n_slow = 2000, 60
    fast = {k: time_per_frame_ms(n_fast, k) for k in (0, 1, 2)}
    paper = time_per_frame_ms(n_fast, 1, method="paper")
    slow = {int(k): v for k, v in _baseline(n_slow).items()}
    print("time per frame of 10 markers (solve_poses, angles + quaternions included):")
    for k in (0, 1, 2):
        print(
            f"  {k} hidden: numba {fast[k]:.4f} ms   interpreted baseline {slow[k]:.3f} ms   "
            f"speed-up x{slow[k] / fast[k]:.0f}"
        )
    print(f"  1 hidden, paper closed forms: {paper:.4f} ms")
    one, tracked = single_frame_ms(300)
    print(
        f"  single-frame API, 2 hidden (dict in, PoseFrame out): solve_pose {one:.3f} ms, "
        f"PoseTracker.update {tracked:.3f} ms"
    )
    worst = max(fast.values())
    print(
        f"  target <= 0.2 ms (batched): worst {worst:.4f} ms "
        f"({'met' if worst <= 0.2 else 'MISSED'})"
    )


if __name__ == "__main__":
    main()
