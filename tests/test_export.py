"""Exports: the retargeted motion first (and by default only), the file posed at its start.

The clients themselves (Blender, three.js, Blender's FBX exporter) are exercised in
``tests/interop``; these tests check the files and the command line without them.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from khronos import khronos_validate
from puppetcap.cli import main
from puppetcap.formats.gltf import (
    GltfDocument,
    GltfError,
    animation_names,
    buffer_view_bytes,
    load_gltf,
    load_gltf_skeleton,
    node_local_matrix,
    node_world_matrices,
    read_accessor,
    write_gltf,
)
from puppetcap.formats.gltf.edit import pose_at_animation_start, select_animations
from puppetcap.retarget.errors import RetargetError
from puppetcap.retarget.export import retargeted_document, write_export
from puppetcap.retarget.fbx import ENV_BPY_PYTHON, INSTALL_HINT, find_bpy_python
from puppetcap.retarget.sources import load_source_motion, load_target
from puppetcap.skeleton import forward_kinematics, rest_motion
from puppetcap.skeleton.rotations import quaternion_from_axis_angle

MODELS = ("RobotExpressive", "Xbot", "Michelle")


def swing(skeleton, n_frames: int = 12):
    """Every joint swinging up to 30 degrees, the root moving 0.5 m, at 24 frames/s."""
    motion = rest_motion(skeleton, n_frames, 1 / 24)
    t = np.linspace(0.2, 1.0, n_frames)
    angle = np.radians(30) * np.sin(2 * np.pi * t)[:, None] * np.ones(skeleton.n_joints)
    axis = np.broadcast_to([0.2, 1.0, 0.4], angle.shape + (3,))
    motion.local_rotations[:] = quaternion_from_axis_angle(axis, angle)
    motion.local_translations[:, 0, 0] += 0.5 * t / skeleton.metres_per_unit
    motion.name = "swing:0-12"
    return motion


def referenced_accessors(gltf: dict) -> set[int]:
    used = set()
    for mesh in gltf.get("meshes", []):
        for prim in mesh["primitives"]:
            used |= set(prim["attributes"].values())
            used |= {prim["indices"]} if "indices" in prim else set()
            for target in prim.get("targets", []):
                used |= set(target.values())
    used |= {s["inverseBindMatrices"] for s in gltf.get("skins", []) if "inverseBindMatrices" in s}
    for anim in gltf.get("animations", []):
        for sampler in anim["samplers"]:
            used |= {sampler["input"], sampler["output"]}
    return used


@pytest.mark.parametrize("model", MODELS)
def test_the_motion_is_the_first_and_only_animation(
    data_dir: Path, tmp_path: Path, model: str
) -> None:
    doc, rig = load_gltf_skeleton(data_dir / "models" / f"{model}.glb")
    motion = swing(rig.skeleton)
    only = retargeted_document(doc, rig, motion, motion.name)
    kept = retargeted_document(doc, rig, motion, motion.name, keep_animations=True)
    assert animation_names(only) == ["swing:0-12"]
    assert animation_names(kept) == ["swing:0-12", *animation_names(doc)]
    # The dropped clips' data went with them: every accessor and view is used, the file
    # is smaller than with them, and the meshes and images are the model's, byte for byte.
    assert referenced_accessors(only.gltf) == set(range(len(only.gltf["accessors"])))
    if doc.gltf.get("animations"):
        assert len(only.buffers[0]) < len(kept.buffers[0])
    for mesh_old, mesh_new in zip(doc.gltf["meshes"], only.gltf["meshes"], strict=True):
        for prim_old, prim_new in zip(mesh_old["primitives"], mesh_new["primitives"], strict=True):
            for key, acc in prim_old["attributes"].items():
                np.testing.assert_array_equal(
                    read_accessor(only, prim_new["attributes"][key]), read_accessor(doc, acc)
                )

    images = zip(doc.gltf.get("images", []), only.gltf.get("images", []), strict=True)
    for old_image, new_image in images:
        assert buffer_view_bytes(only, new_image["bufferView"]) == buffer_view_bytes(
            doc, old_image["bufferView"]
        )

    def unused(path: Path) -> tuple[int, set[str]]:
        report = khronos_validate(path)["issues"]
        msgs = report["messages"]
        return report["numErrors"], {m["pointer"] for m in msgs if m["code"] == "UNUSED_OBJECT"}

    _, unused_in_model = unused(data_dir / "models" / f"{model}.glb")
    for name, out_doc in (("only", only), ("kept", kept)):
        out = tmp_path / f"{model}-{name}.glb"
        write_gltf(out_doc, out)
        errors, unused_in_out = unused(out)
        assert errors == 0
        assert unused_in_out <= unused_in_model  # nothing left behind by the dropped clips
        # The file opens at the motion's first frame: its node pose is frame 0.
        back = load_gltf(out)
        opened = node_world_matrices(back)[list(rig.joint_nodes), :3, 3]
        frame0 = forward_kinematics(motion).positions[0] * rig.skeleton.metres_per_unit
        assert np.abs(opened - frame0).max() < 1e-5


def _doc_with_animation(interpolation: str, keys: np.ndarray, path: str) -> GltfDocument:
    """One node animated on ``path`` with two keys at t = 0.5 and 1.5 s."""
    times = np.array([0.5, 1.5], dtype=np.float32)
    values = np.asarray(keys, dtype=np.float32)
    blob = times.tobytes() + values.tobytes()
    kind = {3: "VEC3", 4: "VEC4"}[values.shape[1]]
    gltf = {
        "asset": {"version": "2.0"},
        "nodes": [{"name": "a", "matrix": [2, 0, 0, 0, 0, 2, 0, 0, 0, 0, 2, 0, 1, 2, 3, 1]}],
        "buffers": [{"byteLength": len(blob)}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": 8},
            {"buffer": 0, "byteOffset": 8, "byteLength": values.nbytes},
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 2, "type": "SCALAR"},
            {"bufferView": 1, "componentType": 5126, "count": len(values), "type": kind},
        ],
        "animations": [
            {
                "samplers": [{"input": 0, "output": 1, "interpolation": interpolation}],
                "channels": [{"sampler": 0, "target": {"node": 0, "path": path}}],
            }
        ],
    }
    return GltfDocument(gltf, [blob], Path("synthetic.gltf"))


def test_pose_at_animation_start_known_answers() -> None:
    linear = _doc_with_animation("LINEAR", np.array([[0, 0, 2, 0], [1, 0, 0, 0]]), "rotation")
    node = pose_at_animation_start(linear).gltf["nodes"][0]
    # A matrix node becomes TRS (its scale and translation kept), rotated as the first key
    # says (normalised).
    assert node["rotation"] == [0.0, 0.0, 1.0, 0.0]
    assert node["translation"] == [1.0, 2.0, 3.0] and node["scale"] == [2.0, 2.0, 2.0]
    assert "matrix" not in node and "matrix" in linear.gltf["nodes"][0]
    # A cubic spline stores (in-tangent, value, out-tangent) per key: the value is taken.
    cubic_keys = np.array([[9, 9, 9], [4, 5, 6], [9, 9, 9], [0, 0, 0], [7, 7, 7], [0, 0, 0]])
    cubic = _doc_with_animation("CUBICSPLINE", cubic_keys, "translation")
    assert pose_at_animation_start(cubic).gltf["nodes"][0]["translation"] == [4.0, 5.0, 6.0]
    posed = pose_at_animation_start(cubic).gltf["nodes"][0]
    np.testing.assert_allclose(node_local_matrix(posed)[:3, 3], [4, 5, 6])
    with pytest.raises(GltfError, match="no animation 3"):
        pose_at_animation_start(cubic, 3)


def test_select_animations_checks_the_order(data_dir: Path) -> None:
    doc, _ = load_gltf_skeleton(data_dir / "models" / "Michelle.glb")
    assert animation_names(select_animations(doc, [1, 0])) == ["TPose", "SambaDance"]
    assert "animations" not in select_animations(doc, []).gltf
    for bad in ([0, 0], [2], [-1]):
        with pytest.raises(GltfError, match="does not fit 2 animation"):
            select_animations(doc, bad)


def test_an_unknown_extension_keeps_the_data(data_dir: Path) -> None:
    """Accessors reachable only through an extension puppetcap does not know stay."""
    doc, _ = load_gltf_skeleton(data_dir / "models" / "Michelle.glb")
    doc.gltf["extensionsUsed"] = [*doc.gltf.get("extensionsUsed", []), "VENDOR_unknown"]
    dropped = select_animations(doc, [0])
    assert len(dropped.gltf["accessors"]) == len(doc.gltf["accessors"])
    assert dropped.buffers[0] == doc.buffers[0]


def test_export_names_say_source_and_frames(data_dir: Path) -> None:
    motion = load_source_motion(str(data_dir / "cmu/bvh/10_01.bvh"))
    # CMU files start with a T-pose frame, which is dropped: file frames 1 to 802.
    assert motion.name == f"10_01:1-{motion.n_frames + 1}"


def test_keep_animations_on_the_command_line(data_dir: Path, tmp_path: Path) -> None:
    model = data_dir / "models" / "Michelle.glb"
    source = data_dir / "cmu/bvh/35_05.bvh"
    only, kept = tmp_path / "only.glb", tmp_path / "kept.glb"
    base = ["retarget", str(source), "--to", str(model), "--fps", "30"]
    assert main([*base, "-o", str(only)]) == 0
    assert main([*base, "-o", str(kept), "--keep-animations", "--name", "my walk"]) == 0
    assert animation_names(load_gltf(only)) == [load_source_motion(str(source)).name]
    assert animation_names(load_gltf(kept)) == ["my walk", "SambaDance", "TPose"]


def test_fbx_without_the_extra_says_how_to_get_it(
    data_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys
) -> None:
    """No bpy here (this environment has none; no Blender environment under the prefix)."""
    monkeypatch.delenv(ENV_BPY_PYTHON, raising=False)
    monkeypatch.setattr(sys, "prefix", str(tmp_path))
    assert find_bpy_python() is None
    out = tmp_path / "kick.fbx"
    args = ["retarget", str(data_dir / "cmu/bvh/10_01.bvh"), "--to"]
    code = main([*args, str(data_dir / "models/Xbot.glb"), "-o", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and not out.exists()
    assert err.count("\n") == 1 and INSTALL_HINT in err and "kick.fbx" in err
    target = load_target(data_dir / "models/Xbot.glb")
    with pytest.raises(RetargetError, match=r"pip install 'puppetcap\[fbx\]'"):
        write_export(out, target, swing(target.skeleton))
    monkeypatch.setenv(ENV_BPY_PYTHON, str(tmp_path / "no-such-python"))
    with pytest.raises(RetargetError, match="not a Python executable"):
        find_bpy_python()


def test_fbx_needs_a_gltf_model(
    data_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys
) -> None:
    monkeypatch.setenv(ENV_BPY_PYTHON, sys.executable)  # found: the model is checked next
    bvh = str(data_dir / "cmu/bvh/35_05.bvh")
    code = main(["retarget", bvh, "--to", bvh, "-o", str(tmp_path / "x.fbx")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1
    assert "a .fbx output needs a glTF target model" in err


def test_render_plays_the_first_animation(data_dir: Path, tmp_path: Path) -> None:
    """``puppetcap render OUT.glb`` draws the motion, also when the model's clips are kept."""
    from puppetcap.render.cli import load_subject

    doc, rig = load_gltf_skeleton(data_dir / "models" / "Xbot.glb")
    motion = swing(rig.skeleton, 7)
    out = tmp_path / "x.glb"
    write_gltf(retargeted_document(doc, rig, motion, motion.name, keep_animations=True), out)
    assert load_subject(str(out), None, None).n_frames == 7
    assert load_subject(str(out), None, "1").n_frames != 7
