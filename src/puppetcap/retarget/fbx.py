"""FBX output through Blender's own exporter (``bpy``, the ``fbx`` extra), in a subprocess.

``pip install 'puppetcap[fbx]'`` installs ``bpy`` (Blender as a Python module) beside
puppetcap. The conversion runs :mod:`puppetcap.retarget.blender_fbx` as a script in a
separate Python process: ``bpy`` is large, keeps global state and must own its process.
The interpreter that has ``bpy`` is, in this order:

1. ``$PUPPETCAP_BPY_PYTHON`` (a Python executable), if set;
2. this interpreter, if it can import ``bpy`` (``pip install 'puppetcap[fbx]'``);
3. ``bpy/bin/python`` inside this environment's prefix (``sys.prefix``): a separate
   environment for Blender, which ``make install`` creates for the checkout because the
   ``bpy`` wheel is built against NumPy 1.x and the project's lock holds NumPy 2.

Exporter settings and what they mean for Unity, Unreal and Maya: see
:data:`puppetcap.retarget.blender_fbx.FBX_SETTINGS` and docs/export.md.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from puppetcap.io_utils import atomic_path
from puppetcap.retarget.errors import RetargetError

ENV_BPY_PYTHON = "PUPPETCAP_BPY_PYTHON"

#: What to tell a user whose environment has no Blender module.
INSTALL_HINT = "FBX output needs Blender's Python module: pip install 'puppetcap[fbx]'"

#: Seconds one conversion may take (import, bake and export of a few thousand frames).
TIMEOUT = 900.0


@dataclass(frozen=True)
class FbxReport:
    """What Blender wrote.

    Attributes
    ----------
    armature : str
        The armature object's name (FBX takes are named ``ARMATURE|ACTION``).
    bones : int
    active_action : str
        The first animation of the GLB, the FBX's first take.
    actions : tuple of str
        Every action written, the active one first.
    frame_range : tuple of int
        First and last frame of the active action, at ``fps``.
    fps : float
    blender : str
        Blender's version.
    """

    armature: str
    bones: int
    active_action: str
    actions: tuple[str, ...]
    frame_range: tuple[int, int]
    fps: float
    blender: str


def blender_script() -> Path:
    """Return the script that runs inside Blender's Python (:mod:`~.blender_fbx`)."""
    return Path(__file__).resolve().with_name("blender_fbx.py")


def find_bpy_python(prefix: str | Path | None = None) -> Path | None:
    """Find the Python executable that can import ``bpy`` (see the module docstring).

    Parameters
    ----------
    prefix : str or Path, optional
        The environment to look in for a ``bpy`` environment; default ``sys.prefix``.

    Raises
    ------
    RetargetError
        If ``$PUPPETCAP_BPY_PYTHON`` names a file that does not exist.
    """
    explicit = os.environ.get(ENV_BPY_PYTHON)
    if explicit:
        path = Path(explicit).expanduser()
        if not path.is_file():
            raise RetargetError(
                f"${ENV_BPY_PYTHON} is {explicit!r}, which is not a Python executable",
                token=ENV_BPY_PYTHON,
            )
        return path
    if prefix is None and importlib.util.find_spec("bpy") is not None:
        return Path(sys.executable)
    side = Path(sys.prefix if prefix is None else prefix) / "bpy" / "bin" / "python"
    return side if side.is_file() else None


def write_fbx(
    source: str | Path, path: str | Path, fps: float, *, all_animations: bool = False
) -> FbxReport:
    """Convert a GLB/glTF export to FBX with Blender, atomically.

    Parameters
    ----------
    source : str or Path
        A ``.glb``/``.gltf`` whose first animation is the motion (an export of
        :func:`puppetcap.retarget.export.retargeted_document`).
    path : str or Path
        The ``.fbx`` to write.
    fps : float
        The motion's frame rate (frames/s); Blender's scene runs at it, so frame ``k`` of
        the FBX take is the motion's frame ``k``.
    all_animations : bool
        Write every animation of the file as its own take (default: only the first).

    Returns
    -------
    FbxReport

    Raises
    ------
    RetargetError
        Without the ``fbx`` extra (one line saying how to get it), or if Blender fails.
    """
    python = find_bpy_python()
    if python is None:
        raise RetargetError(INSTALL_HINT, path=path, token=".fbx")
    path = Path(path)
    with tempfile.TemporaryDirectory(prefix="puppetcap-fbx-") as scratch, atomic_path(path) as tmp:
        report_path = Path(scratch) / "report.json"
        command = [
            str(python),
            str(blender_script()),
            str(Path(source).resolve()),
            str(tmp.resolve()),
            "--fps",
            repr(float(fps)),
            "--report",
            str(report_path),
        ]
        if all_animations:
            command.append("--all-animations")
        try:
            done = subprocess.run(
                command, capture_output=True, text=True, check=False, timeout=TIMEOUT, cwd=scratch
            )
        except subprocess.TimeoutExpired:
            raise RetargetError(
                f"Blender took more than {TIMEOUT:.0f} s to write the FBX", path=path
            ) from None
        if done.returncode != 0 or not report_path.is_file():
            lines = [line for line in done.stderr.splitlines() if line.strip()]
            why = next((ln for ln in reversed(lines) if ln.startswith("blender_fbx:")), None)
            if why is None:
                why = lines[-1] if lines else f"exit code {done.returncode}"
            raise RetargetError(f"Blender could not write the FBX: {why}", path=path)
        raw = json.loads(report_path.read_text())
    return FbxReport(
        armature=str(raw["armature"]),
        bones=int(raw["bones"]),
        active_action=str(raw["active_action"]),
        actions=tuple(str(a) for a in raw["actions"]),
        frame_range=(int(raw["frame_range"][0]), int(raw["frame_range"][1])),
        fps=float(raw["fps"]),
        blender=str(raw["blender"]),
    )
