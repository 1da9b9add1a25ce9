"""Bone mapping for the common naming schemes, on real and constructed skeletons."""

from __future__ import annotations

import glob
from pathlib import Path

import numpy as np
import pytest

from puppetcap.formats.gltf import load_gltf_skeleton
from puppetcap.formats.io import load_motion
from puppetcap.retarget.bone_map import (
    REQUIRED_JOINTS,
    automatic_bone_map,
    bone_map,
    load_map_file,
    split_name,
)
from puppetcap.retarget.errors import RetargetError
from puppetcap.skeleton.model import Skeleton


@pytest.mark.parametrize(
    ("name", "side", "core"),
    [
        ("mixamorig:LeftForeArm", "left", "forearm"),
        ("mixamorig:RightUpLeg", "right", "upleg"),
        ("leftUpperArm", "left", "upperarm"),  # VRM humanoid
        ("J_Bip_R_LowerLeg", "right", "lowerleg"),  # VRoid
        ("LeftHand", "left", "hand"),  # CMU BVH
        ("lhumerus", "left", "humerus"),  # CMU ASF
        ("rtibia", "right", "tibia"),
        ("UpperArm_L", "left", "upperarm"),  # Bandai Namco
        ("Foot_R", "right", "foot"),
        ("UpperArmL", "left", "upperarm"),  # plain
        ("upper_arm.L", "left", "upperarm"),  # Blender
        ("forearm.R", "right", "forearm"),
        ("Arm_L", "left", "arm"),
        ("Bip01 L Thigh", "left", "thigh"),
        ("LHipJoint", "left", "hipjoint"),
        ("Hips", None, "hips"),
        ("Spine1", None, "spine"),
        ("Body", None, "body"),
        ("root", None, "root"),
    ],
)
def test_split_name(name: str, side: str | None, core: str) -> None:
    assert split_name(name) == (side, core)


def chain_skeleton(names: dict[str, str]) -> Skeleton:
    """A humanoid T-pose skeleton whose bones carry the given names (canonical -> name)."""
    layout = [
        ("hips", None, (0, 1.0, 0)),
        ("spine", "hips", (0, 0.1, 0)),
        ("chest", "spine", (0, 0.25, 0)),
        ("neck", "chest", (0, 0.2, 0)),
        ("head", "neck", (0, 0.1, 0)),
    ]
    for side, sx in (("left", 1), ("right", -1)):
        layout += [
            (f"{side}_shoulder", "chest", (sx * 0.05, 0.15, 0)),
            (f"{side}_upper_arm", f"{side}_shoulder", (sx * 0.15, 0, 0)),
            (f"{side}_lower_arm", f"{side}_upper_arm", (sx * 0.3, 0, 0)),
            (f"{side}_hand", f"{side}_lower_arm", (sx * 0.25, 0, 0)),
            (f"{side}_upper_leg", "hips", (sx * 0.1, -0.05, 0)),
            (f"{side}_lower_leg", f"{side}_upper_leg", (0, -0.45, 0)),
            (f"{side}_foot", f"{side}_lower_leg", (0, -0.42, 0)),
            (f"{side}_toes", f"{side}_foot", (0, -0.05, 0.12)),
        ]
    index = {c: i for i, (c, _, _) in enumerate(layout)}
    parents = np.array([-1 if p is None else index[p] for _, p, _ in layout])
    offsets = np.array([o for _, _, o in layout], dtype=float)
    rest = np.tile([1.0, 0, 0, 0], (len(layout), 1))
    return Skeleton(tuple(names[c] for c, _, _ in layout), parents, offsets, rest)


LIMBS = ("shoulder", "upper_arm", "lower_arm", "hand", "upper_leg", "lower_leg", "foot", "toes")


def limb_names(words: tuple[str, ...]) -> dict[str, str]:
    return {f"{s}_{p}": w for s in ("left", "right") for p, w in zip(LIMBS, words, strict=True)}


SCHEMES = {
    "vrm": {
        **{"hips": "hips", "spine": "spine", "chest": "chest", "neck": "neck", "head": "head"},
        **{
            f"{s}_{p}": f"{s}{w}"
            for s in ("left", "right")
            for p, w in zip(
                LIMBS,
                (
                    "Shoulder",
                    "UpperArm",
                    "LowerArm",
                    "Hand",
                    "UpperLeg",
                    "LowerLeg",
                    "Foot",
                    "Toes",
                ),
                strict=True,
            )
        },
    },
    "blender": {
        **{
            "hips": "pelvis",
            "spine": "spine",
            "chest": "spine.003",
            "neck": "neck",
            "head": "head",
        },
        **{
            f"{s}_{p}": f"{w}.{s[0].upper()}"
            for s in ("left", "right")
            for p, w in zip(
                LIMBS,
                ("shoulder", "upper_arm", "forearm", "hand", "thigh", "shin", "foot", "toe"),
                strict=True,
            )
        },
    },
    "plain": {
        **{"hips": "Pelvis", "spine": "Spine", "chest": "Chest", "neck": "Neck", "head": "Head"},
        **{
            f"{s}_{p}": f"{w}_{s[0].upper()}"
            for s in ("left", "right")
            for p, w in zip(
                LIMBS,
                ("Clavicle", "Arm", "ForeArm", "Hand", "Thigh", "Calf", "Foot", "Toe"),
                strict=True,
            )
        },
    },
}


