"""Retargeting real clips (CMU walk, CMU kick, Bandai Namco walk) onto the three shared models.

Thresholds (measured values in brackets, from this file's clips):

- Bones not touched by foot planting (spine, neck, arms, and the legs in frames where
  the IK fix is off): world direction within 0.5 degrees of the source's [0.000]. The
  transfer composes rotations exactly; 0.5 degrees leaves room for float32 glTF storage.
- Legs and feet while the IK fix is on: median within 12 degrees [humans <= 4.3, robot
  10.7]. The fix bends the legs on purpose: the robot's thighs are 0.66 of its shins, a
  human's about 1.0, so the same knee angle cannot put its foot on the same floor.
- Planted frames (source contact): the target's lowest foot point is never more than 1 cm
  below the floor [0.0], its median height at most 3 cm [2.0 cm] and its maximum at most
  the contact criterion (6 cm at the source's scale) scaled to the target plus 1 cm
  [7.9 cm of 9.2 allowed]; the ankle moves at most 1 cm horizontally within one contact
  [0.0: where a planted foot is out of reach the body is lowered, so IK always reaches].
- No NaN anywhere; every glTF output passes the Khronos validator with no errors.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from khronos import khronos_validate
from puppetcap.cli import main
from puppetcap.formats.gltf import (
    add_animation,
    load_gltf_skeleton,
    read_animation,
    write_gltf,
)
from puppetcap.formats.io import load_motion
from puppetcap.retarget.contacts import CONTACT_HEIGHT, contact_segments
from puppetcap.retarget.core import RetargetResult, retarget
from puppetcap.retarget.errors import RetargetError
from puppetcap.retarget.sources import drop_reference_frame, parse_motion_id
from puppetcap.retarget.transfer import canonical_children, foot_points, world_motion
from puppetcap.skeleton.kinematics import forward_kinematics, resample
from puppetcap.skeleton.model import Motion, Skeleton
from puppetcap.skeleton.rotations import quaternion_from_axis_angle, quaternion_multiply

MODELS = ("Xbot", "RobotExpressive", "Michelle")
#: Clip file (under the data directory), first and last frame (file rate): 2 s each.
CLIPS = {
    "cmu-walk": ("cmu/bvh/35_05.bvh", 1, 241),
    "cmu-kick": ("cmu/bvh/10_01.bvh", 520, 760),
    "bandai-walk": ("bandai/dataset-1/data/dataset-1_walk_normal_001.bvh", 0, 60),
}
DIRECTION_TOL_DEG = 0.5
IK_MEDIAN_TOL_DEG = 12.0
SLIDE_TOL = 0.01


def load_clip(data_dir: Path, clip: str) -> Motion:
    path, start, stop = CLIPS[clip]
    return resample(load_motion(data_dir / path).slice_frames(start, stop), 30.0)


@pytest.fixture(scope="module")
def models(data_dir: Path) -> dict:
    return {m: load_gltf_skeleton(data_dir / "models" / f"{m}.glb") for m in MODELS}


@pytest.fixture(scope="module")
def clips(data_dir: Path) -> dict[str, Motion]:
    return {c: load_clip(data_dir, c) for c in CLIPS}


def direction_errors(result: RetargetResult, source: Skeleton) -> dict[str, np.ndarray]:
    """Per mapped bone (longer than 1 cm in the source), angle to the source's, degrees."""
    sm, tm = result.source_map, result.target_map
    src_children = canonical_children(sm)
    out = {}
    for bone, child in canonical_children(tm).items():
        if src_children.get(bone) != child:
            continue
        src_world = result.transfer.source_world.positions
        ds = src_world[:, sm[child]] - src_world[:, sm[bone]]
        if np.linalg.norm(ds, axis=1).min() < 0.01:
            continue
        dt = result.world.positions[:, tm[child]] - result.world.positions[:, tm[bone]]
        cos = np.sum(ds * dt, axis=1) / np.linalg.norm(ds, axis=1) / np.linalg.norm(dt, axis=1)
        out[bone] = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    return out


