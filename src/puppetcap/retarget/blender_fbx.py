"""GLB -> FBX with Blender's own importer and exporter; runs inside a ``bpy`` interpreter.

Run as a script, never imported by puppetcap (it imports ``bpy``, which lives in the
``fbx`` extra and may sit in its own environment; see :mod:`puppetcap.retarget.fbx`)::

    python blender_fbx.py IN.glb OUT.fbx --fps 30 --report REPORT.json [--all-animations]

It imports the GLB into an empty scene whose frame rate is the motion's (so glTF time
``k / fps`` lands on frame ``k``), sets the scene's frame range to the active action's
(the export's first animation), and writes the FBX with :data:`FBX_SETTINGS`. The report
(JSON) names the armature, its bone count, the exported actions and the frame range.
Errors go to stderr as one line and exit code 1.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

#: Blender FBX exporter options (``bpy.ops.export_scene.fbx``), chosen for Unity, Unreal
#: and Maya (see docs/export.md):
#:
#: - scale: the scene's metres are written as FBX units with ``UnitScaleFactor`` 100
#:   ("FBX Units Scale": 1 unit = 100 cm), so no object carries a 100x or 0.01x scale;
#:   Unity imports at scale 1 in metres, Unreal and Maya convert to centimetres;
#: - axes: Y up, -Z forward (FBX's and Maya's default axis system, glTF's up axis);
#:   the axis system is written into the file and each tool converts to its own;
#: - bones: Y along the bone, X secondary (Blender's and Mixamo's joint orientation),
#:   no leaf ("_end") bones, every bone kept (not only deforming ones), the armature
#:   as a plain null node;
#: - animation: every frame baked, no key reduction, start and end keyed, one take per
#:   action, named ``Armature|ACTION``.
FBX_SETTINGS = {
    "use_selection": False,
    "object_types": {"ARMATURE", "MESH", "EMPTY"},
    "global_scale": 1.0,
    "apply_unit_scale": True,
    "apply_scale_options": "FBX_SCALE_UNITS",
    "use_space_transform": True,
    "bake_space_transform": False,
    "axis_forward": "-Z",
    "axis_up": "Y",
    "primary_bone_axis": "Y",
    "secondary_bone_axis": "X",
    "add_leaf_bones": False,
    "use_armature_deform_only": False,
    "armature_nodetype": "NULL",
    "mesh_smooth_type": "FACE",
    "use_mesh_modifiers": True,
    "bake_anim": True,
    "bake_anim_use_all_bones": True,
    "bake_anim_use_nla_strips": False,
    "bake_anim_use_all_actions": True,
    "bake_anim_force_startend_keying": True,
    "bake_anim_step": 1.0,
    "bake_anim_simplify_factor": 0.0,
    "path_mode": "COPY",
    "embed_textures": True,
}


def set_frame_rate(scene: object, fps: float) -> None:
    """Give ``scene`` the frame rate ``fps`` (integer ``fps`` and a ``fps_base`` ratio)."""
    rounded = max(1, round(fps))
    scene.render.fps = rounded  # type: ignore[attr-defined]
    scene.render.fps_base = rounded / fps  # type: ignore[attr-defined]


def convert(source: Path, target: Path, fps: float, all_animations: bool) -> dict[str, object]:
    """Import ``source`` (.glb/.gltf) and export ``target`` (.fbx); return the report."""
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    set_frame_rate(scene, fps)
    result = bpy.ops.import_scene.gltf(filepath=str(source))
    if "FINISHED" not in result:
        raise RuntimeError(f"Blender's glTF importer did not finish: {sorted(result)}")
    armatures = [obj for obj in bpy.data.objects if obj.type == "ARMATURE"]
    if len(armatures) != 1:
        raise RuntimeError(f"expected one armature in {source.name}, found {len(armatures)}")
    armature = armatures[0]
    data = armature.animation_data
    action = data.action if data is not None else None
    if action is None:
        raise RuntimeError(f"{source.name} has no animation on its armature")
    start, end = (math.floor(v + 0.5) for v in action.frame_range)
    scene.frame_start, scene.frame_end = start, end
    scene.frame_set(start)
    kept = [action]
    if not all_animations:
        for other in list(bpy.data.actions):
            if other != action:
                bpy.data.actions.remove(other)
        if data is not None:
            for track in list(data.nla_tracks):
                data.nla_tracks.remove(track)
    else:
        kept += [a for a in bpy.data.actions if a != action]
    result = bpy.ops.export_scene.fbx(filepath=str(target), **FBX_SETTINGS)
    if "FINISHED" not in result or not target.is_file():
        raise RuntimeError(f"Blender's FBX exporter did not finish: {sorted(result)}")
    return {
        "armature": armature.name,
        "bones": len(armature.data.bones),
        "active_action": action.name,
        "actions": [a.name for a in kept],
        "frame_range": [start, end],
        "fps": fps,
        "blender": bpy.app.version_string,
    }


def main(argv: list[str] | None = None) -> int:
    """Command line of the script (see the module docstring)."""
    parser = argparse.ArgumentParser(description="GLB -> FBX with Blender (bpy)")
    parser.add_argument("source", type=Path)
    parser.add_argument("target", type=Path)
    parser.add_argument("--fps", type=float, required=True)
    parser.add_argument("--report", type=Path, required=True)
    parser.add_argument("--all-animations", action="store_true")
    args = parser.parse_args(argv)
    try:
        report = convert(args.source, args.target, args.fps, args.all_animations)
    except Exception as exc:  # the one line the caller shows
        sys.stderr.write(f"\nblender_fbx: {type(exc).__name__}: {exc}\n")
        return 1
    args.report.write_text(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
