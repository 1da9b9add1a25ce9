"""Joint angles from marker poses: exactness, occlusion recovery, states, batching, tracking."""

from __future__ import annotations

import itertools
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from puppetcap.evaluation.synthetic import (
    MarkerNoise,
    camera_in_front,
    noisy_marker_poses,
    observe,
    puppet_in_front,
    random_joint_rotations,
)
from puppetcap.formats.io import load_motion
from puppetcap.pose import JointState, PoseTracker, solve_pose, solve_poses
from puppetcap.pose.errors import PoseError
from puppetcap.rig import (
    Rig,
    forward_kinematics,
    joint_angles_from_rotations,
    joint_rotations_from_poses,
    load_rig,
    rig_pose_from_motion,
)
from puppetcap.skeleton.rotations import quaternion_from_matrix

CLIPS = (
    "cmu/bvh/10_04.bvh",
    "cmu/asfamc/11_01.amc",
    "bandai/dataset-1/data/dataset-1_kick_normal_001.bvh",
)


def rotation_error_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Geodesic angle between rotation matrices, accurate near zero (degrees)."""
    q = quaternion_from_matrix(np.swapaxes(a, -1, -2) @ b)
    return np.degrees(2.0 * np.arctan2(np.linalg.norm(q[..., 1:], axis=-1), np.abs(q[..., 0])))


@pytest.fixture(scope="module")
def humanoid() -> Rig:
    return load_rig("humanoid-10")


@pytest.fixture(scope="module")
def clip_poses(data_dir: Path, humanoid: Rig) -> np.ndarray:
    """camera_from_segment of 8 frames from each clip, shape (24, 10, 4, 4)."""
    out = []
    for clip in CLIPS:
        motion = load_motion(data_dir / clip)
        pose = rig_pose_from_motion(humanoid, motion)
        frames = np.linspace(0, pose.n_frames - 1, 8).astype(int)
        out.append(puppet_in_front(pose.world_from_segment[frames]))
    return np.concatenate(out)


def _markers(rig: Rig, cfm: np.ndarray, hidden: tuple[int, ...] = ()) -> dict[int, np.ndarray]:
    return {rig.marker_ids[s]: cfm[s] for s in range(rig.n_segments) if s not in hidden}


def _bridged(rig: Rig) -> list[int]:
    """Segments with a parent (or none: root) and at least one child: recoverable alone."""
    return [s for s in range(rig.n_segments) if rig.children(s)]


def _paper_cases(rig: Rig) -> list[int]:
    """Single hidden segments the paper's Eq. 7-10 cover: root, 3-DOF with a hinge child."""
    return [0] + [
        s
        for s in _bridged(rig)
        if rig.segments[s].dof == 3 and any(rig.segments[c].dof == 1 for c in rig.children(s))
    ]


def test_exact_angles_all_visible_and_single_hidden(humanoid: Rig, clip_poses: np.ndarray) -> None:
    cfm = clip_poses @ humanoid.segment_from_marker
    truth = joint_rotations_from_poses(humanoid, clip_poses)
    bridged = _bridged(humanoid)
    assert humanoid.names[bridged[0]] == "pelvis" and len(bridged) == 6
    for f in range(clip_poses.shape[0]):
        for hidden in [(), *((s,) for s in bridged)]:
            for method in ("general", "paper"):
                frame = solve_pose(humanoid, _markers(humanoid, cfm[f], hidden), method=method)
                expected = np.full(10, JointState.OBSERVED)
                expected[list(hidden)] = JointState.INFERRED
                assert list(frame.segment_states) == list(expected)
                err = rotation_error_deg(frame.parent_from_child[:, :3, :3], truth[f])
                assert err.max() < 1e-6, (f, hidden, method, err)
                assert np.allclose(frame.camera_from_segment, clip_poses[f], atol=1e-9)
                angles = joint_angles_from_rotations(humanoid, truth[f])
                assert np.allclose(np.exp(1j * frame.angles), np.exp(1j * angles), atol=1e-8), (
                    f,
                    hidden,
                    method,
                )
                if hidden:
                    # the paper has no closed form for the chest (3-DOF, 3-DOF children)
                    applies = method == "paper" and hidden[0] in _paper_cases(humanoid)
                    assert frame.paper_applied[hidden[0]] == applies
                # joint states: a joint is as good as the worse of its two segments
                for s, seg in enumerate(humanoid.segments):
                    worse = frame.segment_states[s]
                    if seg.parent >= 0:
                        worse = max(worse, frame.segment_states[seg.parent])
                    assert frame.states[s] == worse


