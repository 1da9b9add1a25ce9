"""The user's own characters: uploaded glTF models, checked, with their bone maps.

Each character lives in ``PROJECT/characters/NAME/``: ``model.glb`` (or ``model.gltf``, a
self-contained one with data-URI buffers) and ``bone_map.json`` (canonical joint -> bone
name, :data:`puppetcap.retarget.bone_map.CANONICAL_JOINTS`; the user's corrections over the
automatic mapping of :func:`puppetcap.retarget.bone_map.automatic_bone_map`). Both are
written atomically. The same map drives the live character, playback and exports.

An upload is refused, with one line naming the file and what was expected, when it is over
:data:`MAX_MODEL_BYTES`, not glTF 2.0, without a skin, its skin has more than one root
joint, or a texture does not decode. A model whose required joints are not all found is
kept: the page shows the missing ones and the user picks their bones before using it.

Each mapping row has a status: ``ok`` (the bone's name says the part and the side),
``doubtful`` (found from the hierarchy alone, or the name says another part), ``user``
(picked by the user), ``missing`` (not found; required joints block the character) or
``unmapped`` (not found, optional).
"""

from __future__ import annotations

import base64
import re
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from puppetcap.errors import PuppetcapError
from puppetcap.formats.gltf import GltfDocument, GltfSkeleton
from puppetcap.io_utils import atomic_write_bytes, atomic_write_text
from puppetcap.studio.errors import StudioError

#: Largest model accepted, bytes.
MAX_MODEL_BYTES = 32 * 1024 * 1024
#: A character's name: letters, digits, ``_`` and ``-`` (from the file name).
NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]{0,63}$")
MAP_FILE = "bone_map.json"


@dataclass(frozen=True, eq=False)
class LoadedCharacter:
    """A character ready to drive: the document, its skin's skeleton and the bone map."""

    name: str
    path: Path
    doc: GltfDocument
    gltf_rig: GltfSkeleton
    overrides: dict[str, str]


def character_name(filename: str) -> str:
    """Return a character name from an uploaded file's name (``Xbot.glb`` -> ``Xbot``)."""
    stem = Path(str(filename)).name
    for suffix in (".glb", ".gltf"):
        if stem.lower().endswith(suffix):
            stem = stem[: -len(suffix)]
    name = re.sub(r"[^A-Za-z0-9_-]+", "_", stem).strip("_")[:64]
    if not name or not NAME.match(name):
        raise StudioError(f"model name {filename!r}: expected letters, digits, _ or -")
    if name == "mannequin":
        raise StudioError(f"{filename}: mannequin is the built-in character; rename the file")
    return name


def _check_textures(doc: GltfDocument, label: str) -> None:
    import cv2
    import numpy as np

    from puppetcap.formats.gltf.container import buffer_view_bytes

    for i, image in enumerate(doc.gltf.get("images", [])):
        where = f"images[{i}]" + (f" ({image['name']})" if image.get("name") else "")
        try:
            if "bufferView" in image:
                raw = buffer_view_bytes(doc, int(image["bufferView"]))
            elif str(image.get("uri", "")).startswith("data:"):
                raw = base64.b64decode(str(image["uri"]).split(",", 1)[1])
            else:
                raise StudioError(
                    f"{label}: {where} refers to the file {image.get('uri')!r}; upload a .glb "
                    "(or a .gltf with its textures embedded)",
                    token=where,
                )
        except (ValueError, IndexError, KeyError, TypeError):
            raise StudioError(f"{label}: {where} cannot be read", token=where) from None
        decoded = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_UNCHANGED)
        if decoded is None:
            raise StudioError(
                f"{label}: texture {where} does not decode ({len(raw)} bytes, "
                f"{image.get('mimeType', 'no mimeType')}); expected a PNG or JPEG image",
                token=where,
            )


def check_model(path: Path, label: str) -> tuple[GltfDocument, GltfSkeleton]:
    """Load and check a model file; the document and its skin's skeleton.

    Raises
    ------
    StudioError
        Not glTF, no skin, several roots, a texture that does not decode, a buffer that is
        missing; the message names ``label`` (the uploaded file's name).
    """
    from puppetcap.formats.gltf import load_gltf, skin_skeleton

    try:
        doc = load_gltf(path)
    except PuppetcapError as exc:
        raise StudioError(f"{label}: not a glTF 2.0 model ({_reason(exc)})") from None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise StudioError(f"{label}: not a glTF 2.0 model ({exc})") from None
    if not doc.gltf.get("skins"):
        raise StudioError(
            f"{label}: the model has no skin (no bones); expected a rigged (skinned) character",
            token="skins",
        )
    try:
        gltf_rig = skin_skeleton(doc)
    except PuppetcapError as exc:
        raise StudioError(f"{label}: {_reason(exc)}") from None
    except (ValueError, KeyError, IndexError, TypeError) as exc:
        raise StudioError(f"{label}: a broken skin ({exc})") from None
    _check_textures(doc, label)
    return doc, gltf_rig


def _reason(exc: PuppetcapError) -> str:
    """Return the message of a stage error without the temporary file's path."""
    text = str(exc)
    return text.split(": ", 1)[1] if text.startswith("/") and ": " in text else text


