"""Rig calibration from a synthetic capture of a perturbed puppet with marker noise."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from puppetcap.cli import main
from puppetcap.evaluation.synthetic import (
    MarkerNoise,
    camera_in_front,
    observe,
    random_joint_rotations,
)
from puppetcap.pose.trackfile import MarkerObservation, Track, TrackFrame, write_track
from puppetcap.rig import Rig, forward_kinematics, load_rig
from puppetcap.rig.calibrate import (
    RecordingSplitter,
    calibrate_rig,
    recording_progress,
    still_frames,
)
from puppetcap.rig.errors import RigError
from puppetcap.skeleton.rotations import matrix_angle, matrix_from_axis_angle

N_REST, N_MOVED = 30, 90


def _turn(rng: np.random.Generator, sigma: float) -> np.ndarray:
    v = rng.normal(size=3) * sigma
    return matrix_from_axis_angle(v, np.linalg.norm(v))


def perturbed(rig: Rig, rng: np.random.Generator) -> Rig:
    """The 'real' puppet: bones +-10 %, markers glued 3 mm / 4 deg off, hinges 3 deg off.

    The root marker is left alone: it defines the root frame, so no capture can tell
    where it is relative to that frame.
    """
    segments = list(rig.segments)
    for s, seg in enumerate(segments):
        if seg.parent < 0:
            continue
        sfm = seg.segment_from_marker.copy()
        sfm[:3, 3] += rng.normal(size=3) * 0.003
        sfm[:3, :3] = _turn(rng, np.radians(4)) @ sfm[:3, :3]
        axis = _turn(rng, np.radians(3)) @ seg.axis if seg.dof == 1 else seg.axis
        segments[s] = replace(
            seg, position=seg.position * rng.uniform(0.9, 1.1), segment_from_marker=sfm, axis=axis
        )
    for s, seg in enumerate(segments):  # lengths follow the child joints along the bone
        for c in rig.children(s):
            along = float(segments[c].position @ seg.direction)
            if along > 0.9 * np.linalg.norm(segments[c].position):
                segments[s] = replace(segments[s], length=along)
    return rig.with_segments(tuple(segments), name="real-puppet")


def capture(rig: Rig, rng: np.random.Generator, n_moved: int = N_MOVED) -> np.ndarray:
    """Held in the rest pose (slightly moving hands), then moved through random poses."""
    n = N_REST + n_moved
    joints = np.broadcast_to(np.eye(3), (n, rig.n_segments, 3, 3)).copy()
    for f in range(N_REST):
        joints[f, 0] = _turn(rng, 0.15)
    if n_moved:
        joints[N_REST:] = random_joint_rotations(rig, n_moved, rng, spread=0.5)
        yaw = rng.uniform(-0.8, 0.8, n_moved)
        joints[N_REST:, 0] = matrix_from_axis_angle(np.broadcast_to([0, 1, 0], (n_moved, 3)), yaw)
    root = np.array([0.0, 0.15, 0.0]) + rng.normal(size=(n, 3)) * 0.01
    camera = camera_in_front([0.0, 0.15, 0.0], distance=0.6)
    return observe(rig, camera, forward_kinematics(rig, joints, root), MarkerNoise(), rng)


def _perpendicular(v: np.ndarray, axis: np.ndarray) -> np.ndarray:
    return v - (v @ axis) * axis


def test_calibrate_cli_recovers_lengths_and_marker_offsets(tmp_path: Path, capsys) -> None:
    rng = np.random.default_rng(2024)
    nominal = load_rig("humanoid-10")
    real = perturbed(nominal, rng)
    cfm = capture(real, rng)
    frames = tuple(
        TrackFrame(
            f / 30.0,
            tuple(MarkerObservation(real.marker_ids[s], cfm[f, s], 0.3) for s in range(10)),
        )
        for f in range(cfm.shape[0])
    )
    track = tmp_path / "capture.json"
    write_track(track, Track("humanoid-10", 30.0, frames))
    out = tmp_path / "my-puppet.yaml"
    code = main(["rig", "calibrate", str(track), "--rig", "humanoid-10", "-o", str(out),
                 "--rest-frames", str(N_REST), "--name", "my-puppet"])  # fmt: skip
    assert code == 0
    assert "30 rest + 90 moved frames" in capsys.readouterr().out
    calibrated = load_rig(out)
    assert calibrated.name == "my-puppet"
    worst_nominal = 0.0
    for true, got, nom in zip(real.segments, calibrated.segments, nominal.segments, strict=True):
        if true.parent < 0:
            continue
        pos_err = got.position - true.position
        marker_err = got.segment_from_marker[:3, 3] - true.segment_from_marker[:3, 3]
        if true.dof == 1:
            # a hinge's position along its axis moves no marker: only the rest is measurable
            pos_err = _perpendicular(pos_err, true.axis)
            marker_err = _perpendicular(marker_err, true.axis)
            assert np.degrees(np.arccos(min(1.0, abs(got.axis @ true.axis)))) < 2.5, true.name
        assert np.linalg.norm(pos_err) < 2.5e-3, (true.name, pos_err)
        assert np.linalg.norm(marker_err) < 3e-3, (true.name, marker_err)
        rot_err = matrix_angle(got.segment_from_marker[:3, :3], true.segment_from_marker[:3, :3])
        assert np.degrees(rot_err) < 1.0, true.name
        worst_nominal = max(worst_nominal, float(np.linalg.norm(nom.position - true.position)))
        if true.name in ("upper_arm_l", "upper_arm_r", "thigh_l", "thigh_r"):
            assert abs(got.length - true.length) < 2.5e-3, true.name
    assert worst_nominal > 5e-3  # the nominal rig was clearly off


def test_rest_pose_only_calibrates_marker_orientations() -> None:
    rng = np.random.default_rng(7)
    nominal = load_rig("humanoid-10")
    real = perturbed(nominal, rng)
    report = calibrate_rig(nominal, capture(real, rng, n_moved=0), N_REST)
    assert report.n_moved_frames == 0 and np.all(np.isnan(report.joint_residual))
    for true, got, nom in zip(real.segments, report.rig.segments, nominal.segments, strict=True):
        assert np.allclose(got.position, nom.position)
        rot_err = matrix_angle(got.segment_from_marker[:3, :3], true.segment_from_marker[:3, :3])
        assert np.degrees(rot_err) < 1.0, true.name


def test_marker_never_seen_with_the_root_at_rest() -> None:
    rng = np.random.default_rng(1)
    rig = load_rig("humanoid-10")
    cfm = capture(rig, rng, n_moved=0)
    cfm[:, rig.index("shin_r")] = np.nan
    with pytest.raises(RigError, match=r"marker 9 \(shin_r\) is never seen together with the root"):
        calibrate_rig(rig, cfm, N_REST)


def test_extra_markers_placed_from_a_few_views() -> None:
    """A multi-face rig: each extra marker's offset found from 8 views with its primary."""
    rng = np.random.default_rng(5)
    nominal = load_rig("humanoid-10x2")
    # the real puppet: every extra marker glued 3 mm / 4 deg off its nominal place
    segments = []
    for seg in nominal.segments:
        extras = []
        for m in seg.extra_markers:
            sfm = m.segment_from_marker.copy()
            sfm[:3, 3] += rng.normal(size=3) * 0.003
            sfm[:3, :3] = _turn(rng, np.radians(4)) @ sfm[:3, :3]
            extras.append(replace(m, segment_from_marker=sfm))
        segments.append(replace(seg, extra_markers=tuple(extras)))
    real = nominal.with_segments(tuple(segments), name="real")
    n_rest, n = 20, 8
    joints = np.broadcast_to(np.eye(3), (n_rest + n, real.n_segments, 3, 3)).copy()
    for f in range(n_rest):
        joints[f, 0] = _turn(rng, 0.15)
    joints[n_rest:] = random_joint_rotations(real, n, rng, spread=0.4)
    root = np.array([0.0, 0.15, 0.0]) + rng.normal(size=(n_rest + n, 3)) * 0.01
    camera = camera_in_front([0.0, 0.15, 0.0], distance=0.6)
    world = forward_kinematics(real, joints, root)
    noisy = camera @ world[:, real.marker_segments] @ real.all_segment_from_marker
    for f in range(n_rest + n):
        for k in range(real.n_markers):
            noisy[f, k, :3, :3] = _turn(rng, np.radians(0.3)) @ noisy[f, k, :3, :3]
            noisy[f, k, :3, 3] += rng.normal(size=3) * 2e-4
    noisy[:n_rest, 10:] = np.nan  # the extra faces show only in the 8 moved views
    noisy[n_rest : n_rest + 2, 12] = np.nan  # and marker 12 in 6 of them
    report = calibrate_rig(nominal, noisy[:, :10], n_rest, extra_camera_from_marker=noisy[:, 10:])
    assert list(report.extra_views) == [8, 8, 6, 8, 8, 8, 8, 8, 8, 8]
    # the extra markers sit where they are relative to their segment's primary marker
    # (the segment frame itself is what steps 1-3 calibrate)
    for (s, want), (_, got) in zip(real.markers[10:], report.rig.markers[10:], strict=True):
        true_rel = np.linalg.inv(real.segment_from_marker[s]) @ want.segment_from_marker
        rel = np.linalg.inv(report.rig.segment_from_marker[s]) @ got.segment_from_marker
        turn = np.degrees(matrix_angle(true_rel[:3, :3], rel[:3, :3]))
        moved = np.linalg.norm(true_rel[:3, 3] - rel[:3, 3])
        assert turn < 0.5 and moved < 0.0005, (got.marker_id, turn, moved)
        # and they moved from the rig file's place towards the real one
        nominal_marker = nominal.marker(got.marker_id)
        assert nominal_marker is not None
        before = np.linalg.inv(nominal.segment_from_marker[s]) @ nominal_marker.segment_from_marker
        assert np.linalg.norm(true_rel[:3, 3] - before[:3, 3]) > moved
    # a marker never seen with its primary keeps its place and is reported
    noisy[:, 15] = np.nan
    report = calibrate_rig(nominal, noisy[:, :10], n_rest, extra_camera_from_marker=noisy[:, 10:])
    assert report.extra_unseen == (15,)
    assert np.array_equal(
        report.rig.marker(15).segment_from_marker, nominal.marker(15).segment_from_marker
    )


