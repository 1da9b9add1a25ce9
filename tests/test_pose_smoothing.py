"""Zero-phase smoothing of recorded tracks: less error, no lag, gaps kept (real CMU walk)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from puppetcap.formats.io import load_motion
from puppetcap.motiondb.build import motion_angles
from puppetcap.pose.errors import PoseError
from puppetcap.pose.smoothing import smooth_recorded_angles
from puppetcap.rig.kinematics import joint_rotations_from_angles
from puppetcap.rig.model import load_rig

FPS = 30.0


@pytest.fixture(scope="module")
def rig():
    return load_rig("humanoid-10")


@pytest.fixture(scope="module")
def walk(rig, data_dir: Path) -> np.ndarray:
    return motion_angles(rig, load_motion(data_dir / "cmu" / "bvh" / "10_04.bvh"), FPS)[:150]


def _error_deg(rig, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ra, rb = joint_rotations_from_angles(rig, a), joint_rotations_from_angles(rig, b)
    cos = (np.trace(np.swapaxes(ra, -1, -2) @ rb, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def _noisy(rig, walk: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The walk with 2 degrees of jitter and a 25-degree jump in 3 % of the joints' frames."""
    noisy = walk + np.radians(rng.normal(0.0, 2.0, size=walk.shape))
    jump = rng.random(walk.shape[:2]) < 0.03
    noisy[jump] += np.radians(25.0) * rng.choice([-1.0, 1.0], size=(int(jump.sum()), 3))
    for s, seg in enumerate(rig.segments):
        if seg.dof == 1:
            noisy[:, s, 1:] = 0.0
    return noisy


def test_smoothing_removes_jitter_and_jumps_without_lag(rig, walk) -> None:
    times = np.arange(len(walk)) / FPS
    noisy = _noisy(rig, walk, np.random.default_rng(0))
    smoothed = smooth_recorded_angles(rig, noisy, times)
    raw_error = _error_deg(rig, noisy, walk)
    error = _error_deg(rig, smoothed, walk)
    assert np.median(error) < 0.6 * np.median(raw_error)
    assert np.percentile(error, 99) < 0.4 * np.percentile(raw_error, 99)
    # zero phase: clean motion comes back in place (a little flattened), not late
    clean = smooth_recorded_angles(rig, walk, times)
    in_place = np.median(_error_deg(rig, clean, walk))
    late = np.median(_error_deg(rig, clean[2:], walk[:-2]))
    early = np.median(_error_deg(rig, clean[:-2], walk[2:]))
    assert in_place < 1.0 and in_place < 0.6 * min(late, early)


def test_unknown_joints_stay_unknown_and_runs_are_not_bridged(rig, walk) -> None:
    angles = walk[:40].copy()
    angles[:, 3] = 0.3
    angles[20:, 3] = -0.5  # forearm_l: one value before the gap, another after
    angles[18:22, 3] = np.nan
    angles[5, 6] = np.nan
    smoothed = smooth_recorded_angles(rig, angles, np.arange(40) / FPS)
    np.testing.assert_array_equal(np.isnan(smoothed), np.isnan(angles))
    np.testing.assert_allclose(smoothed[:18, 3, 0], 0.3, atol=1e-9)
    np.testing.assert_allclose(smoothed[22:, 3, 0], -0.5, atol=1e-9)


def test_heading_through_half_a_turn_and_any_frame_rate(rig, walk) -> None:
    # the root turns through 180 degrees: quaternion signs flip, the smoothing must not
    n = 120
    angles = np.repeat(walk[:1], n, axis=0)
    angles[:, 0, 0] = np.linspace(2.0, 4.3, n)
    angles[:, 0] = (angles[:, 0] + np.pi) % (2 * np.pi) - np.pi
    smoothed = smooth_recorded_angles(rig, angles, np.arange(n) / FPS)
    error = _error_deg(rig, smoothed, angles)
    assert error[6:-6].max() < 0.05  # a steady turn is kept exactly; the ends lean inwards
    assert error.max() < 2.0
    # the same motion at 60 fps with the spans in seconds: the same smoothing
    fast = walk[np.repeat(np.arange(60), 2)]
    fine = smooth_recorded_angles(rig, fast, np.arange(120) / 60.0)
    coarse = smooth_recorded_angles(rig, walk[:60], np.arange(60) / FPS)
    assert np.median(_error_deg(rig, fine[::2], coarse)) < 1.0


def test_smoothing_checks_its_input(rig, walk) -> None:
    with pytest.raises(PoseError, match="times"):
        smooth_recorded_angles(rig, walk[:10], np.arange(9) / FPS)
    with pytest.raises(PoseError, match="increase"):
        smooth_recorded_angles(rig, walk[:3], np.array([0.0, 0.1, 0.1]))
