"""Blender side of the interop tests: import files as an animator would and report.

Runs inside a Python that has ``bpy`` (never imported by pytest)::

    python blender_probe.py SPEC.json OUT.json

SPEC is a list of ``{"file", "kind" ("gltf"|"bvh"|"fbx"), "fps", "bones", "frames"}``.
Each file is imported into an empty scene running at ``fps`` (so a motion's frame ``k``
is keyed on a whole frame) with the importer's default options. For each file OUT holds
the armatures, the bone count, the active action, every action, the active action's frame
range, and the world position of each bone in ``bones`` (pose-bone head) at frame
``frame_range[0] + k`` for each ``k`` in ``frames``. Positions are Blender world
coordinates: Z up, scene units (metres for glTF and FBX, file units for BVH).
"""

from __future__ import annotations

import json
import sys
import traceback
from pathlib import Path


def probe(item: dict) -> dict:
    """Import one file and measure it (see the module docstring)."""
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    fps = float(item["fps"])
    scene.render.fps = max(1, round(fps))
    scene.render.fps_base = scene.render.fps / fps
    path = str(item["file"])
    if item["kind"] == "gltf":
        bpy.ops.import_scene.gltf(filepath=path)
    elif item["kind"] == "bvh":
        bpy.ops.import_anim.bvh(filepath=path)
    elif item["kind"] == "fbx":
        bpy.ops.import_scene.fbx(filepath=path)
    else:
        raise ValueError(f"unknown kind {item['kind']!r}")
    armatures = [obj for obj in bpy.data.objects if obj.type == "ARMATURE"]
    out: dict = {
        "armatures": [a.name for a in armatures],
        "actions": [a.name for a in bpy.data.actions],
        "blender": bpy.app.version_string,
    }
    if len(armatures) != 1:
        return out
    armature = armatures[0]
    out["bones"] = len(armature.data.bones)
    action = armature.animation_data.action if armature.animation_data else None
    out["active_action"] = action.name if action is not None else None
    if action is None:
        return out
    start, end = (float(v) for v in action.frame_range)
    out["frame_range"] = [start, end]
    positions = []
    for k in item["frames"]:
        scene.frame_set(round(start) + int(k))
        frame = {}
        for bone in item["bones"]:
            pose_bone = armature.pose.bones.get(bone)
            if pose_bone is not None:
                frame[bone] = list(armature.matrix_world @ pose_bone.head)
        positions.append(frame)
    out["positions"] = positions
    return out


def main() -> int:
    spec = json.loads(Path(sys.argv[1]).read_text())
    results = {}
    for item in spec:
        try:
            results[item["file"]] = probe(item)
        except Exception:
            results[item["file"]] = {"error": traceback.format_exc()}
    Path(sys.argv[2]).write_text(json.dumps(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