def test_still_frames_end_where_the_limbs_move() -> None:
    """The rest pose ends where two markers turn, not at one flipped marker pose."""
    rng = np.random.default_rng(3)
    rig = load_rig("humanoid-10")
    cfm = capture(rig, rng)  # N_REST still frames (hands shaking slightly), then moves
    flipped = cfm.copy()
    flipped[5, 4, :3, :3] = flipped[5, 4, :3, :3] @ matrix_from_axis_angle(
        np.array([1.0, 0.0, 0.0]), np.radians(40)
    )
    flipped[7, 0] = np.nan  # the root marker unseen in one frame
    found = still_frames(flipped, N_REST + 40)
    assert N_REST - 3 <= found <= N_REST
    assert still_frames(flipped, 10) == 10  # never more than asked for


def test_the_recording_split_counts_frames_at_any_frame_rate() -> None:
    """The studio's split (``RecordingSplitter``): the rest pose lasts until the puppet moves,
    whatever the frame rate; the same at 30 fps and at 2.5 fps in bursts of two (a busy
    machine), and the same as ``still_frames`` on the whole recording."""
    rng = np.random.default_rng(7)
    rig = load_rig("humanoid-10")
    cfm = capture(rig, rng)  # N_REST still frames, then moves
    parents = [s.parent for s in rig.segments]
    times = np.arange(len(cfm)) / 30.0
    splitter = RecordingSplitter(parents)
    for k, (t, pose) in enumerate(zip(times, cfm, strict=True)):
        splitter.add(t, pose)
        if k == N_REST - 1:  # still at rest: every frame so far
            at_rest = splitter.progress
            assert not at_rest.rest_ended and at_rest.n_rest_frames == N_REST
    found = splitter.progress
    assert found == recording_progress(cfm, times, parents)
    assert found.rest_ended and N_REST - 4 <= found.n_rest_frames <= N_REST
    assert found.n_rest_frames == still_frames(cfm, len(cfm), times)
    assert found.ready and found.n_moved_frames == len(cfm) - found.n_rest_frames
    # random poses: every joint turned in most moved frames
    assert min(found.turned_frames[1:]) > N_MOVED // 2
    # 2.5 frames a second, in pairs 50 ms apart
    pick = np.sort(np.concatenate([np.arange(0, len(cfm), 12), np.arange(1, len(cfm), 12)]))
    slow_times = np.sort(np.concatenate([np.arange(0, len(cfm), 12), np.arange(0, len(cfm), 12)]))
    slow_times = slow_times / 30.0 + np.tile([0.0, 0.05], len(pick) // 2)
    slow = recording_progress(cfm[pick], slow_times, parents)
    assert slow.rest_ended and slow.n_rest_frames == np.count_nonzero(pick < N_REST - 3)
    assert slow.rest_long_enough and slow.rest_s >= 0.5
    # a pair of frames then moves: too short a rest pose (the studio starts again)
    early = recording_progress(cfm[pick][3:], slow_times[3:], parents)
    assert early.rest_ended and early.rest_too_short and not early.ready