@pytest.mark.parametrize("name", sorted(SCHEMES))
def test_constructed_schemes_map_completely(name: str) -> None:
    names = SCHEMES[name]
    found = automatic_bone_map(chain_skeleton(names))
    assert found == names


def test_real_skeletons_map(data_dir: Path) -> None:
    cases = {
        data_dir / "models/Xbot.glb": {
            "left_lower_arm": "mixamorig:LeftForeArm",
            "chest": "mixamorig:Spine2",
        },
        data_dir / "models/Michelle.glb": {"right_toes": "mixamorig:RightToeBase"},
        data_dir / "models/RobotExpressive.glb": {
            "hips": "Body",
            "left_foot": "FootL",
            "right_lower_leg": "LowerLegR",
        },
    }
    for path, expected in cases.items():
        _, rig = load_gltf_skeleton(path)
        found = automatic_bone_map(rig.skeleton)
        assert set(REQUIRED_JOINTS) <= set(found), path
        for key, bone in expected.items():
            assert found[key] == bone, (path, key)
    cmu = automatic_bone_map(load_motion(data_dir / "cmu/bvh/35_05.bvh").skeleton)
    assert cmu["spine"] == "LowerBack" and cmu["left_upper_leg"] == "LeftUpLeg"
    bandai_file = sorted(glob.glob(str(data_dir / "bandai/dataset-1/data/*walk_normal*")))[0]
    bandai = automatic_bone_map(load_motion(bandai_file).skeleton)
    assert bandai["hips"] == "Hips" and bandai["left_lower_leg"] == "LowerLeg_L"
    assert len(bandai) == 21
    asf = automatic_bone_map(load_motion(data_dir / "cmu/asfamc/01_01.amc").skeleton)
    assert asf["hips"] == "root" and asf["left_upper_arm"] == "lhumerus"
    assert asf["right_lower_leg"] == "rtibia" and asf["chest"] == "thorax" and len(asf) == 21


def test_unmappable_skeleton_lists_the_bones() -> None:
    names = {**SCHEMES["plain"], "left_lower_arm": "Bone007", "left_hand": "Bone008"}
    names["right_lower_leg"] = "Bone012"
    skeleton = chain_skeleton(names)
    # A segment with an unknown name between two known ones is found from the hierarchy.
    assert automatic_bone_map(skeleton)["right_lower_leg"] == "Bone012"
    with pytest.raises(RetargetError) as info:
        bone_map(skeleton, source="odd.glb")
    message = str(info.value)
    assert message.startswith("odd.glb: could not map left_lower_arm;")
    assert "Bone007" in message and "Bone008" in message and "--map" in message
    assert "Bone012" not in message


def test_map_file_overrides(tmp_path: Path) -> None:
    names = {**SCHEMES["plain"], "left_lower_arm": "Bone007", "left_hand": "Bone008"}
    skeleton = chain_skeleton(names)
    map_file = tmp_path / "map.yaml"
    map_file.write_text("target:\n  left_lower_arm: Bone007\n  left_hand: Bone008\n")
    overrides = load_map_file(map_file)
    mapping = bone_map(skeleton, overrides["target"])
    assert skeleton.names[mapping["left_lower_arm"]] == "Bone007"
    flat = tmp_path / "flat.yaml"
    flat.write_text("left_lower_arm: Bone007\n")
    assert load_map_file(flat)["target"] == {"left_lower_arm": "Bone007"}


@pytest.mark.parametrize(
    ("text", "line", "fragment"),
    [
        ("left_lower_arm: Bone007\nelbow_left: X\n", 2, "unknown canonical joint 'elbow_left'"),
        ("left_hand: [1, 2]\n", 1, "expected a bone name"),
        ("- a\n- b\n", None, "expected a mapping"),
        ("left_hand: : :\n", 1, "not valid YAML"),
    ],
)
def test_bad_map_files(tmp_path: Path, text: str, line: int | None, fragment: str) -> None:
    path = tmp_path / "m.yaml"
    path.write_text(text)
    with pytest.raises(RetargetError) as info:
        load_map_file(path)
    assert fragment in str(info.value)
    assert info.value.path == str(path)
    assert info.value.line == line


def test_override_naming_a_missing_bone() -> None:
    skeleton = chain_skeleton(SCHEMES["vrm"])
    with pytest.raises(RetargetError, match="no bone named 'Nope'"):
        bone_map(skeleton, {"left_hand": "Nope"})
