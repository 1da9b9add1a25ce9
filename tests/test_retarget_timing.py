"""``--timing``: re-time a motion to a puppet track along a DTW path.

The track is made from the motion itself, played at a different, changing tempo (slow
start, fast end), so the right answer is known: the warped motion must show, in each track
frame, the motion frame the track was made from.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from puppetcap.cli import main
from puppetcap.formats.gltf import load_gltf_skeleton, read_animation
from puppetcap.formats.io import load_motion
from puppetcap.motiondb.build import motion_angles
from puppetcap.pose.trackfile import Track, TrackFrame, write_track
from puppetcap.retarget.errors import RetargetError
from puppetcap.retarget.timewarp import dtw_path, sample_motion, warp_to_track
from puppetcap.rig import load_rig
from puppetcap.skeleton.kinematics import resample

FPS = 30.0


def tempo_curve(n_track: int, n_motion: int) -> np.ndarray:
    """Motion frame (at FPS) shown at each track frame: slow, then twice as fast."""
    u = np.linspace(0.0, 1.0, n_track)
    return (n_motion - 1) * (0.35 * u + 0.65 * u**2)


def make_track(path: Path, angles: np.ndarray, curve: np.ndarray, rig_name: str) -> None:
    i0 = np.floor(curve).astype(int)
    i1 = np.minimum(i0 + 1, len(angles) - 1)
    w = (curve - i0)[:, None, None]
    warped = (1 - w) * angles[i0] + w * angles[i1]  # small steps: linear is fine
    frames = tuple(TrackFrame(k / FPS, (), warped[k].astype(np.float64)) for k in range(len(curve)))
    write_track(path, Track(rig_name, FPS, frames))


def test_warp_follows_the_track_tempo(data_dir: Path, tmp_path: Path) -> None:
    motion = resample(load_motion(data_dir / "cmu/bvh/35_05.bvh").slice_frames(1, 361), FPS)
    rig = load_rig("humanoid-10")
    angles = np.asarray(motion_angles(rig, motion, FPS))
    curve = tempo_curve(120, len(angles))  # 4 s of puppet input for a 3 s motion
    track_file = tmp_path / "track.json"
    make_track(track_file, angles, curve, "humanoid-10")
    result = warp_to_track(motion, track_file)
    assert result.motion.n_frames == len(curve)
    assert result.motion.frame_time == pytest.approx(1 / FPS)
    assert np.all(np.diff(result.source_frames) >= 0)
    # Matched frames follow the tempo curve (a walk repeats itself every ~1.1 s, so this
    # also checks the path did not jump to the next cycle); 3 frames = 0.1 s.
    err = np.abs(result.source_frames - curve)
    assert np.median(err) < 1.5 and err.max() < 4.0, (np.median(err), err.max())
    # The warped motion's poses are the motion's poses at those frames.
    expected = sample_motion(motion, curve, 1 / FPS)
    hips = motion.skeleton.index("Hips")
    root_err = np.abs(
        expected.local_translations[:, hips] - result.motion.local_translations[:, hips]
    )
    assert np.median(root_err) * motion.skeleton.metres_per_unit < 0.03


def test_dtw_path_is_monotone_and_subsequence() -> None:
    rng = np.random.default_rng(3)
    clip = np.cumsum(rng.normal(size=80))
    query = clip[20:50:2]  # a twice-as-fast excerpt
    cost = np.abs(query[:, None] - clip[None, :])
    path, total = dtw_path(cost)
    assert path[0, 0] == 0 and path[-1, 0] == len(query) - 1
    assert np.all(np.diff(path, axis=0) >= 0) and np.all(np.diff(path, axis=0).sum(1) >= 1)
    assert abs(path[0, 1] - 20) <= 1 and abs(path[-1, 1] - 48) <= 1
    assert total == pytest.approx(cost[path[:, 0], path[:, 1]].sum())


def test_cli_timing(data_dir: Path, tmp_path: Path) -> None:
    walk = data_dir / "cmu/bvh/35_05.bvh"
    motion = resample(load_motion(walk).slice_frames(1), FPS)
    rig = load_rig("humanoid-10")
    angles = np.asarray(motion_angles(rig, motion, FPS))
    curve = tempo_curve(90, 60)
    track_file = tmp_path / "track.json"
    make_track(track_file, angles, curve, "humanoid-10")
    out = tmp_path / "slow.glb"
    model = data_dir / "models/Xbot.glb"
    assert (
        main(
            ["retarget", str(walk), "--to", str(model), "-o", str(out), "--timing", str(track_file)]
        )
        == 0
    )
    doc, rig_gltf = load_gltf_skeleton(out)
    assert read_animation(doc, rig_gltf, fps=FPS).n_frames == 90
    empty = tmp_path / "empty.json"
    write_track(empty, Track("humanoid-10", FPS, (TrackFrame(0.0, ()),)))
    with pytest.raises(RetargetError, match="fewer than two frames"):
        warp_to_track(motion, empty)
