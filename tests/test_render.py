"""Offscreen previews: skinning, framing, contact sheets of retargeted clips, video output.

Every model x motion contact sheet is written for a reviewer to ``$PUPPETCAP_SHEETS`` if
set, else to ``contact-sheets/`` under pytest's base temporary directory (the path is
printed; run with ``-s`` to see it).
"""

from __future__ import annotations

import os
from pathlib import Path

import imageio.v2 as imageio
import imageio.v3 as iio
import numpy as np
import pytest

from puppetcap.formats.gltf import load_gltf_skeleton
from puppetcap.formats.io import load_motion
from puppetcap.render.cli import parse_size
from puppetcap.render.errors import RenderError
from puppetcap.render.preview import (
    character_subject,
    contact_sheet,
    render_frames,
    skeleton_subject,
    write_image,
    write_preview,
)
from puppetcap.render.skinning import load_character, node_world_for_motion, pose_mesh
from puppetcap.retarget.bone_map import automatic_bone_map
from puppetcap.retarget.core import retarget
from puppetcap.skeleton.kinematics import resample
from puppetcap.skeleton.model import rest_motion
from puppetcap.skeleton.rotations import quaternion_from_axis_angle

MODELS = ("Xbot", "RobotExpressive", "Michelle")
CLIPS = {
    "cmu-walk": ("cmu/bvh/35_05.bvh", 1, 241),
    "cmu-kick": ("cmu/bvh/10_01.bvh", 520, 760),
    "bandai-walk": ("bandai/dataset-1/data/dataset-1_walk_normal_001.bvh", 0, 60),
}


@pytest.fixture(scope="module")
def sheet_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``$PUPPETCAP_SHEETS`` if set (to keep them), else pytest's base temporary directory."""
    wanted = os.environ.get("PUPPETCAP_SHEETS")
    path = Path(wanted) if wanted else tmp_path_factory.getbasetemp() / "contact-sheets"
    path.mkdir(parents=True, exist_ok=True)
    print(f"\ncontact sheets: {path}")
    return path


def subject_pixels(image: np.ndarray) -> np.ndarray:
    """Pixels of the character: coloured (ground, shadow and background are all grey)."""
    return np.ptp(image.astype(int), axis=2) >= 10


@pytest.mark.parametrize("clip", sorted(CLIPS))
@pytest.mark.parametrize("model", MODELS)
def test_contact_sheet(data_dir: Path, sheet_dir: Path, model: str, clip: str) -> None:
    path, start, stop = CLIPS[clip]
    source = resample(load_motion(data_dir / path).slice_frames(start, stop), 30.0)
    doc, rig = load_gltf_skeleton(data_dir / "models" / f"{model}.glb")
    result = retarget(source, rig.skeleton)
    subject = character_subject(doc, rig, result.motion)
    tile = (160, 160)
    sheet = contact_sheet(subject, 8, tile, 4, f"{model} {clip}")
    out = sheet_dir / f"{model}-{clip}.png"
    write_image(out, sheet)
    assert out.stat().st_size > 10_000
    tiles = [
        sheet[28 + r * tile[1] : 28 + (r + 1) * tile[1], c * tile[0] : (c + 1) * tile[0]]
        for r in range(2)
        for c in range(4)
    ]
    coloured = [subject_pixels(t) for t in tiles]
    for k, mask in enumerate(coloured):
        # The character is in view (coloured pixels), not cut by the frame's edges.
        assert mask.sum() > 300, (k, int(mask.sum()))
        assert not mask[:, :2].any() and not mask[:, -2:].any() and not mask[:2].any(), k
    # It moves: the silhouettes differ between tiles.
    changes = [np.mean(coloured[k] ^ coloured[k + 1]) for k in range(7)]
    assert max(changes) > 0.01


