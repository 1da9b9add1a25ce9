"""glTF/GLB reading and writing on the shared rigged models, checked by the Khronos validator."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest

from khronos import khronos_validate
from puppetcap.cli import main
from puppetcap.formats.errors import GltfError
from puppetcap.formats.gltf import (
    add_animation,
    animation_names,
    buffer_view_bytes,
    load_gltf,
    load_gltf_skeleton,
    load_mesh_parts,
    node_world_matrices,
    read_animation,
    write_gltf,
)
from puppetcap.skeleton import forward_kinematics, rest_motion
from puppetcap.skeleton.rotations import (
    quaternion_apply,
    quaternion_conjugate,
    quaternion_from_axis_angle,
)

MODELS = ("RobotExpressive", "Xbot", "Michelle")


def model_path(data_dir: Path, name: str) -> Path:
    return data_dir / "models" / f"{name}.glb"


def wave_motion(rest, n_frames: int = 24):
    """The rest pose with every joint swinging up to 20 degrees and the root walking 1 m."""
    motion = rest_motion(rest, n_frames, 1 / 24)
    t = np.linspace(0, 1, n_frames)
    axis = np.array([0.3, 1.0, 0.2])
    angle = np.radians(20) * np.sin(2 * np.pi * t)[:, None] * np.ones(rest.n_joints)
    motion.local_rotations[:] = quaternion_from_axis_angle(
        np.broadcast_to(axis, angle.shape + (3,)), angle
    )
    motion.local_translations[:, 0, 2] += t / rest.metres_per_unit
    return motion


def test_rest_pose_is_the_bind_pose(data_dir: Path) -> None:
    """The robot's default node pose has its head turned backwards; its bind pose does not."""
    doc, rig = load_gltf_skeleton(model_path(data_dir, "RobotExpressive"))
    skel = rig.skeleton
    pose = forward_kinematics(rest_motion(skel))
    head, body = skel.index("Head"), skel.index("Body")
    forward = np.array([0.0, 0.0, 1.0])
    # The face looks the way the body does (within 20 degrees) in the skeleton's rest pose.
    head_fwd = quaternion_apply(
        pose.rotations[0, head],
        quaternion_apply(quaternion_conjugate(pose.rotations[0, body]), forward),
    )
    assert head_fwd @ forward > np.cos(np.radians(20))
    world = node_world_matrices(doc)
    node_head_fwd = (
        world[rig.joint_nodes[head], :3, :3]
        @ np.linalg.inv(world[rig.joint_nodes[body], :3, :3])
        @ forward
    )
    assert node_head_fwd @ forward < 0  # the node pose: backwards
    # Offsets stay the node translations (what viewers play back).
    local = [doc.nodes[n].get("translation", [0, 0, 0]) for n in rig.joint_nodes[1:]]
    np.testing.assert_allclose(skel.offsets[1:], local, atol=1e-6)


@pytest.mark.parametrize("name", ("Xbot", "Michelle"))
def test_skin_skeleton_matches_node_transforms(data_dir: Path, name: str) -> None:
    doc, rig = load_gltf_skeleton(model_path(data_dir, name))
    skel = rig.skeleton
    world = node_world_matrices(doc)
    pose = forward_kinematics(rest_motion(skel))
    joint_world = world[list(rig.joint_nodes), :3, 3]
    # FK of the converted skeleton puts every joint where the glTF node hierarchy does.
    assert np.abs(pose.positions[0] * skel.metres_per_unit - joint_world).max() < 1e-9
    assert all(skel.parents[j] < j for j in range(1, skel.n_joints))
    height = np.ptp(joint_world[:, 1])
    assert 1.0 < height < 4.0, height


def test_mixamo_models_have_65_joints_in_centimetres(data_dir: Path) -> None:
    for name in ("Xbot", "Michelle"):
        _, rig = load_gltf_skeleton(model_path(data_dir, name))
        assert rig.skeleton.n_joints == 65
        assert rig.skeleton.metres_per_unit == pytest.approx(0.01, rel=1e-6)
        assert all(n.startswith("mixamorig:") for n in rig.skeleton.names)


def test_mesh_parts_and_texture_colours(data_dir: Path) -> None:
    doc = load_gltf(model_path(data_dir, "Michelle"))
    parts = load_mesh_parts(doc)
    assert len(parts) == 1
    part = parts[0]
    assert part.skin == 0
    assert part.triangles.max() < len(part.positions)
    np.testing.assert_allclose(part.weights.sum(axis=1), 1.0, atol=1e-6)
    # The base colour comes from the texture: many different vertex colours.
    assert len(np.unique(np.round(part.colors, 3), axis=0)) > 100
    robot = load_mesh_parts(load_gltf(model_path(data_dir, "RobotExpressive")))
    assert any(p.skin < 0 for p in robot) and any(p.skin >= 0 for p in robot)


