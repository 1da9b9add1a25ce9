"""Where motions and target characters come from: files, database ids, glTF models.

A motion argument is a BVH/AMC file, or with a database (``--db DB``) a motion id with an
optional frame range ``ID[:START-END]`` (database frames, end exclusive, at the database's
rate). A database motion is read from its original file (full skeleton, original rate),
so the range is converted to that file's frames; the reference pose that the database
build drops (CMU's first frame) is skipped here too.

A loaded motion is named after its source and frames, ``TRIAL:START-END`` (end
exclusive; database frames for a database id, the file's own frames for a file), the
name its export's animation gets.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from puppetcap.formats.gltf import GltfDocument, GltfSkeleton, load_gltf_skeleton, skin_skeleton
from puppetcap.formats.io import load_motion, require_frames
from puppetcap.retarget.errors import RetargetError
from puppetcap.retarget.mannequin import MANNEQUIN, mannequin_document
from puppetcap.skeleton.model import Motion, Skeleton
from puppetcap.skeleton.rotations import quaternion_angle

MODEL_SUFFIXES = (".glb", ".gltf")
_ID = re.compile(r"^(\d+)(?::(\d*)-(\d*))?$")


def parse_motion_id(text: str) -> tuple[int, int | None, int | None]:
    """``"42"`` -> (42, None, None); ``"42:100-250"`` -> (42, 100, 250).

    Raises
    ------
    RetargetError
        If ``text`` is not of that form.
    """
    match = _ID.match(text.strip())
    if not match:
        raise RetargetError(
            f"expected a motion id like 42 or 42:100-250 (database frames), got {text!r}",
            token=text,
        )
    start = int(match.group(2)) if match.group(2) else None
    stop = int(match.group(3)) if match.group(3) else None
    return int(match.group(1)), start, stop


def motion_label(source: str, start: int, stop: int) -> str:
    """Return the name of a motion cut from ``source``: ``SOURCE:START-END`` (end exclusive).

    Parameters
    ----------
    source : str
        The trial (database motion) or file stem.
    start, stop : int
        The frames used, in the source's own frames (``stop`` exclusive).
    """
    return f"{source}:{start}-{stop}"


def load_db_motion(db_path: str | Path, motion_id: str) -> Motion:
    """Return a database motion (optionally a frame range of it) from its original file.

    Raises
    ------
    RetargetError
        For a bad id or range; ``MotionDbError`` for a bad database.
    """
    from puppetcap.motiondb.storage import MotionDb

    ident, start, stop = parse_motion_id(motion_id)
    db = MotionDb(db_path)
    record = db.record(ident)
    motion = load_motion(record.source)
    # Was the first frame (a reference pose) dropped when the database was built?
    span_all = (motion.n_frames - 1) / motion.fps * db.fps + 1
    span_dropped = (motion.n_frames - 2) / motion.fps * db.fps + 1
    skip = 1 if abs(span_dropped - record.n_frames) < abs(span_all - record.n_frames) else 0
    first = 0 if start is None else start
    last = record.n_frames if stop is None else stop
    if not 0 <= first < last <= record.n_frames:
        raise RetargetError(
            f"frame range {first}-{last} is outside motion {ident} (0-{record.n_frames})",
            path=db_path,
            token=motion_id,
        )
    ratio = motion.fps / db.fps
    a = skip + round(first * ratio)
    b = min(motion.n_frames, skip + round(last * ratio))
    out = motion.slice_frames(a, b)
    out.name = motion_label(record.trial, first, last)
    return out


def load_source_motion(
    motion: str, db: str | Path | None = None, asf: str | Path | None = None
) -> Motion:
    """Return the motion named on the command line: a file, or a database id with ``db``."""
    if db is not None:
        return load_db_motion(db, motion)
    if _ID.match(motion) and not Path(motion).exists():
        raise RetargetError(
            f"{motion!r} looks like a database motion id; give the database with --db DB",
            token=motion,
        )
    whole = require_frames(load_motion(motion, asf), motion)
    out = drop_reference_frame(whole)
    out.name = motion_label(Path(motion).stem, whole.n_frames - out.n_frames, whole.n_frames)
    return out


#: A first frame whose joints turn more than this (radians) by the second frame is a
#: reference pose (CMU BVH files start with a T-pose frame), not part of the action.
REFERENCE_JUMP = 0.5


def drop_reference_frame(motion: Motion) -> Motion:
    """Return the motion without a leading reference pose frame, if it has one."""
    if motion.n_frames < 3:
        return motion
    jump = quaternion_angle(motion.local_rotations[0], motion.local_rotations[1])
    if float(np.max(jump)) > REFERENCE_JUMP:
        return motion.slice_frames(1)
    return motion


@dataclass(frozen=True, eq=False)
class Target:
    """A target character: a skeleton, and for glTF models the document and rig.

    Attributes
    ----------
    path : Path
    skeleton : Skeleton
    doc : GltfDocument or None
    rig : GltfSkeleton or None
    """

    path: Path
    skeleton: Skeleton
    doc: GltfDocument | None
    rig: GltfSkeleton | None


def load_target(path: str | Path, skin: int = 0) -> Target:
    """Read a target character: a ``.glb``/``.gltf`` model or a ``.bvh`` skeleton.

    ``"mannequin"`` (when no file of that name exists) is the built-in character
    (:mod:`puppetcap.retarget.mannequin`), made in memory.

    Raises
    ------
    RetargetError
        For another file type.
    """
    path = Path(path)
    if str(path) == MANNEQUIN and not path.exists():
        doc = mannequin_document()
        gltf_rig = skin_skeleton(doc)
        return Target(path, gltf_rig.skeleton, doc, gltf_rig)
    suffix = path.suffix.lower()
    if suffix in MODEL_SUFFIXES:
        doc, rig = load_gltf_skeleton(path, skin)
        return Target(path, rig.skeleton, doc, rig)
    if suffix == ".bvh":
        return Target(path, load_motion(path).skeleton, None, None)
    raise RetargetError(
        f"expected a target model ending in .glb, .gltf or .bvh, got {path.name!r}",
        path=path,
        token=path.suffix,
    )


def frame_range_ok(motion: Motion) -> Motion:
    """Return the motion, checked to hold at least two frames of finite values.

    Raises
    ------
    RetargetError
        If it is shorter or holds NaN.
    """
    if motion.n_frames < 2:
        raise RetargetError(f"motion {motion.name!r} has {motion.n_frames} frame(s); need 2")
    if not np.all(np.isfinite(motion.local_rotations)):
        raise RetargetError(f"motion {motion.name!r} holds NaN rotations")
    return motion
