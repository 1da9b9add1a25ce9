"""Multi-face rigs and a second camera: rig files, pose fusion, renders, the pipeline."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from puppetcap.capture.camera import default_camera
from puppetcap.capture.ippe import marker_object_points, marker_pose_candidates_batch
from puppetcap.formats.io import load_motion
from puppetcap.pipeline.frames import PuppetPipeline, pair_by_timestamp
from puppetcap.pose import JointState, solve_pose
from puppetcap.pose.fusion import FACE_ON_WEIGHT, MarkerSet, fuse_poses, marker_weight
from puppetcap.rig import load_rig, save_rig
from puppetcap.rig.errors import RigError
from puppetcap.rig.geometry import segment_box
from puppetcap.rig.kinematics import forward_kinematics, joint_rotations_from_angles
from puppetcap.rig.model import rig_to_dict
from puppetcap.sim.studio import Studio, StudioSettings
from puppetcap.skeleton.rotations import matrix_angle, matrix_from_axis_angle


def _pose(axis: np.ndarray, angle: float, t: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = matrix_from_axis_angle(np.asarray(axis, float), angle)
    out[:3, 3] = t
    return out


def test_humanoid_10x2_keeps_humanoid_10_and_adds_a_marker_on_another_face() -> None:
    single, double = load_rig("humanoid-10"), load_rig("humanoid-10x2")
    assert double.names == single.names and double.marker_ids == single.marker_ids
    assert np.array_equal(double.segment_from_marker, single.segment_from_marker)
    assert single.n_markers == 10 and not single.multi_face
    assert double.n_markers == 20 and double.multi_face
    assert double.all_marker_ids == tuple(range(20))
    assert list(double.marker_segments) == list(range(10)) * 2
    for s, seg in enumerate(double.segments):
        assert len(seg.markers) == 2 and double.segment_of_marker(seg.markers[1].marker_id) == s
        front, other = (m.segment_from_marker for m in seg.markers)
        assert abs(front[:3, 2] @ other[:3, 2]) < 1e-9 or front[:3, 2] @ other[:3, 2] < -0.99
        # the extra marker lies on its face of the segment's box
        _, half = segment_box(double, s)
        axis = int(np.argmax(np.abs(other[:3, 2])))
        assert abs(abs(other[axis, 3]) - half[axis]) < 0.001
    # the single-marker rig's boxes did not change with the multi-face geometry
    assert np.allclose(segment_box(single, 7)[1], [0.014, 0.035, 0.0105])


def test_humanoid_10x4_wraps_every_segment_and_sees_what_humanoid_10x2_misses(
    data_dir: Path,
) -> None:
    from puppetcap.evaluation.multiview import marker_coverage

    double, band = load_rig("humanoid-10x2"), load_rig("humanoid-10x4")
    assert band.names == double.names and band.n_markers == 36
    assert sorted(band.all_marker_ids) == list(range(36))
    for marker_id in double.all_marker_ids:
        # humanoid-10x2's markers are kept, where they were
        assert band.segment_of_marker(marker_id) == double.segment_of_marker(marker_id)
        assert np.allclose(band.marker(marker_id).segment_from_marker,
                           double.marker(marker_id).segment_from_marker)  # fmt: skip
    for s, seg in enumerate(band.segments):
        assert len(seg.markers) == (3 if seg.name.startswith(("thigh", "shin")) else 4)
        normals = np.array([m.segment_from_marker[:3, 2] for m in seg.markers])
        # one marker a face: no two face the same way
        assert (normals @ normals.T - np.eye(len(normals))).max() < 0.5
        _, half = segment_box(band, s)
        for m in seg.markers:
            axis = int(np.argmax(np.abs(m.segment_from_marker[:3, 2])))
            assert abs(abs(m.segment_from_marker[axis, 3]) - half[axis]) < 0.001
            # it fits its face (the face's smaller side)
            assert m.size <= 2 * min(half[a] for a in range(3) if a != axis) + 1e-9
    # a guide gesture's turned forearm: hidden from both cameras on 60 % of the frames with
    # two markers, seen in every frame with four
    motion = load_motion(data_dir / "bandai/dataset-1/data/dataset-1_guide_active_001.bvh")
    unseen_double, _ = marker_coverage(double, motion, 2, max_frames=40)
    unseen_band, _ = marker_coverage(band, motion, 2, max_frames=40)
    forearm = band.index("forearm_r")
    assert unseen_double[forearm] > 0.2, unseen_double
    assert unseen_band[forearm] < 0.5 * unseen_double[forearm], (unseen_band, unseen_double)
    assert unseen_band.mean() < unseen_double.mean()


def test_multi_face_rig_round_trips_and_bad_markers_are_named(tmp_path: Path) -> None:
    rig = load_rig("humanoid-10x2")
    path = tmp_path / "x2.yaml"
    save_rig(rig, path)
    again = load_rig(path)
    assert again.all_marker_ids == rig.all_marker_ids
    assert np.allclose(again.all_segment_from_marker, rig.all_segment_from_marker)
    assert "marker" in rig_to_dict(load_rig("humanoid-10"))["segments"][0]
    data = rig_to_dict(rig)
    data["segments"][3]["markers"][1]["id"] = 12
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    with pytest.raises(RigError, match=r"segments\[3\]\.markers\[1\]\.id: expected an id not used"):
        load_rig(path)
    data = rig_to_dict(rig)
    data["segments"][2]["markers"][1]["size"] = 0
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    with pytest.raises(RigError, match=r"segments\[2\]\.markers\[1\]\.size: expected a positive"):
        load_rig(path)
    data["segments"][2]["marker"] = data["segments"][2]["markers"][0]
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    with pytest.raises(RigError, match="marker or markers, not both"):
        load_rig(path)


def test_fusion_is_exact_for_one_and_the_weighted_chordal_mean_for_more() -> None:
    rng = np.random.default_rng(4)
    one = _pose(rng.normal(size=3), 0.7, rng.normal(size=3))
    assert np.array_equal(fuse_poses(one[None], np.array([3.0])), one)
    # rotations about one axis: the chordal mean's angle is atan2 of the weighted sines/cosines
    axis = np.array([0.2, -1.0, 0.4])
    a, b, wa, wb = 0.3, 0.6, 1.0, 3.0
    fused = fuse_poses(
        np.stack([_pose(axis, a, [0, 0, 1]), _pose(axis, b, [0, 0, 2])]), np.array([wa, wb])
    )
    want = np.arctan2(wa * np.sin(a) + wb * np.sin(b), wa * np.cos(a) + wb * np.cos(b))
    assert np.allclose(fused[:3, :3], matrix_from_axis_angle(axis, want), atol=1e-12)
    assert np.allclose(fused[:3, 3], [0, 0, (wa * 1 + wb * 2) / (wa + wb)])
    # a flipped estimate (here 150 degrees off) is dropped, the rest fused
    good = [_pose(axis, 0.5 + d, [0, 0, 1]) for d in (0.0, 0.01, -0.01)]
    flipped = _pose(axis, 0.5 + np.radians(150), [0, 0, 1])
    fused = fuse_poses(np.stack([*good, flipped]), np.array([1.0, 1.0, 1.0, 0.5]))
    assert matrix_angle(fused[:3, :3], good[0][:3, :3]) < 1e-9


def test_marker_weight_prefers_large_oblique_well_fitted_markers() -> None:
    facing = _pose([1, 0, 0], np.pi, [0, 0, 0.5])  # marker z towards the camera
    oblique = _pose([1, 0, 0], np.pi - 1.2, [0, 0, 0.5])
    poses = np.stack([facing, facing, facing, oblique])
    w = marker_weight(poses, np.array([30.0, 15.0, 30.0, 30.0]), np.array([0.1, 0.1, 1.0, 0.1]))
    assert w[0] > w[1] and w[0] > w[2] and w[3] > w[0]
    assert np.isclose(w[0] / w[1], 4.0)
    assert np.isclose(w[3] / w[0], (np.sin(1.2) ** 2 + FACE_ON_WEIGHT) / FACE_ON_WEIGHT)
    assert np.isclose(w[0] / w[2], (0.3**2 + 1.0) / (0.3**2 + 0.1**2))


def test_a_marker_seen_at_an_angle_gives_its_rotation_better_than_one_seen_face_on() -> None:
    """What the weight's sine rests on: IPPE on the same corner noise (0.3 px, a 20 mm
    marker about 40 px across) turns a face-on marker further from the truth than one
    seen 55 degrees off its normal."""
    rng = np.random.default_rng(7)
    camera = default_camera(640, 480)
    size = 0.02
    spread = {}
    for tilt_deg in (0.0, 55.0):
        truth = _pose([0, 1, 0], np.pi + np.radians(tilt_deg), [0.0, 0.0, 0.35])
        pixels, _ = cv2.projectPoints(
            marker_object_points(size),
            cv2.Rodrigues(truth[:3, :3])[0],
            truth[:3, 3],
            camera.camera_matrix,
            camera.distortion,
        )
        corners = pixels.reshape(1, 4, 2) + rng.normal(0.0, 0.3, (400, 4, 2))
        poses, _ = marker_pose_candidates_batch(corners, camera, np.full(400, size))
        # the better of the two hypotheses: a wrong IPPE choice is the tracker's to fix
        errors = np.array(
            [min(matrix_angle(p[h, :3, :3], truth[:3, :3]) for h in (0, 1)) for p in poses]
        )
        spread[tilt_deg] = float(np.sqrt(np.mean(errors**2)))
    assert spread[55.0] < 0.3 * spread[0.0]


def test_solve_pose_sees_a_segment_through_any_of_its_markers() -> None:
    rig = load_rig("humanoid-10x2")
    rng = np.random.default_rng(1)
    angles = np.zeros((rig.n_segments, 3))
    angles[1:, 0] = rng.uniform(0.1, 0.8, rig.n_segments - 1)
    angles[0] = [0.3, 0.1, 0.0]
    world = forward_kinematics(rig, joint_rotations_from_angles(rig, angles), np.array([0, 0, 0.6]))
    cfm = world[rig.marker_segments] @ rig.all_segment_from_marker
    ids = rig.all_marker_ids
    # only the extra markers: every segment is still seen, and exactly
    extras = {ids[k]: cfm[k] for k in range(rig.n_segments, rig.n_markers)}
    frame = solve_pose(rig, extras)
    assert np.all(frame.segment_states == JointState.OBSERVED)
    assert np.allclose(frame.camera_from_segment, world, atol=1e-9)
    # both markers, with weights (a MarkerSet): still exact
    both = MarkerSet.from_mapping(dict(zip(ids, cfm, strict=True)), {i: 1.0 + i for i in ids})
    assert np.allclose(solve_pose(rig, both).camera_from_segment, world, atol=1e-9)
    # the same marker seen twice (two cameras) fuses too
    twice = MarkerSet.concatenate([both, both])
    assert np.allclose(solve_pose(rig, twice).camera_from_segment, world, atol=1e-9)


def test_pair_by_timestamp() -> None:
    a = np.array([0.0, 0.033, 0.066, 0.1, 0.5])
    b = np.array([0.001, 0.035, 0.07, 0.3])
    assert pair_by_timestamp(a, b, 0.01) == [(0, 0), (1, 1), (2, 2)]
    assert pair_by_timestamp(a, np.zeros(0), 0.01) == []


def test_two_cameras_render_ground_truth_and_track_a_multi_face_rig(data_dir: Path) -> None:
    rig = load_rig("humanoid-10x2")
    motion = load_motion(data_dir / "cmu/bvh/10_01.bvh").slice_frames(1, 40)
    settings = StudioSettings(second_camera_deg=60.0, second_camera_elevation_deg=20.0)
    studio = Studio(rig, motion, settings, max_frames=6)
    assert len(studio.cameras_from_world) == 2
    camera0_from_camera1 = studio.camera_from_world @ np.linalg.inv(studio.cameras_from_world[1])
    pipeline = PuppetPipeline(
        rig, studio.camera, more_cameras=((studio.camera, camera0_from_camera1),)
    )
    with pytest.raises(ValueError, match="expected 2 images"):
        pipeline.process(np.zeros((480, 640, 3), np.uint8))
    rendered = [images for images, _ in studio.multi_frames()]
    frames = [pipeline.process(*images) for images in rendered]
    # the second camera tracked after the first (the default) or in a thread: the same
    threaded = PuppetPipeline(
        rig,
        studio.camera,
        more_cameras=((studio.camera, camera0_from_camera1),),
        parallel_cameras=True,
    )
    for images, frame in zip(rendered, frames, strict=True):
        assert np.array_equal(
            threaded.process(*images).pose.angles, frame.pose.angles, equal_nan=True
        )
    first, second = studio.ground_truths
    assert first.camera_from_marker.shape == (6, 20, 4, 4)
    # one world: camera 1's truth is camera 0's seen from camera 1
    assert np.allclose(
        second.camera_from_marker, np.linalg.inv(camera0_from_camera1) @ first.camera_from_marker
    )
    assert first.visible[:, 10:].any() and second.visible.sum() > 0
    detected = visible = 0
    for k, frame in enumerate(frames):
        for view, truth in zip(frame.views, studio.ground_truths, strict=True):
            ids = {o.detection.marker_id for o in view.observations}
            visible += int(truth.visible[k].sum())
            detected += sum(rig.all_marker_ids[m] in ids for m in np.flatnonzero(truth.visible[k]))
        err = [
            matrix_angle(frame.pose.parent_from_child[s, :3, :3], r)
            for s, r in enumerate(joint_rotations_from_angles(rig, first.joint_angles[k]))
            if s > 0
        ]
        assert np.degrees(np.median(err)) < 3.0
    assert detected / visible > 0.9


def test_simulate_two_cameras_then_track_both_videos(
    data_dir: Path, tmp_path: Path, capsys
) -> None:
    import json

    from puppetcap.capture.camera import load_stereo
    from puppetcap.cli import main

    v0, v1, calib = tmp_path / "v0.y4m", tmp_path / "v1.y4m", tmp_path / "stereo.yaml"
    truth0, track = tmp_path / "gt0.json", tmp_path / "track.json"
    clip = str(data_dir / "cmu/bvh/10_01.bvh")
    code = main(
        ["simulate", clip, "--rig", "humanoid-10x2", "-o", str(v0), "--frames", "6",
         "--second-camera", "60,20", "--second-output", str(v1), "--stereo-calib", str(calib),
         "--ground-truth", str(truth0), "--second-ground-truth", str(tmp_path / "gt1.json")]
    )  # fmt: skip
    assert code == 0
    _, _, camera0_from_camera1 = load_stereo(calib)
    gt0, gt1 = (json.loads((tmp_path / f"gt{c}.json").read_text()) for c in (0, 1))
    pose0 = np.array(gt0["frames"][0]["markers"][0]["rotation"])
    pose1 = np.array(gt1["frames"][0]["markers"][0]["rotation"])
    assert np.allclose(camera0_from_camera1[:3, :3] @ pose1, pose0, atol=1e-6)
    # two videos without a two-camera calibration: one line, exit 2
    assert main(["track", str(v0), str(v1), "--rig", "humanoid-10x2", "-o", str(track)]) == 2
    assert "two-camera calibration" in capsys.readouterr().err
    args = ["track", str(v0), str(v1), "--rig", "humanoid-10x2", "--calib", str(calib)]
    assert main([*args, "-o", str(track)]) == 0
    data = json.loads(track.read_text())
    assert len(data["frames"]) == 6 and len(data["camera"]["more_cameras"]) == 1
    rig = load_rig("humanoid-10x2")
    errors = []
    for frame, truth in zip(data["frames"], gt0["frames"], strict=True):
        est = joint_rotations_from_angles(rig, np.radians(np.array(frame["angles_deg"], float)))
        true = joint_rotations_from_angles(rig, np.array(truth["joint_angles"]))
        errors += [np.degrees(matrix_angle(est[s], true[s])) for s in range(1, rig.n_segments)]
    assert np.median(errors) < 2.5
    # a single-camera calibration for two videos is refused, naming the file
    single = tmp_path / "one.yaml"
    from puppetcap.capture.camera import load_camera, save_camera

    save_camera(load_camera(calib), single)
    assert main(["track", str(v0), str(v1), "--rig", "humanoid-10x2", "--calib", str(single),
                 "-o", str(track)]) == 2  # fmt: skip
    assert "no second camera" in capsys.readouterr().err
    assert main(["track", "--camera", "0,1,2", "--rig", "humanoid-10", "-o", str(track)]) == 2


def test_exposure_and_the_four_setups_summary_per_variant() -> None:
    """``eval multiview --exposure`` and ``--variant``: the shutter, and one summary a variant."""
    from puppetcap.evaluation.multiview import Setup, SetupResult, exposure_shutter
    from puppetcap.evaluation.retrieval import EvalRow

    # the guide's 1/240 s at 30 fps is an eighth of the frame interval
    assert exposure_shutter(1 / 240, 30.0) == pytest.approx(0.125)
    with pytest.raises(ValueError, match="exposure"):
        exposure_shutter(1 / 20, 30.0)

    def row(label: str, occlude: int, variant: str, n: int, top1: float) -> EvalRow:
        return EvalRow(label, "continuous", occlude, "studio", variant, n, top1, top1)

    rows = [
        row("run", 0, "default", 5, 0.8),
        row("walk", 0, "default", 5, 0.4),
        row("run", 0, "centered-velocity", 5, 0.2),
        row("walk", 0, "centered-velocity", 5, 1.0),
        row("run", 2, "default", 5, 0.6),
    ]
    result = SetupResult(Setup("humanoid-10", 1), {}, rows)
    assert result.variants == ["default", "centered-velocity"]
    # the first variant by default, the others by name; each over its own rows only
    assert result.retrieval_summary(0) == (pytest.approx(0.6), pytest.approx(0.6), 10)
    assert result.retrieval_summary(0, variant="centered-velocity")[0] == pytest.approx(0.6)
    assert result.retrieval_summary(0, "run", "centered-velocity")[:2] == (0.2, 0.2)
    assert result.retrieval_summary(2, "run")[2] == 5
    assert result.as_dict()["retrieval_summary_by_variant"]["centered-velocity"]["0"]["n"] == 10
