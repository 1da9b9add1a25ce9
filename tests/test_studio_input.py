"""Synthetic puppet input through the virtual studio and the real tracker (``--via studio``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from puppetcap.evaluation.retrieval import (
    HumanModel,
    observe_direct,
    puppet_query,
    synthesise_input,
)
from puppetcap.evaluation.retrieval import camera_from_world as direct_camera_from_world
from puppetcap.evaluation.studio_input import observe_studio, occlusion_mask, studio_query
from puppetcap.formats.io import load_motion
from puppetcap.motiondb.build import motion_angles
from puppetcap.pose import JointState, solve_poses
from puppetcap.retrieval.features import root_angles_in_world
from puppetcap.rig import load_rig
from puppetcap.rig.kinematics import joint_rotations_from_angles
from puppetcap.sim.errors import SimError
from puppetcap.sim.studio import Studio, StudioSettings

FPS = 30.0
#: The puppeteer of these tracking tests holds the puppet facing the camera on average (the
#: turn to show the markers is tested in tests/retrieval/test_retrieval_eval.py).
FACING = HumanModel(turn_to_camera=False)


@pytest.fixture(scope="module")
def rig():
    return load_rig("humanoid-10")


@pytest.fixture(scope="module")
def kick(rig, data_dir: Path) -> np.ndarray:
    """The CMU soccer kick 10_01 in rig joint angles at 30 fps."""
    return motion_angles(rig, load_motion(data_dir / "cmu/bvh/10_01.bvh"), FPS)


def _angle_error_deg(rig, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angle between joint rotations ``a`` and ``b`` (..., n_segments, 3) radians."""
    ra = joint_rotations_from_angles(rig, a)
    rb = joint_rotations_from_angles(rig, b)
    cos = (np.trace(np.swapaxes(ra, -1, -2) @ rb, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def test_studio_from_joint_angles_renders_each_pose_as_a_still(rig, kick) -> None:
    poses = kick[[20, 60, 100]]
    hidden = np.zeros((3, rig.n_segments), dtype=bool)
    hidden[1, rig.index("forearm_l")] = True
    studio = Studio.from_joint_angles(
        rig, poses, FPS, StudioSettings(supersample=1), stills=True, hidden=hidden
    )
    assert studio.n_frames == 3 and studio.blur_samples == 1
    frames = list(studio.frames())
    assert [k for _, k in frames] == [0, 1, 2]
    assert frames[0][0].shape == (480, 640, 3)
    truth = studio.ground_truth
    assert truth is not None
    np.testing.assert_array_equal(truth.hidden, hidden)
    assert not truth.visible[1, rig.index("forearm_l")]
    assert truth.visible.sum() >= 3 * 5
    # the ground truth's joints (the root relative to the camera aside) are the poses given
    error = _angle_error_deg(rig, truth.joint_angles, poses)[:, 1:]
    assert error.max() < 0.5


def test_studio_from_world_poses_checks_shapes(rig, kick) -> None:
    with pytest.raises(SimError, match="world_from_segment"):
        Studio.from_world_poses(rig, np.zeros((2, 3, 4, 4)), FPS, StudioSettings())
    with pytest.raises(SimError, match="hidden"):
        Studio.from_joint_angles(
            rig, kick[:2], FPS, StudioSettings(), stills=True, hidden=np.zeros((3, 10), bool)
        )
    # a video at the poses' own rate: one frame per pose
    video = Studio.from_joint_angles(rig, kick[:7], FPS, StudioSettings(fps=FPS))
    assert video.n_frames == 7 and video.blur_samples == StudioSettings().blur_samples


def test_occlusion_mask_never_hides_the_root() -> None:
    rng = np.random.default_rng(4)
    per_frame = occlusion_mask(50, 10, 2, True, rng)
    assert (per_frame.sum(axis=1) == 2).all() and not per_frame[:, 0].any()
    assert len({tuple(np.flatnonzero(row)) for row in per_frame}) > 5
    fixed = occlusion_mask(20, 10, 3, False, rng)
    assert (fixed == fixed[0]).all() and fixed[0].sum() == 3 and not fixed[0, 0]


def test_keyframes_through_the_studio_match_the_direct_path(rig, kick) -> None:
    puppet = synthesise_input(kick, FPS, rig, "keyframe", np.random.default_rng(7), FACING)
    studio = observe_studio(rig, puppet, FPS, "keyframe", 0, np.random.default_rng(8))
    direct_cfm = observe_direct(rig, puppet, 0, np.random.default_rng(9))
    direct = np.asarray(solve_poses(rig, direct_cfm).angles)
    direct[:, 0] = root_angles_in_world(
        direct[:, 0], direct_camera_from_world(HumanModel())[:3, :3]
    )
    assert studio.angles.shape == puppet.shape
    # the tracker sees most markers; what it reports agrees with the input and with the
    # direct path
    assert studio.detected.sum() >= 0.5 * puppet.shape[0] * rig.n_segments
    both = studio.known & np.all(np.isfinite(direct), axis=2)
    assert both[:, 1:].sum() >= 10
    to_direct = _angle_error_deg(rig, studio.angles, direct)[both]
    to_input = _angle_error_deg(rig, studio.angles, puppet)[studio.known]
    assert np.median(to_direct) < 3.0 and np.median(to_input) < 3.0
    assert np.percentile(to_input, 90) < 15.0
    # unknown joints are NaN, known ones finite
    assert np.isnan(studio.angles[~studio.known]).all()
    assert np.isfinite(studio.angles[studio.known]).all()


def test_hidden_markers_are_not_seen_and_come_back_inferred_or_unknown(rig, kick) -> None:
    puppet = synthesise_input(kick, FPS, rig, "keyframe", np.random.default_rng(3), FACING)
    obs = observe_studio(rig, puppet, FPS, "keyframe", 2, np.random.default_rng(5))
    assert (obs.hidden.sum(axis=1) == 2).all() and not obs.hidden[:, 0].any()
    assert not (obs.hidden & obs.detected).any()
    parents = rig.parents
    for f, s in zip(*np.nonzero(obs.hidden), strict=True):
        assert obs.states[f, s] in (JointState.INFERRED, JointState.UNKNOWN)
        for child in np.flatnonzero(parents == s):
            assert obs.states[f, child] != JointState.OBSERVED
    assert (obs.states == JointState.INFERRED).any()
    query = obs.query("keyframe")
    np.testing.assert_array_equal(query.known, obs.known)
    assert (query.angles[~query.known] == 0).all()


def test_continuous_input_is_tracked_as_a_video(rig, kick) -> None:
    puppet = synthesise_input(kick, FPS, rig, "continuous", np.random.default_rng(2), FACING)[:8]
    settings = StudioSettings(supersample=1, blur_samples=2)
    query = studio_query(rig, puppet, FPS, "continuous", 1, np.random.default_rng(6), settings)
    assert query.mode == "continuous" and query.angles.shape == puppet.shape
    assert query.known[:, 0].all() and query.known.mean() > 0.7
    error = _angle_error_deg(rig, query.angles, puppet)[:, 1:][query.known[:, 1:]]
    assert np.median(error) < 4.0


def test_interleaved_motion_blur_tracks_like_rendering_each_instant(rig, kick) -> None:
    puppet = synthesise_input(kick, FPS, rig, "continuous", np.random.default_rng(2), FACING)[30:40]
    queries = [
        observe_studio(
            rig,
            puppet,
            FPS,
            "continuous",
            0,
            np.random.default_rng(6),
            StudioSettings(blur_samples=2, supersample=2, interleaved_blur=interleaved),
        )
        for interleaved in (True, False)
    ]
    both = queries[0].known & queries[1].known
    assert both.mean() > 0.7
    assert (queries[0].detected == queries[1].detected).mean() > 0.9
    error = _angle_error_deg(rig, queries[0].angles, queries[1].angles)[both]
    assert np.median(error) < 0.5


def test_eval_puppet_query_via_studio_agrees_with_direct(rig, kick) -> None:
    # the same seed gives the same synthetic input; the two observations of it agree,
    # the root's orientation in the world included
    studio = puppet_query(rig, kick, FPS, "keyframe", 0, "studio", np.random.default_rng(11))
    direct = puppet_query(rig, kick, FPS, "keyframe", 0, "direct", np.random.default_rng(11))
    assert studio.mode == "keyframe" and studio.angles.shape == direct.angles.shape
    assert direct.known.all() and studio.known[:, 0].all()
    error = _angle_error_deg(rig, studio.angles, direct.angles)
    assert np.median(error[:, 0]) < 3.0 and np.median(error[studio.known]) < 3.0