def test_paper_and_general_agree_with_noise(humanoid: Rig, clip_poses: np.ndarray) -> None:
    rng = np.random.default_rng(7)
    cfm = noisy_marker_poses(clip_poses @ humanoid.segment_from_marker, MarkerNoise(), rng)
    truth = joint_rotations_from_poses(humanoid, clip_poses)
    gaps = []
    errors = []
    assert [humanoid.names[s] for s in _paper_cases(humanoid)] == [
        "pelvis", "upper_arm_l", "upper_arm_r", "thigh_l", "thigh_r",
    ]  # fmt: skip
    for f in range(clip_poses.shape[0]):
        for s in _paper_cases(humanoid):
            obs = _markers(humanoid, cfm[f], (s,))
            paper = solve_pose(humanoid, obs, method="paper")
            general = solve_pose(humanoid, obs, method="general")
            assert paper.paper_applied[s] and not general.paper_applied.any()
            joints = [s, *humanoid.children(s)]
            gaps.append(
                rotation_error_deg(
                    paper.parent_from_child[joints, :3, :3],
                    general.parent_from_child[joints, :3, :3],
                )
            )
            errors.append(
                rotation_error_deg(general.parent_from_child[joints, :3, :3], truth[f][joints])
            )
    gap = np.concatenate(gaps)
    err = np.concatenate(errors)
    # both recover the hidden joints; they use the same constraints, so they stay close
    assert np.median(gap) < 2.0 and np.median(err) < 4.0, (np.median(gap), np.median(err))
    assert np.percentile(err, 95) < 15.0


def test_hidden_leaf_is_unknown_without_prior_and_predicted_with_one(
    humanoid: Rig, clip_poses: np.ndarray
) -> None:
    cfm = clip_poses[0] @ humanoid.segment_from_marker
    fore = humanoid.index("forearm_l")
    frame = solve_pose(humanoid, _markers(humanoid, cfm, (fore,)))
    assert frame.segment_states[fore] == JointState.UNKNOWN
    assert np.all(np.isnan(frame.angles[fore])) and np.all(np.isnan(frame.quaternions[fore]))
    assert np.all(np.isnan(frame.camera_from_segment[fore]))
    assert np.all(np.isfinite(np.delete(frame.angles, fore, axis=0)))
    full = solve_pose(humanoid, _markers(humanoid, cfm))
    predicted = solve_pose(humanoid, _markers(humanoid, cfm, (fore,)), prior=full)
    assert predicted.segment_states[fore] == JointState.PREDICTED
    assert np.allclose(predicted.angles[fore], full.angles[fore])


def test_everything_hidden_is_unknown(humanoid: Rig) -> None:
    frame = solve_pose(humanoid, {})
    assert np.all(frame.states == JointState.UNKNOWN)
    assert np.all(np.isnan(frame.angles))
    # markers of other rigs / unknown ids are ignored
    frame = solve_pose(humanoid, {99: np.eye(4)})
    assert np.all(frame.states == JointState.UNKNOWN)


def test_undetermined_twist_is_not_reported_as_inferred(clip_poses: np.ndarray) -> None:
    humanoid = load_rig("humanoid-10")
    # a variant whose forearms are ball joints: a hidden upper arm then only has its
    # forearm's joint position to go by, which leaves its twist about the bone free
    fore = humanoid.index("forearm_l")
    segments = list(humanoid.segments)
    segments[fore] = replace(segments[fore], dof=3, axis=np.zeros(3), limits=None)
    rig = humanoid.with_segments(tuple(segments), name="ball-elbows")
    upper = rig.index("upper_arm_l")
    cfm = clip_poses[3] @ rig.segment_from_marker
    frame = solve_pose(rig, _markers(rig, cfm, (upper,)))
    assert frame.segment_states[upper] == JointState.UNKNOWN
    assert frame.states[fore] == JointState.UNKNOWN
    full = solve_pose(rig, _markers(rig, cfm))
    with_prior = solve_pose(rig, _markers(rig, cfm, (upper,)), prior=full)
    assert with_prior.segment_states[upper] == JointState.PREDICTED
    # the bone direction is still right: the upper arm points at the seen elbow
    bone = with_prior.camera_from_segment[upper, :3, :3] @ rig.segments[fore].position
    seen_bone = clip_poses[3][fore, :3, 3] - clip_poses[3][upper, :3, 3]
    assert np.allclose(bone, seen_bone, atol=1e-7)
    # and the chest, hidden alone, is fixed by both shoulders
    chest = rig.index("chest")
    assert (
        solve_pose(rig, _markers(rig, cfm, (chest,))).segment_states[chest] == JointState.INFERRED
    )


def test_batched_solve_matches_single_frames(humanoid: Rig, clip_poses: np.ndarray) -> None:
    rng = np.random.default_rng(11)
    cfm = noisy_marker_poses(clip_poses @ humanoid.segment_from_marker, MarkerNoise(), rng)
    hidden = [tuple(rng.choice(10, size=k, replace=False)) for k in rng.integers(0, 4, len(cfm))]
    batch_in = cfm.copy()
    for f, h in enumerate(hidden):
        batch_in[f, list(h)] = np.nan
    for method in ("general", "paper"):
        batch = solve_poses(humanoid, batch_in, method=method)
        for f, h in enumerate(hidden):
            one = solve_pose(humanoid, _markers(humanoid, cfm[f], h), method=method)
            assert np.array_equal(batch.states[f], one.states)
            assert np.allclose(batch.angles[f], one.angles, equal_nan=True)