@pytest.mark.parametrize("clip", sorted(CLIPS))
@pytest.mark.parametrize("model", MODELS)
def test_retarget_quality(models, clips, tmp_path: Path, model: str, clip: str) -> None:
    doc, rig = models[model]
    source = clips[clip]
    result = retarget(source, rig.skeleton)
    motion = result.motion
    assert motion.n_frames == source.n_frames
    assert np.all(np.isfinite(motion.local_rotations))
    assert np.all(np.isfinite(motion.local_translations))
    # The motion on the target skeleton reproduces the world pose the retargeter built.
    pose = world_motion(motion)
    assert np.abs(pose.positions - result.world.positions).max() < 1e-6

    errors = direction_errors(result, source.skeleton)
    assert {"spine", "left_upper_arm", "right_lower_leg"} <= set(errors)
    ik_errors = []
    for bone, err in errors.items():
        if bone.endswith(("_leg", "_foot")):
            weight = result.ik_weight[:, 0 if bone.startswith("left") else 1]
            free = weight == 0
            assert err[free].max(initial=0.0) < DIRECTION_TOL_DEG, bone
            ik_errors.append(err[~free])
        else:
            assert err.max() < DIRECTION_TOL_DEG, (bone, float(err.max()))
    assert np.median(np.concatenate(ik_errors)) < IK_MEDIAN_TOL_DEG

    # Feet planted where the source's are: on the floor and not sliding.
    floor = result.transfer.target_ground
    allowed = CONTACT_HEIGHT * result.transfer.height_scale + 0.01
    lows = []
    planted_frames = 0
    for k, side in enumerate(("left", "right")):
        flags = result.contacts.side(side)
        planted_frames += int(flags.sum())
        low = foot_points(rig.skeleton, result.world, result.target_map, side)[..., 1].min(axis=1)
        lows.append(low[flags] - floor)
        ankle = result.world.positions[:, result.target_map[f"{side}_foot"]][:, [0, 2]]
        for start, stop in contact_segments(flags):
            drift = np.linalg.norm(ankle[start:stop] - ankle[start:stop].mean(axis=0), axis=1)
            assert drift.max() < SLIDE_TOL, (side, start, float(drift.max()))
        assert np.all(result.ik_weight[flags, k] == 1.0)
    assert planted_frames > 0.3 * source.n_frames  # a walk and a kick stand on a foot
    heights = np.concatenate(lows)
    assert heights.min() > -0.01
    assert np.median(heights) < 0.03
    assert heights.max() < allowed

    out = tmp_path / f"{model}-{clip}.glb"
    write_gltf(add_animation(doc, rig, motion, clip), out)
    report = khronos_validate(out)
    assert report["issues"]["numErrors"] == 0


def a_posed(skeleton: Skeleton, mapping_names: dict[str, str], degrees: float) -> Skeleton:
    """The skeleton with its upper arms' rest pose turned down by ``degrees`` (A-pose)."""
    rest = skeleton.rest_rotations.copy()
    for side, sign in (("left", -1.0), ("right", 1.0)):
        j = skeleton.index(mapping_names[f"{side}_upper_arm"])
        # World forward is +Z for these models: turn about it, in the parent's frame.
        parent_world = forward_kinematics_rest_rotation(skeleton, int(skeleton.parents[j]))
        axis_local = _rotate_inverse(parent_world, np.array([0.0, 0.0, 1.0]))
        turn = quaternion_from_axis_angle(axis_local, sign * np.radians(degrees))
        rest[j] = quaternion_multiply(turn, rest[j])
    return Skeleton(
        skeleton.names,
        skeleton.parents,
        skeleton.offsets,
        rest,
        skeleton.end_sites,
        skeleton.metres_per_unit,
    )


def forward_kinematics_rest_rotation(skeleton: Skeleton, joint: int) -> np.ndarray:
    from puppetcap.skeleton.model import rest_motion

    return forward_kinematics(rest_motion(skeleton)).rotations[0, joint]


