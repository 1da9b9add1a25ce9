"""Write a retargeted motion where animators open it: glTF/GLB, BVH or FBX.

- A glTF output is the target model with the motion as its first animation and, unless
  ``keep_animations``, its only one (the model's own clips are dropped, with their data;
  kept, they follow the motion in their old order). Its nodes rest at the motion's first
  frame, so a viewer and an importer (Blender makes the first animation the armature's
  active action; three.js lists it first) open where the motion starts.
- A BVH output holds the target's skeleton (file units) and the motion.
- An FBX output is that glTF converted by Blender's own exporter
  (:mod:`puppetcap.retarget.fbx`, the ``fbx`` extra).

The motion's name (:func:`puppetcap.retarget.sources.motion_label`, e.g. ``10_01:520-760``)
names the glTF animation and the FBX take.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from puppetcap.formats.gltf import GltfDocument, GltfSkeleton, add_animation, write_gltf
from puppetcap.formats.gltf.edit import pose_at_animation_start, select_animations
from puppetcap.formats.io import save_motion
from puppetcap.retarget.errors import RetargetError
from puppetcap.retarget.sources import Target
from puppetcap.skeleton.model import Motion

EXPORT_SUFFIXES = (".glb", ".gltf", ".bvh", ".fbx")


def retargeted_document(
    doc: GltfDocument,
    rig: GltfSkeleton,
    motion: Motion,
    name: str,
    *,
    keep_animations: bool = False,
) -> GltfDocument:
    """Return the model ``doc`` with ``motion`` as its first animation, posed at its start.

    Parameters
    ----------
    doc : GltfDocument
        The target model.
    rig : GltfSkeleton
        Its skin's skeleton (``motion`` is on ``rig.skeleton``).
    motion : Motion
    name : str
        The animation's name.
    keep_animations : bool
        Keep the model's own animations after the motion (default: drop them).

    Returns
    -------
    GltfDocument
        One buffer.
    """
    with_motion = add_animation(doc, rig, motion, name)
    n_old = len(doc.gltf.get("animations", []))
    order = [n_old] + (list(range(n_old)) if keep_animations else [])
    return pose_at_animation_start(select_animations(with_motion, order), 0)


def write_export(
    path: str | Path,
    target: Target,
    motion: Motion,
    *,
    name: str | None = None,
    keep_animations: bool = False,
) -> Path:
    """Write ``motion`` (on ``target.skeleton``) as a ``.glb``/``.gltf``/``.bvh``/``.fbx``.

    Parameters
    ----------
    path : str or Path
        The output; its suffix picks the format (see the module docstring).
    target : Target
        The character the motion was retargeted onto; a glTF model for glTF and FBX.
    motion : Motion
    name : str, optional
        The animation (glTF) or take (FBX) name; default ``motion.name``.
    keep_animations : bool
        Keep the model's own animations after the motion (glTF, FBX).

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    RetargetError
        For another suffix, a glTF/FBX output without a glTF model, or an FBX output
        without the ``fbx`` extra.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in EXPORT_SUFFIXES:
        raise RetargetError(
            f"output must end in {', '.join(EXPORT_SUFFIXES)}, got {path.name!r}",
            path=path,
            token=path.suffix,
        )
    if suffix == ".bvh":
        save_motion(path, motion)
        return path
    if target.doc is None or target.rig is None:
        raise RetargetError(
            f"a {suffix} output needs a glTF target model (--to MODEL.glb)", path=target.path
        )
    doc = retargeted_document(
        target.doc,
        target.rig,
        motion,
        name or motion.name or "puppetcap",
        keep_animations=keep_animations,
    )
    if suffix != ".fbx":
        write_gltf(doc, path)
        return path
    from puppetcap.retarget.fbx import write_fbx

    with tempfile.TemporaryDirectory(prefix="puppetcap-export-") as scratch:
        glb = Path(scratch) / f"{path.stem}.glb"
        write_gltf(doc, glb)
        write_fbx(glb, path, motion.fps, all_animations=keep_animations)
    return path
