"""The built-in mannequin: valid skinned glTF, bones the retargeter maps, body sized from
its skeleton, and the commands that make and use it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from khronos import khronos_validate
from puppetcap.cli import main
from puppetcap.formats.gltf import (
    load_gltf,
    load_mesh_parts,
    read_accessor,
    skin_skeleton,
)
from puppetcap.retarget.bone_map import CANONICAL_JOINTS, bone_map
from puppetcap.retarget.mannequin import BONES, mannequin_document, mannequin_skeleton


@pytest.fixture(scope="module")
def glb(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("mannequin") / "mannequin.glb"
    assert main(["model", "mannequin", "-o", str(out)]) == 0
    return out


def test_khronos_validator_finds_nothing(glb: Path) -> None:
    issues = khronos_validate(glb)["issues"]
    assert (issues["numErrors"], issues["numWarnings"]) == (0, 0), issues["messages"][:3]


def test_skinned_and_shaded(glb: Path) -> None:
    doc = load_gltf(glb)
    mesh = doc.gltf["meshes"][0]
    assert len(doc.gltf["skins"]) == 1 and len(doc.gltf["materials"]) == 2
    for primitive in mesh["primitives"]:
        attributes = primitive["attributes"]
        assert {"POSITION", "NORMAL", "JOINTS_0", "WEIGHTS_0"} <= set(attributes)
        normals = read_accessor(doc, attributes["NORMAL"])
        assert np.allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-5)
        weights = read_accessor(doc, attributes["WEIGHTS_0"])
        assert np.allclose(weights.sum(axis=1), 1.0)
    parts = load_mesh_parts(doc)
    assert sum(len(p.triangles) for p in parts) > 5000


def test_every_canonical_joint_is_mapped_by_name(glb: Path) -> None:
    rig = skin_skeleton(load_gltf(glb))
    assert sorted(rig.skeleton.names) == sorted(BONES)
    mapping = bone_map(rig.skeleton)
    assert set(mapping) == set(CANONICAL_JOINTS)
    for name, (_, canonical) in BONES.items():
        assert rig.skeleton.names[mapping[canonical]] == name


@pytest.mark.parametrize("height", [1.5, 1.75, 2.0])
def test_segments_are_sized_from_the_skeleton(height: float) -> None:
    man = mannequin_skeleton(height)
    doc = mannequin_document(man)
    world = man.world_positions()
    names = man.skeleton.names
    positions = read_accessor(doc, doc.gltf["meshes"][0]["primitives"][0]["attributes"]["POSITION"])
    joints = read_accessor(doc, doc.gltf["meshes"][0]["primitives"][0]["attributes"]["JOINTS_0"])
    # the body spans the skeleton: head top at the height, soles near the floor
    assert abs(positions[:, 1].max() - height) < 0.03 * height
    assert -0.01 < positions[:, 1].min() < 0.02 * height
    # each limb's shape lies along its bone, as long as the bone
    for bone, child in (("LeftUpperLeg", "LeftLowerLeg"), ("RightLowerArm", "RightHand")):
        b, c = names.index(bone), names.index(child)
        vertices = positions[joints[:, 0] == b]
        axis = world[c] - world[b]
        length = float(np.linalg.norm(axis))
        along = (vertices - world[b]) @ (axis / length)
        assert along.min() > -0.02 * length and along.max() < 1.02 * length
        assert along.max() - along.min() > 0.95 * length


def test_height_must_be_positive(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["model", "mannequin", "-o", str(tmp_path / "m.glb"), "--height", "-1"])
    err = capsys.readouterr().err
    assert code == 2 and "height must be positive" in err and len(err.splitlines()) == 1
    code = main(["model", "mannequin", "-o", str(tmp_path / "m.fbx")])
    assert code == 2 and ".glb or .gltf" in capsys.readouterr().err


def test_retarget_to_mannequin(data_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "kick.glb"
    motion = data_dir / "cmu" / "bvh" / "10_01.bvh"
    assert main(["retarget", str(motion), "--to", "mannequin", "-o", str(out), "--fps", "30"]) == 0
    issues = khronos_validate(out)["issues"]
    assert issues["numErrors"] == 0
    doc = load_gltf(out)
    assert len(doc.gltf["animations"]) == 1
    bvh = tmp_path / "kick.bvh"
    assert main(["retarget", str(motion), "--to", "mannequin", "-o", str(bvh)]) == 0
    assert bvh.read_text().startswith("HIERARCHY\nROOT Hips")
    assert main(["info", str(bvh)]) == 0