def _rotate_inverse(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    from puppetcap.skeleton.rotations import quaternion_apply, quaternion_conjugate

    return quaternion_apply(quaternion_conjugate(q), v)


def test_a_pose_and_t_pose_rest_poses(models, clips) -> None:
    """Arms keep the source's directions whatever the rest poses of source and target."""
    from puppetcap.retarget.bone_map import automatic_bone_map

    _, rig = models["Xbot"]
    names = automatic_bone_map(rig.skeleton)
    target = a_posed(rig.skeleton, names, 45.0)
    rest_arm = forward_kinematics_rest_rotation(target, target.index(names["left_upper_arm"]))
    assert not np.allclose(
        rest_arm,
        forward_kinematics_rest_rotation(rig.skeleton, rig.skeleton.index(names["left_upper_arm"])),
    )
    walk = clips["cmu-walk"]
    first = retarget(walk, target)  # T-pose source onto an A-pose target
    for bone in ("left_upper_arm", "right_upper_arm", "left_lower_arm", "spine"):
        assert direction_errors(first, walk.skeleton)[bone].max() < DIRECTION_TOL_DEG
    # ... and that A-pose result as the source for another character.
    second = retarget(first.motion, models["Michelle"][1].skeleton, plant=False)
    src = first.world.positions
    for bone, child in (("left_upper_arm", "left_lower_arm"), ("right_lower_arm", "right_hand")):
        d1 = src[:, first.target_map[child]] - src[:, first.target_map[bone]]
        d2 = (
            second.world.positions[:, second.target_map[child]]
            - second.world.positions[:, second.target_map[bone]]
        )
        cos = np.sum(d1 * d2, 1) / np.linalg.norm(d1, axis=1) / np.linalg.norm(d2, axis=1)
        assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < DIRECTION_TOL_DEG


def test_root_motion_scaled_by_leg_length(models, clips) -> None:
    walk = clips["cmu-walk"]
    results = {m: retarget(walk, models[m][1].skeleton) for m in ("Xbot", "RobotExpressive")}
    travel = {}
    for m, r in results.items():
        hips = r.world.positions[:, r.target_map["hips"]]
        travel[m] = np.linalg.norm(hips[-1, [0, 2]] - hips[0, [0, 2]])
    src_hips = results["Xbot"].transfer.source_world.positions[
        :, results["Xbot"].source_map["hips"]
    ]
    src_travel = np.linalg.norm(src_hips[-1, [0, 2]] - src_hips[0, [0, 2]])
    assert src_travel > 1.0  # two seconds of walking
    for m, r in results.items():
        assert travel[m] == pytest.approx(r.transfer.scale * src_travel, rel=1e-6)
    assert results["RobotExpressive"].transfer.scale > 1.5 * results["Xbot"].transfer.scale


def test_cli_glb_and_bvh_outputs(data_dir: Path, tmp_path: Path) -> None:
    walk = data_dir / "cmu/bvh/35_05.bvh"
    model = data_dir / "models/Michelle.glb"
    glb = tmp_path / "walk.glb"
    bvh = tmp_path / "walk.bvh"
    mapping = tmp_path / "map.yaml"
    mapping.write_text("target:\n  left_hand: 'mixamorig:LeftHand'\n")
    assert (
        main(
            [
                "retarget",
                str(walk),
                "--to",
                str(model),
                "-o",
                str(glb),
                "--fps",
                "30",
                "--map",
                str(mapping),
                "--name",
                "cmu-walk",
            ]
        )
        == 0
    )
    assert main(["retarget", str(walk), "--to", str(model), "-o", str(bvh), "--fps", "30"]) == 0
    assert khronos_validate(glb)["issues"]["numErrors"] == 0
    doc, rig = load_gltf_skeleton(glb)
    from_glb = read_animation(doc, rig, "cmu-walk", fps=30)
    from_bvh = load_motion(bvh)
    assert sorted(from_bvh.skeleton.names) == sorted(rig.skeleton.names)
    assert from_bvh.n_frames == from_glb.n_frames
    # Both files hold the same motion (BVH 6 decimals, glTF float32).
    order = [from_bvh.skeleton.index(n) for n in rig.skeleton.names]
    p_glb = forward_kinematics(from_glb).positions * rig.skeleton.metres_per_unit
    p_bvh = forward_kinematics(from_bvh).positions[:, order] * from_bvh.skeleton.metres_per_unit
    assert np.abs(p_glb - p_bvh).max() < 1e-3
    # The reference T-pose frame of the CMU file is not retargeted.
    source = load_motion(walk)
    assert drop_reference_frame(source).n_frames == source.n_frames - 1


def test_cli_errors(data_dir: Path, tmp_path: Path, capsys) -> None:
    walk = str(data_dir / "cmu/bvh/35_05.bvh")
    model = str(data_dir / "models/Xbot.glb")
    cases = [
        ([walk, "--to", model, "-o", str(tmp_path / "x.fbx")], "output must end in"),
        ([walk, "--to", walk, "-o", str(tmp_path / "x.glb")], "needs a glTF target"),
        (["12", "--to", model, "-o", str(tmp_path / "x.glb")], "give the database with --db"),
        ([walk, "--to", model, "-o", str(tmp_path / "x.glb"), "--fps", "0"], "--fps"),
    ]
    bad_map = tmp_path / "bad.yaml"
    bad_map.write_text("left_hand: Nope\n")
    cases.append(
        (
            [walk, "--to", model, "-o", str(tmp_path / "x.glb"), "--map", str(bad_map)],
            "no bone named 'Nope'",
        )
    )
    for argv, fragment in cases:
        assert main(["retarget", *argv]) == 2
        err = capsys.readouterr().err
        assert fragment in err and err.count("\n") == 1, err


def test_motion_id_syntax() -> None:
    assert parse_motion_id("42") == (42, None, None)
    assert parse_motion_id("7:100-250") == (7, 100, 250)
    assert parse_motion_id("7:-250") == (7, None, 250)
    with pytest.raises(RetargetError, match="motion id like"):
        parse_motion_id("walk")


def test_database_motion_id(data_dir: Path, tmp_path: Path) -> None:
    """``retarget ID[:START-END] --db DB`` reads the motion's original file and frames."""
    from puppetcap.motiondb.build import build_database
    from puppetcap.motiondb.storage import MotionDb
    from puppetcap.retarget.sources import load_db_motion

    db_dir = tmp_path / "db"
    build_database([data_dir / "cmu/bvh/35_05.bvh"], db_dir)
    db = MotionDb(db_dir)
    record = db.records[0]
    whole = load_db_motion(db_dir, str(record.id))
    original = drop_reference_frame(load_motion(data_dir / "cmu/bvh/35_05.bvh"))
    assert whole.n_frames == original.n_frames
    np.testing.assert_allclose(whole.local_rotations, original.local_rotations)
    part = load_db_motion(db_dir, f"{record.id}:30-90")  # database frames at db.fps
    ratio = original.fps / db.fps
    assert part.n_frames == round(60 * ratio)
    np.testing.assert_allclose(part.local_rotations[0], original.local_rotations[round(30 * ratio)])
    out = tmp_path / "part.bvh"
    model = data_dir / "models/Xbot.glb"
    assert (
        main(
            [
                "retarget",
                f"{record.id}:30-90",
                "--db",
                str(db_dir),
                "--to",
                str(model),
                "-o",
                str(out),
            ]
        )
        == 0
    )
    assert load_motion(out).n_frames == part.n_frames
    preview = tmp_path / "part.png"
    assert (
        main(
            [
                "render",
                f"{record.id}:30-90",
                "--db",
                str(db_dir),
                "-o",
                str(preview),
                "--size",
                "96x72",
            ]
        )
        == 0
    )
    assert preview.stat().st_size > 1000
    with pytest.raises(RetargetError, match="outside motion"):
        load_db_motion(db_dir, f"{record.id}:0-999999")


def test_bvh_target_whose_rest_pose_lies_along_x(data_dir: Path, clips) -> None:
    """The Bandai skeleton's rest pose has every bone along +X; as a target it still stands."""
    target = load_motion(data_dir / CLIPS["bandai-walk"][0]).skeleton
    walk = clips["cmu-walk"]
    result = retarget(walk, target)
    errors = direction_errors(result, walk.skeleton)
    for bone in ("spine", "neck", "left_upper_arm", "right_lower_arm"):
        assert errors[bone].max() < DIRECTION_TOL_DEG, bone
    hips = result.world.positions[:, result.target_map["hips"]]
    assert 0.7 < np.median(hips[:, 1]) < 1.1  # standing hips height over the floor y = 0
    planted = result.contacts.left
    low = foot_points(target, result.world, result.target_map, "left")[..., 1].min(axis=1)
    assert abs(np.median(low[planted])) < 0.03