def test_linear_blend_skinning_moves_only_weighted_vertices(data_dir: Path) -> None:
    doc, rig = load_gltf_skeleton(data_dir / "models" / "Xbot.glb")
    character = load_character(doc, rig)
    skel = rig.skeleton
    still = rest_motion(skel, 2)
    moved = rest_motion(skel, 2)
    arm = skel.index(automatic_bone_map(skel)["left_upper_arm"])
    moved.local_rotations[1, arm] = quaternion_from_axis_angle([0.0, 0.0, 1.0], np.radians(60))
    rest_mesh = pose_mesh(character, node_world_for_motion(character, still, np.array([1]))[0])
    arm_mesh = pose_mesh(character, node_world_for_motion(character, moved, np.array([1]))[0])
    # Skin joints below the upper arm (the arm's subtree), as skin joint indices.
    subtree = {j for j in range(skel.n_joints) if arm in skel.chain_to_root(j)}
    skin_joints = doc.gltf["skins"][0]["joints"]
    arm_skin = np.array([skin_joints.index(rig.joint_nodes[j]) for j in subtree])
    weight_on_arm = np.zeros(len(rest_mesh.positions))
    offset = 0
    for part in character.parts:
        n = len(part.positions)
        on = np.isin(part.joints, arm_skin) & (part.weights > 0)
        weight_on_arm[offset : offset + n] = (part.weights * on).sum(axis=1)
        offset += n
    shift = np.linalg.norm(arm_mesh.positions - rest_mesh.positions, axis=1)
    assert shift[weight_on_arm == 0].max() < 1e-9
    assert np.median(shift[weight_on_arm > 0.99]) > 0.05  # hand and forearm swing away
    # At rest the skinned character stands on the floor and is about 1.8 m tall.
    assert abs(rest_mesh.positions[:, 1].min()) < 0.02
    assert 1.6 < np.ptp(rest_mesh.positions[:, 1]) < 2.0


def test_skeleton_preview_colours_sides(data_dir: Path, tmp_path: Path) -> None:
    motion = load_motion(data_dir / "cmu/bvh/10_04.bvh").slice_frames(1, 60)
    subject = skeleton_subject(motion)
    image = next(render_frames(subject, (200, 160), [30]))
    assert image.shape == (160, 200, 3)
    r, g, b = (image[..., k].astype(int) for k in range(3))
    assert np.sum((b > r + 60) & (b > g + 30)) > 30  # left bones blue
    assert np.sum((r > b + 60) & (r > g + 40)) > 30  # right bones red


def test_preview_files(data_dir: Path, tmp_path: Path) -> None:
    doc, rig = load_gltf_skeleton(data_dir / "models" / "RobotExpressive.glb")
    source = resample(load_motion(data_dir / "cmu/bvh/35_05.bvh").slice_frames(1, 121), 30.0)
    subject = character_subject(doc, rig, retarget(source, rig.skeleton).motion)
    gif, mp4, png = tmp_path / "a.gif", tmp_path / "a.mp4", tmp_path / "a.png"
    assert write_preview(gif, subject, (64, 48), fps=10) == 10
    assert write_preview(mp4, subject, (96, 64), fps=10) == 10
    assert write_preview(png, subject, (80, 60)) == 1
    assert iio.imread(gif, index=None).shape == (10, 48, 64, 3)
    reader = imageio.get_reader(mp4)
    count = sum(1 for _ in reader)
    reader.close()
    assert count == 10
    assert iio.imread(png).shape == (60, 80, 3)
    with pytest.raises(RenderError, match="expected an output ending"):
        write_preview(tmp_path / "a.avi", subject, (64, 48))


def test_size_option() -> None:
    assert parse_size("640x480") == (640, 480)
    for bad in ("640", "0x10", "10x99999", "axb"):
        with pytest.raises(RenderError, match="--size"):
            parse_size(bad)


def test_base_colour_texture_is_drawn(data_dir: Path) -> None:
    """Michelle's base colour texture is rasterized with UVs; the robot has none."""
    doc, rig = load_gltf_skeleton(data_dir / "models" / "Michelle.glb")
    character = load_character(doc, rig)
    assert character.texture is not None and character.texture.shape[2] == 3
    still = rest_motion(rig.skeleton, 1)
    mesh = pose_mesh(character, node_world_for_motion(character, still, np.array([0]))[0])
    assert mesh.textured is not None and mesh.textured.all()
    assert mesh.uvs is not None
    h, w = character.texture.shape[:2]
    assert mesh.uvs[:, 0].min() >= -0.5 and mesh.uvs[:, 0].max() <= w - 0.5
    assert mesh.uvs[:, 1].min() >= -0.5 and mesh.uvs[:, 1].max() <= h - 0.5
    robot_doc, robot_rig = load_gltf_skeleton(data_dir / "models" / "RobotExpressive.glb")
    assert load_character(robot_doc, robot_rig).texture is None
