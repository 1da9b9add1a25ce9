"""Retarget a 10 s CMU clip onto Xbot and render it at 640x480 (seconds).

Figures:

- retarget: ``retarget()`` of 10 s of ``cmu/bvh/01_02.bvh`` (120 fps, 1200 frames) onto
  Xbot, including foot planting; baseline: forward kinematics of the same clip (the least
  any retargeter must compute), ratio retarget / FK; and the real-time factor.
- render: the retargeted clip drawn at 640x480, 30 fps (300 frames, skinned Xbot, ground,
  shadow map), seconds and frames per second; baseline: skinning the mesh for the same
  frames without drawing, ratio render / skinning.
"""

from __future__ import annotations

import time

import numpy as np

from puppetcap.formats.gltf import load_gltf_skeleton
from puppetcap.formats.io import load_motion
from puppetcap.paths import resolve_data_dir
from puppetcap.render.preview import character_subject, render_frames
from puppetcap.render.skinning import load_character, node_world_for_motion, pose_mesh
from puppetcap.retarget.core import retarget
from puppetcap.skeleton.kinematics import forward_kinematics, resample

SECONDS = 10.0


def main() -> None:
    data = resolve_data_dir()
    source = load_motion(data / "cmu/bvh/01_02.bvh")
    source = source.slice_frames(1, 1 + round(SECONDS * source.fps))
    doc, rig = load_gltf_skeleton(data / "models/Xbot.glb")

    start = time.perf_counter()
    forward_kinematics(source)
    fk_s = time.perf_counter() - start
    retarget(source, rig.skeleton)  # warm-up (numba caches, imports)
    start = time.perf_counter()
    result = retarget(source, rig.skeleton)
    retarget_s = time.perf_counter() - start
    print(f"source: {source.n_frames} frames, {source.duration:.1f} s at {source.fps:.0f} fps")
    print(f"forward kinematics (baseline): {fk_s:.3f} s")
    print(
        f"retarget onto Xbot: {retarget_s:.3f} s  ratio {retarget_s / fk_s:.1f}x FK, "
        f"{source.duration / retarget_s:.0f}x real time"
    )

    clip = resample(result.motion, 30.0)
    subject = character_subject(doc, rig, clip)
    frames = list(range(clip.n_frames))
    character = load_character(doc, rig)
    start = time.perf_counter()
    for f in frames:
        pose_mesh(character, node_world_for_motion(character, clip, np.array([f]))[0])
    skin_s = time.perf_counter() - start
    next(render_frames(subject, (640, 480), [0]))  # warm-up (numba compile)
    start = time.perf_counter()
    for _ in render_frames(subject, (640, 480), frames):
        pass
    render_s = time.perf_counter() - start
    print(f"skinning {len(frames)} frames (baseline): {skin_s:.2f} s")
    print(
        f"render {len(frames)} frames at 640x480: {render_s:.2f} s  "
        f"({len(frames) / render_s:.1f} frames/s)  ratio {render_s / skin_s:.1f}x skinning"
    )


if __name__ == "__main__":
    main()