@pytest.mark.parametrize("name", MODELS)
def test_added_animation_keeps_the_file_and_validates(
    data_dir: Path, tmp_path: Path, name: str
) -> None:
    source = model_path(data_dir, name)
    doc, rig = load_gltf_skeleton(source)
    motion = wave_motion(rig.skeleton)
    out = tmp_path / f"{name}.glb"
    write_gltf(add_animation(doc, rig, motion, "puppetcap-test"), out)
    new = load_gltf(out)
    assert animation_names(new) == animation_names(doc) + ["puppetcap-test"]
    # Every old buffer view holds exactly the old bytes; every old object is unchanged.
    for i in range(len(doc.gltf["bufferViews"])):
        assert buffer_view_bytes(new, i) == buffer_view_bytes(doc, i)
    for key in ("nodes", "meshes", "skins", "materials", "accessors"):
        assert new.gltf.get(key, [])[: len(doc.gltf.get(key, []))] == doc.gltf.get(key, [])
    report = khronos_validate(out)
    assert report["issues"]["numErrors"] == 0, [
        m for m in report["issues"]["messages"] if m["severity"] == 0
    ]
    # Reading the animation back gives the motion (float32 precision).
    back = read_animation(new, rig, "puppetcap-test", fps=24)
    assert back.n_frames == motion.n_frames
    diff = forward_kinematics(back).positions - forward_kinematics(motion).positions
    assert np.abs(diff).max() * rig.skeleton.metres_per_unit < 1e-4


def test_gltf_json_output_with_bin(data_dir: Path, tmp_path: Path) -> None:
    doc, rig = load_gltf_skeleton(model_path(data_dir, "Xbot"))
    out = tmp_path / "x.gltf"
    write_gltf(add_animation(doc, rig, wave_motion(rig.skeleton, 6)), out)
    assert (tmp_path / "x.bin").is_file()
    assert json.loads(out.read_text())["buffers"][0]["uri"] == "x.bin"
    assert khronos_validate(out)["issues"]["numErrors"] == 0
    again, rig2 = load_gltf_skeleton(out)
    assert rig2.skeleton.names == rig.skeleton.names
    assert len(again.gltf["animations"]) == len(doc.gltf["animations"]) + 1


def test_nan_motion_is_refused(data_dir: Path) -> None:
    doc, rig = load_gltf_skeleton(model_path(data_dir, "Xbot"))
    motion = wave_motion(rig.skeleton, 4)
    motion.local_rotations[2, 3] = np.nan
    with pytest.raises(GltfError, match="NaN"):
        add_animation(doc, rig, motion)


def test_broken_files_give_one_line_errors(tmp_path: Path, data_dir: Path, capsys) -> None:
    raw = model_path(data_dir, "Xbot").read_bytes()
    bad = tmp_path / "short.glb"
    header = struct.pack("<III", 0x46546C67, 2, len(raw))
    bad.write_bytes(header + raw[12:1000])
    with pytest.raises(GltfError, match="GLB header says"):
        load_gltf(bad)
    text = tmp_path / "bad.gltf"
    text.write_text('{"asset": {"version": "2.0"}, "nodes": [')
    with pytest.raises(GltfError) as info:
        load_gltf(text)
    assert info.value.path == str(text) and info.value.line == 1
    nomesh = tmp_path / "empty.gltf"
    nomesh.write_text('{"asset": {"version": "2.0"}}')
    with pytest.raises(GltfError, match="no skin"):
        load_gltf_skeleton(nomesh)
    code = main(
        [
            "retarget",
            str(data_dir / "cmu/bvh/35_05.bvh"),
            "--to",
            str(bad),
            "-o",
            str(tmp_path / "o.glb"),
        ]
    )
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "short.glb" in err


def test_rotated_root_parent_is_folded_into_the_root(data_dir: Path) -> None:
    """Mixamo armatures are turned 90 degrees about X and scaled 0.01 above the hips."""
    _, rig = load_gltf_skeleton(model_path(data_dir, "Xbot"))
    skel = rig.skeleton
    # The hips' world frame is upright (its y axis points up in the glTF world), although
    # the hips node alone is turned -90 degrees about X.
    assert quaternion_apply(skel.rest_rotations[0], [0.0, 1.0, 0.0])[1] > 0.99
    assert 0.9 < skel.offsets[0][1] * skel.metres_per_unit < 1.2


def test_joint_nodes_given_as_matrices(data_dir: Path, tmp_path: Path) -> None:
    """A model whose joints use "matrix" reads the same and gets valid TRS animations."""
    doc, rig = load_gltf_skeleton(model_path(data_dir, "Xbot"))
    from puppetcap.formats.gltf import node_local_matrix

    for node in rig.joint_nodes:
        n = doc.gltf["nodes"][node]
        n["matrix"] = [float(v) for v in node_local_matrix(n).T.ravel()]
        for key in ("translation", "rotation", "scale"):
            n.pop(key, None)
    as_matrix = tmp_path / "matrix.glb"
    write_gltf(doc, as_matrix)
    doc2, rig2 = load_gltf_skeleton(as_matrix)
    np.testing.assert_allclose(rig2.skeleton.offsets, rig.skeleton.offsets, atol=1e-9)
    np.testing.assert_allclose(
        forward_kinematics(rest_motion(rig2.skeleton)).positions,
        forward_kinematics(rest_motion(rig.skeleton)).positions,
        atol=1e-9,
    )
    out = tmp_path / "animated.glb"
    motion = wave_motion(rig2.skeleton, 8)
    write_gltf(add_animation(doc2, rig2, motion), out)
    report = khronos_validate(out)
    assert report["issues"]["numErrors"] == 0
    back = read_animation(load_gltf(out), rig2, fps=24)
    diff = forward_kinematics(back).positions - forward_kinematics(motion).positions
    assert np.abs(diff).max() * rig2.skeleton.metres_per_unit < 1e-4