def mapping_rows(gltf_rig: GltfSkeleton, overrides: dict[str, str]) -> list[dict[str, Any]]:
    """Return the mapping as shown: one row per canonical joint (see the module docstring)."""
    from puppetcap.retarget.bone_map import (
        _WORDS,
        CANONICAL_JOINTS,
        REQUIRED_JOINTS,
        automatic_bone_map,
        split_name,
    )

    skeleton = gltf_rig.skeleton
    auto = automatic_bone_map(skeleton)
    rows = []
    for joint in CANONICAL_JOINTS:
        side, _, part = (
            joint.partition("_")
            if joint.startswith(("left_", "right_"))
            else (
                None,
                "",
                joint,
            )
        )
        bone = overrides.get(joint, auto.get(joint))
        if joint in overrides and overrides[joint] in skeleton.names:
            status = "user"
        elif bone is None:
            status = "missing" if joint in REQUIRED_JOINTS else "unmapped"
        else:
            bone_side, core = split_name(bone)
            says_part = core in _WORDS.get(part, ())
            says_side = side is None or bone_side == side
            status = "ok" if says_part and says_side else "doubtful"
            if part in ("spine", "chest", "neck") and says_side:
                status = "ok"  # these come from the hierarchy by design
        rows.append(
            {
                "joint": joint,
                "bone": bone,
                "status": status,
                "required": joint in REQUIRED_JOINTS,
                "automatic": auto.get(joint),
            }
        )
    return rows


class CharacterStore:
    """The characters in ``PROJECT/characters``.

    Parameters
    ----------
    project : Path
    """

    def __init__(self, project: Path) -> None:
        self.folder = project / "characters"

    def _dir(self, name: str) -> Path:
        if not isinstance(name, str) or not NAME.match(name):
            raise KeyError(name)
        folder = self.folder / name
        if not folder.is_dir():
            raise KeyError(name)
        return folder

    def model_path(self, name: str) -> Path:
        """Return the model file of character ``name``; KeyError if unknown."""
        folder = self._dir(name)
        for candidate in ("model.glb", "model.gltf"):
            if (folder / candidate).is_file():
                return folder / candidate
        raise KeyError(name)

    def names(self) -> list[str]:
        """Return the characters uploaded, sorted."""
        if not self.folder.is_dir():
            return []
        out = []
        for folder in sorted(self.folder.iterdir()):
            if NAME.match(folder.name) and any(
                (folder / f).is_file() for f in ("model.glb", "model.gltf")
            ):
                out.append(folder.name)
        return out

    def overrides(self, name: str) -> dict[str, str]:
        """Return the saved bone map of ``name`` (empty when there is none)."""
        from puppetcap.textio import read_json

        path = self._dir(name) / MAP_FILE
        if not path.is_file():
            return {}
        data = read_json(path, "a bone map (JSON)")
        if not isinstance(data, dict):
            raise StudioError("expected {canonical joint: bone name}", path=path)
        return {str(k): str(v) for k, v in data.items() if isinstance(v, str)}

    def upload(self, filename: str, data: bytes, scratch: Path) -> str:
        """Check an uploaded model and keep it; its character name.

        Parameters
        ----------
        filename : str
            The uploaded file's name (the character's name comes from it).
        data : bytes
            The file.
        scratch : Path
            A folder for the check (the model is loaded from a file there).

        Raises
        ------
        StudioError
            For a model that is refused (see the module docstring).
        """
        label = Path(str(filename)).name or "the model"
        if len(data) > MAX_MODEL_BYTES:
            raise StudioError(
                f"{label}: {len(data) / 2**20:.1f} MB is over the limit of "
                f"{MAX_MODEL_BYTES // 2**20} MB",
                token="size",
            )
        if not data:
            raise StudioError(f"{label}: the file is empty; expected a .glb or .gltf model")
        name = character_name(label)
        suffix = ".glb" if data[:4] == b"glTF" else ".gltf"
        scratch.mkdir(parents=True, exist_ok=True)
        probe = scratch / f"upload-{name}{suffix}"
        probe.write_bytes(data)
        try:
            check_model(probe, label)
        finally:
            probe.unlink(missing_ok=True)
        folder = self.folder / name
        for old in ("model.glb", "model.gltf", MAP_FILE):
            (folder / old).unlink(missing_ok=True)
        atomic_write_bytes(folder / f"model{suffix}", data)
        return name

    def delete(self, name: str) -> None:
        """Remove a character and its map."""
        shutil.rmtree(self._dir(name))

    def load(self, name: str) -> LoadedCharacter:
        """Load character ``name`` with its bone map; KeyError if unknown."""
        path = self.model_path(name)
        doc, gltf_rig = check_model(path, path.name)
        return LoadedCharacter(name, path, doc, gltf_rig, self.overrides(name))

    def save_map(self, name: str, gltf_rig: GltfSkeleton, entries: Any) -> dict[str, str]:
        """Check and save a bone map ``{canonical joint: bone name or null}``; the map saved.

        ``null`` restores the automatic choice for that joint.

        Raises
        ------
        StudioError
            An unknown joint or bone, or a map that leaves a required joint out.
        """
        import json

        from puppetcap.retarget.bone_map import CANONICAL_JOINTS, bone_map

        if not isinstance(entries, dict):
            raise StudioError('bone map: expected {"left_hand": "BoneName", ...}', token="map")
        current = self.overrides(name)
        names = gltf_rig.skeleton.names
        for joint, bone in entries.items():
            if joint not in CANONICAL_JOINTS:
                raise StudioError(
                    f"bone map: unknown joint {joint!r}; expected one of "
                    f"{', '.join(CANONICAL_JOINTS)}",
                    token=str(joint),
                )
            if bone is None:
                current.pop(joint, None)
            elif not isinstance(bone, str) or bone not in names:
                raise StudioError(f"bone map: {joint}: no bone named {bone!r}", token=str(joint))
            else:
                current[joint] = bone
        try:
            bone_map(gltf_rig.skeleton, current)
        except PuppetcapError as exc:
            raise StudioError(f"bone map: {exc}") from None
        text = json.dumps(dict(sorted(current.items())), indent=2)
        atomic_write_text(self._dir(name) / MAP_FILE, text + "\n")
        return current