def test_bad_input_is_a_pose_error(humanoid: Rig) -> None:
    with pytest.raises(PoseError, match="method: expected one of general, paper, found 'fast'"):
        solve_pose(humanoid, {}, method="fast")
    with pytest.raises(PoseError, match=r"camera_from_marker\[3\]: expected a finite 4x4"):
        solve_pose(humanoid, {3: np.eye(3)})
    with pytest.raises(PoseError, match="expected shape"):
        solve_poses(humanoid, np.zeros((2, 9, 4, 4)))


def test_lamp_rig_full_pipeline() -> None:
    lamp = load_rig("lamp-4")
    rng = np.random.default_rng(5)
    joints = random_joint_rotations(lamp, 40, rng, spread=0.5)
    world = forward_kinematics(lamp, joints, np.zeros(3))
    camera = camera_in_front([0.0, 0.12, 0.0], distance=0.7, height=0.2)
    cfm = observe(lamp, camera, world)
    truth = joint_rotations_from_poses(lamp, camera @ world)
    for f in range(40):
        for hidden in [(), (1,), (2,)]:
            frame = solve_pose(lamp, _markers(lamp, cfm[f], hidden))
            assert np.all(frame.states <= JointState.INFERRED)
            err = rotation_error_deg(frame.parent_from_child[:, :3, :3], truth[f])
            assert err.max() < 1e-6, (f, hidden, err)
        # nothing below the shade; and the base's only child is a ball joint, whose joint
        # position leaves the base free to turn about it
        for hidden in (3, 0):
            frame = solve_pose(lamp, _markers(lamp, cfm[f], (hidden,)))
            assert frame.segment_states[hidden] == JointState.UNKNOWN
    # noisy and any two hidden: only (base, upper arm) is determinable (the shade's joint
    # fixes the hinge); the others are unknown. The shade's marker faces up, seen at ~70
    # degrees from its normal, so it is noisy (~3.5x the frontal noise).
    noisy = noisy_marker_poses(cfm, MarkerNoise(), rng)
    errors = []
    for f, hidden in itertools.product(range(40), itertools.combinations(range(3), 2)):
        frame = solve_pose(lamp, _markers(lamp, noisy[f], hidden))
        ok = frame.states == JointState.INFERRED
        errors.append(rotation_error_deg(frame.parent_from_child[ok, :3, :3], truth[f][ok]))
    assert sum(e.size for e in errors) == 2 * 40
    assert np.median(np.concatenate(errors)) < 8.0


def test_tracker_predicts_a_hidden_leaf_then_gives_up(data_dir: Path, humanoid: Rig) -> None:
    motion = load_motion(data_dir / "cmu/bvh/10_04.bvh").slice_frames(200, 290)
    pose = rig_pose_from_motion(humanoid, motion)
    cfs = puppet_in_front(pose.world_from_segment)
    cfm = cfs @ humanoid.segment_from_marker
    truth = joint_rotations_from_poses(humanoid, cfs)
    fore = humanoid.index("forearm_l")
    tracker = PoseTracker(humanoid, max_predicted_frames=10)
    states = []
    errors = []
    for f in range(cfm.shape[0]):
        hidden = (fore,) if f >= 30 else ()
        frame = tracker.update(_markers(humanoid, cfm[f], hidden))
        states.append(frame.segment_states[fore])
        if frame.segment_states[fore] != JointState.UNKNOWN:
            errors.append(rotation_error_deg(frame.parent_from_child[fore, :3, :3], truth[f, fore]))
        assert np.all(np.delete(frame.segment_states, fore) == JointState.OBSERVED)
    assert states[:30] == [JointState.OBSERVED] * 30
    assert states[30:40] == [JointState.PREDICTED] * 10
    assert all(s == JointState.UNKNOWN for s in states[40:])
    assert max(errors[:32]) < 5.0  # the first predicted frames are close (120 fps)


def test_tracker_reset_forgets_the_prior(humanoid: Rig, clip_poses: np.ndarray) -> None:
    cfm = clip_poses[0] @ humanoid.segment_from_marker
    fore = humanoid.index("forearm_l")
    tracker = PoseTracker(humanoid)
    tracker.update(_markers(humanoid, cfm))
    assert tracker.predict() is not None
    tracker.reset()
    assert tracker.predict() is None
    frame = tracker.update(_markers(humanoid, cfm, (fore,)))
    assert frame.segment_states[fore] == JointState.UNKNOWN
