"""Sharded motion databases: normal databases side by side, named by a manifest.

Layout of a sharded database directory ``DIR``::

    DIR/manifest.json       the shards, their sizes and checksums (below)
    DIR/shard-000/          a normal database (:mod:`puppetcap.motiondb.storage` layout)
    DIR/shard-001/
    ...

``manifest.json``::

    {"format": "puppetcap-sharded-motion-db", "version": 1,
     "rig": "humanoid-10", "joint_names": [...], "euler_order": "YXZ", "fps": 30.0,
     "next_id": 881,
     "shards": [{"name": "shard-000", "motions": 440, "frames": 151234,
                 "generation": "gen-000001",
                 "sha256": {"meta.sqlite": "...", "frames.f32": "..."}}, ...]}

Conventions this module relies on:

- Each shard is a complete database (its own frames, metadata and the per-joint ranges the
  affected-joints index is computed from) that :class:`~puppetcap.motiondb.storage.MotionDb`
  opens. Motion ids are **global**: a motion keeps its id in whichever shard holds it, ids
  are never reused (the manifest's ``next_id``), and a motion lives in exactly one shard.
- Shards are **balanced by frames** (search time and memory go with frames, not motions):
  sharding assigns the longest motions first, each to the lightest shard (so the heaviest
  and the lightest differ by at most one motion's frames); ``add`` puts each new motion on
  the lightest shard; ``remove`` then moves motions from the heaviest shard to the lightest
  while their difference exceeds the longest motion (:func:`rebalance`).
- The checksums are SHA-256 of the live generation's two files. A reader that loads a
  shard's frames (:func:`open_shard` with ``verify``) compares them and names a shard that
  is missing, of another generation, or changed on disk (:class:`ShardError`).
- A change rewrites only the shards it touches (each through its own generation, as
  :mod:`~puppetcap.motiondb.storage` does) and then the manifest (temporary name, rename).
  Interrupted between the two, the manifest names the rewritten shard as changed, and
  ``db shard`` of the shards' contents repairs it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
import sqlite3
import tempfile
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import ExitStack
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from puppetcap.formats.io import find_motion_files
from puppetcap.io_utils import atomic_write
from puppetcap.motiondb.build import (
    DEFAULT_FPS,
    BuildReport,
    Skipped,
    _converted,
    build_database,
    default_cmu_index,
)
from puppetcap.motiondb.classes import read_labels_csv
from puppetcap.motiondb.errors import MotionDbError, ShardError
from puppetcap.motiondb.storage import (
    CURRENT_LINK,
    FORMAT_VERSION,
    FRAMES_FILE,
    META_FILE,
    MotionDb,
    MotionRecord,
    NewMotion,
    _new_generation,
    _write_meta,
    joint_ranges,
    wrap_angles,
)
from puppetcap.rig import load_rig

MANIFEST_FILE = "manifest.json"
MANIFEST_FORMAT = "puppetcap-sharded-motion-db"
MANIFEST_VERSION = 1
#: Files of a shard's generation covered by the manifest's checksums.
CHECKED_FILES = (META_FILE, FRAMES_FILE)


@dataclass(frozen=True)
class ShardInfo:
    """One shard as the manifest names it.

    Attributes
    ----------
    name : str
        Directory name inside the sharded database (``shard-000``).
    motions, frames : int
    generation : str
        The shard's live generation when the manifest was written.
    sha256 : dict of str to str
        Checksum of each of :data:`CHECKED_FILES`.
    """

    name: str
    motions: int
    frames: int
    generation: str
    sha256: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class Manifest:
    """The manifest of a sharded database (see the module docstring)."""

    rig: str
    joint_names: tuple[str, ...]
    euler_order: str
    fps: float
    next_id: int
    shards: tuple[ShardInfo, ...]

    def to_dict(self) -> dict[str, object]:
        """Return the JSON form."""
        return {
            "format": MANIFEST_FORMAT,
            "version": MANIFEST_VERSION,
            "rig": self.rig,
            "joint_names": list(self.joint_names),
            "euler_order": self.euler_order,
            "fps": self.fps,
            "next_id": self.next_id,
            "shards": [asdict(s) for s in self.shards],
        }


def is_sharded(path: str | Path) -> bool:
    """Whether ``path`` is a sharded database (has a manifest)."""
    return (Path(path) / MANIFEST_FILE).is_file()


def file_sha256(path: Path) -> str:
    """SHA-256 of a file, hex."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 22), b""):
            digest.update(block)
    return digest.hexdigest()


def read_manifest(path: str | Path) -> Manifest:
    """Read and check ``DIR/manifest.json``.

    Raises
    ------
    ShardError
        Naming the manifest and the field that is missing or wrong.
    """
    file = Path(path) / MANIFEST_FILE
    if not file.is_file():
        raise ShardError(f"not a sharded motion database (no {MANIFEST_FILE})", path=path)
    try:
        data = json.loads(file.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ShardError(f"manifest is not readable JSON ({exc})", path=file) from None
    if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT:
        raise ShardError(f"format {MANIFEST_FORMAT!r} expected", path=file, token="format")
    if data.get("version") != MANIFEST_VERSION:
        raise ShardError(
            f"version {MANIFEST_VERSION} expected, found {data.get('version')!r}",
            path=file,
            token="version",
        )
    try:
        shards = tuple(
            ShardInfo(
                str(s["name"]),
                int(s["motions"]),
                int(s["frames"]),
                str(s["generation"]),
                {str(k): str(v) for k, v in dict(s["sha256"]).items()},
            )
            for s in data["shards"]
        )
        manifest = Manifest(
            str(data["rig"]),
            tuple(str(j) for j in data["joint_names"]),
            str(data["euler_order"]),
            float(data["fps"]),
            int(data["next_id"]),
            shards,
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise ShardError(f"manifest field missing or malformed: {exc}", path=file) from None
    if not shards:
        raise ShardError("at least one shard expected", path=file, token="shards")
    for s in shards:
        if "/" in s.name or s.name.startswith("."):
            raise ShardError(f"a plain directory name expected, got {s.name!r}", path=file)
    return manifest


def write_manifest(path: str | Path, manifest: Manifest) -> None:
    """Write ``DIR/manifest.json`` (temporary name, then rename)."""
    with atomic_write(Path(path) / MANIFEST_FILE) as handle:
        handle.write(json.dumps(manifest.to_dict(), indent=2) + "\n")


def shard_info(root: Path, name: str) -> ShardInfo:
    """Return a shard's manifest entry as it is on disk now (sizes, generation, checksums)."""
    db = MotionDb(root / name)
    gen = (root / name / CURRENT_LINK).resolve()
    return ShardInfo(
        name,
        len(db.records),
        db.total_frames,
        gen.name,
        {f: file_sha256(gen / f) for f in CHECKED_FILES},
    )


def verify_shard(root: str | Path, info: ShardInfo, checksums: bool = True) -> Path:
    """Check a shard against its manifest entry; its live generation directory.

    Parameters
    ----------
    root : str or Path
        The sharded database.
    info : ShardInfo
    checksums : bool
        Also compare the SHA-256 of its files (reads them whole); without, only the
        generation and the file sizes are checked.

    Raises
    ------
    ShardError
        Naming the shard (and file) that is missing, of another generation, or changed.
    """
    shard = Path(root) / info.name
    if not (shard / CURRENT_LINK).exists():
        raise ShardError(f"shard {info.name} is missing", path=shard)
    gen = (shard / CURRENT_LINK).resolve()
    if gen.name != info.generation:
        raise ShardError(
            f"shard {info.name} is at {gen.name}, the manifest names {info.generation} "
            "(changed outside the sharded database)",
            path=shard,
        )
    for name in CHECKED_FILES:
        file = gen / name
        if not file.is_file():
            raise ShardError(f"shard {info.name} is missing {name}", path=file)
        if checksums and file_sha256(file) != info.sha256.get(name):
            raise ShardError(
                f"shard {info.name} is corrupt: {name} does not match its checksum in the manifest",
                path=file,
            )
    expected = info.frames * len_joint_columns(gen) * 4
    if (gen / FRAMES_FILE).stat().st_size != expected:
        raise ShardError(
            f"shard {info.name} is corrupt: {FRAMES_FILE} of {expected} bytes expected",
            path=gen / FRAMES_FILE,
        )
    return gen


def len_joint_columns(gen: Path) -> int:
    """Floats per frame in a generation's frames array (joints x 3), from its metadata."""
    try:
        con = sqlite3.connect(f"file:{gen / META_FILE}?mode=ro", uri=True)
        try:
            row = con.execute("SELECT value FROM info WHERE key = 'joint_names'").fetchone()
        finally:
            con.close()
    except sqlite3.Error as exc:
        raise ShardError(f"shard metadata is not readable ({exc})", path=gen / META_FILE) from None
    if row is None:
        raise ShardError("shard metadata has no joint_names", path=gen / META_FILE)
    return 3 * len(json.loads(row[0]))


def open_shard(root: str | Path, info: ShardInfo, verify: bool = True) -> MotionDb:
    """Open a shard as a :class:`MotionDb` (memory-mapped), checked against the manifest."""
    verify_shard(root, info, checksums=verify)
    try:
        return MotionDb(Path(root) / info.name)
    except MotionDbError as exc:
        raise ShardError(f"shard {info.name}: {exc.message}", path=exc.path) from None


class ShardedDb:
    """A sharded database opened for reading: its manifest and, on demand, its shards.

    Parameters
    ----------
    path : str or Path
        The sharded database directory.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.manifest = read_manifest(self.path)

    @property
    def shards(self) -> tuple[ShardInfo, ...]:
        """The manifest's shards."""
        return self.manifest.shards

    def shard_path(self, index: int) -> Path:
        """Directory of shard ``index``."""
        return self.path / self.shards[index].name

    def open(self, index: int, verify: bool = True) -> MotionDb:
        """Shard ``index`` as a memory-mapped :class:`MotionDb` (see :func:`open_shard`)."""
        return open_shard(self.path, self.shards[index], verify)

    def catalog(self) -> ShardCatalog:
        """Every shard's records and index ranges as one frameless database."""
        return ShardCatalog(self)

    @property
    def total_frames(self) -> int:
        """Frames over all shards (from the manifest)."""
        return sum(s.frames for s in self.shards)

    def summary(self) -> dict[str, object]:
        """Return counts per class and per shard, for ``db info``."""
        catalog = self.catalog()
        classes: dict[str, int] = {}
        for r in catalog.records:
            classes[r.label] = classes.get(r.label, 0) + 1
        n_floats = 3 * len(self.manifest.joint_names)
        return {
            "path": str(self.path),
            "rig": self.manifest.rig,
            "joints": list(self.manifest.joint_names),
            "fps": self.manifest.fps,
            "motions": len(catalog.records),
            "frames": self.total_frames,
            "seconds": self.total_frames / self.manifest.fps,
            "bytes": self.total_frames * n_floats * 4,
            "classes": dict(sorted(classes.items())),
            "shards": [asdict(s) for s in self.shards],
        }


class ShardCatalog(MotionDb):
    """The records and joint ranges of all shards, without their frames: a client's view.

    Enough for the affected-joints index over the whole database (its candidate floor is
    global) and for naming results; :meth:`angles` reads a motion from its shard.

    Attributes
    ----------
    shard_of_row : ndarray, shape (n_motions,), int
        Index of the shard holding each record (records are in shard order, then id order).
    """

    def __init__(self, sharded: ShardedDb) -> None:
        # the fields of MotionDb, gathered from the shards (no frames array of its own)
        m = sharded.manifest
        self.path = sharded.path
        self.sharded = sharded
        self.rig = m.rig
        self.joint_names = m.joint_names
        self.euler_order = m.euler_order
        self.fps = m.fps
        self.info = {"rig": m.rig, "fps": repr(m.fps), "next_id": str(m.next_id)}
        records: list[MotionRecord] = []
        ranges: list[np.ndarray] = []
        owners: list[int] = []
        self._shard_dbs: dict[int, MotionDb] = {}
        for k, info in enumerate(sharded.shards):
            db = open_shard(sharded.path, info, verify=False)
            if db.joint_names != m.joint_names or db.fps != m.fps:
                raise ShardError(
                    f"shard {info.name} has other joints or another frame rate than the manifest",
                    path=db.path,
                )
            records += db.records
            ranges.append(db.ranges)
            owners += [k] * len(db.records)
            self._shard_dbs[k] = db
        self.records = records
        self.ranges = np.concatenate(ranges) if records else np.zeros((0, len(m.joint_names), 3, 2))
        self.shard_of_row = np.asarray(owners, dtype=np.int64)
        self.frames = np.zeros((0, len(m.joint_names), 3), dtype=np.float32)
        self._row_of = {r.id: k for k, r in enumerate(records)}

    def shard_of(self, motion_id: int) -> int:
        """Index of the shard holding a motion."""
        row = self._row_of.get(motion_id)
        if row is None:
            raise MotionDbError(f"no motion with id {motion_id}", path=self.path)
        return int(self.shard_of_row[row])

    def angles(self, motion_id: int) -> np.ndarray:
        """Joint angles of one motion, read from its shard (a memory-mapped view)."""
        return self._shard_dbs[self.shard_of(motion_id)].angles(motion_id)


@dataclass(frozen=True)
class _Entry:
    """A motion to write into a shard: its record (id kept), angles and ranges."""

    record: MotionRecord
    angles: np.ndarray
    ranges: np.ndarray


def _entries(db: MotionDb, ids: Iterable[int]) -> Iterator[_Entry]:
    rows = {r.id: k for k, r in enumerate(db.records)}
    for motion_id in ids:
        k = rows[motion_id]
        yield _Entry(db.records[k], db.angles(motion_id), db.ranges[k])


def _new_entries(motions: Iterable[NewMotion], first_id: int) -> Iterator[_Entry]:
    for k, m in enumerate(motions):
        angles = np.ascontiguousarray(
            wrap_angles(np.asarray(m.angles, dtype=np.float64)), dtype=np.float32
        )
        record = m.record(first_id + k, 0, int(angles.shape[0]))
        yield _Entry(record, angles, joint_ranges(angles))


def _write_shard(path: Path, entries: Iterable[_Entry], manifest_base: Manifest) -> None:
    """Write a shard's new generation holding ``entries`` in order (ids kept)."""
    records: list[MotionRecord] = []
    ranges: list[np.ndarray] = []
    n_joints = len(manifest_base.joint_names)
    with _new_generation(path) as gen:
        offset = 0
        with open(gen / FRAMES_FILE, "wb") as handle:
            for e in entries:
                angles = np.ascontiguousarray(e.angles, dtype=np.float32)
                if angles.ndim != 3 or angles.shape[1:] != (n_joints, 3):
                    raise MotionDbError(
                        f"angles of shape (n_frames, {n_joints}, 3) expected, got {angles.shape}",
                        path=e.record.source,
                    )
                handle.write(angles.tobytes())
                records.append(
                    dataclasses.replace(
                        e.record, frame_offset=offset, n_frames=int(angles.shape[0])
                    )
                )
                ranges.append(np.asarray(e.ranges))
                offset += int(angles.shape[0])
        info = {
            "format_version": str(FORMAT_VERSION),
            "rig": manifest_base.rig,
            "joint_names": json.dumps(list(manifest_base.joint_names)),
            "euler_order": manifest_base.euler_order,
            "fps": repr(float(manifest_base.fps)),
            "total_frames": str(offset),
            "next_id": str(manifest_base.next_id),
        }
        _write_meta(gen, info, records, ranges)


def balanced_assignment(lengths: Sequence[int], n_shards: int) -> list[list[int]]:
    """Assign indices of ``lengths`` to shards: longest first, each to the lightest shard.

    Within a shard the indices are in increasing order. The heaviest and the lightest
    shard then differ by at most the longest length.
    """
    totals = [0] * n_shards
    groups: list[list[int]] = [[] for _ in range(n_shards)]
    for k in sorted(range(len(lengths)), key=lambda i: (-lengths[i], i)):
        lightest = min(range(n_shards), key=lambda s: (totals[s], s))
        groups[lightest].append(k)
        totals[lightest] += int(lengths[k])
    return [sorted(g) for g in groups]


def shard_name(index: int) -> str:
    """Directory name of shard ``index``."""
    return f"shard-{index:03d}"


def shard_database(
    source: str | Path,
    n_shards: int,
    output: str | Path,
    progress: Callable[[int, int], None] | None = None,
) -> ShardedDb:
    """Split a database into ``n_shards`` balanced shards (ids, ranges, frames kept).

    Parameters
    ----------
    source : str or Path
        A normal database.
    n_shards : int
        At least 1 and at most the number of motions.
    output : str or Path
        A new directory (must not exist or be empty).
    progress : callable, optional
        Called with (shards written, n_shards).

    Returns
    -------
    ShardedDb
    """
    db = MotionDb(source)
    if not 1 <= n_shards <= max(1, len(db.records)):
        raise ShardError(
            f"shard count in [1, {len(db.records)}] expected, got {n_shards}", token="shards"
        )
    target = Path(output)
    if target.exists() and (not target.is_dir() or any(target.iterdir())):
        raise ShardError("exists and is not empty; not overwriting", path=target)
    target.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))
    try:
        base = Manifest(
            db.rig,
            db.joint_names,
            db.euler_order,
            db.fps,
            int(db.info.get("next_id", len(db.records) + 1)),
            (),
        )
        groups = balanced_assignment([r.n_frames for r in db.records], n_shards)
        infos = []
        for k, rows in enumerate(groups):
            _write_shard(
                staging / shard_name(k), _entries(db, [db.records[r].id for r in rows]), base
            )
            infos.append(shard_info(staging, shard_name(k)))
            if progress is not None:
                progress(k + 1, n_shards)
        write_manifest(staging, Manifest(**{**asdict(base), "shards": tuple(infos)}))
        if target.exists():
            target.rmdir()
        staging.replace(target)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return ShardedDb(target)


def write_sharded(
    output: str | Path,
    motions: Iterable[NewMotion],
    n_shards: int,
    *,
    rig: str,
    joint_names: Sequence[str],
    euler_order: str,
    fps: float,
) -> ShardedDb:
    """Write a new sharded database from a stream of motions, in one pass.

    Each motion goes to the shard with the fewest frames so far (so the heaviest and the
    lightest differ by at most the longest motion) and is appended to that shard's frames
    file at once: memory holds one motion, never the database, and no whole database is
    written first (``db grow --shards``: 10M frames grow straight into their shards). Ids
    are 1, 2, ... in stream order; angles and per-joint ranges are stored as
    :func:`~puppetcap.motiondb.storage.write_db` stores them.

    Parameters
    ----------
    output : str or Path
        A new directory (must not exist or be empty).
    motions : iterable of NewMotion
        Consumed once, lazily.
    n_shards : int
        At least 1; a shard that receives no motion is an error.

    Returns
    -------
    ShardedDb
    """
    if n_shards < 1:
        raise ShardError(f"shard count >= 1 expected, got {n_shards}", token="shards")
    target = Path(output)
    if target.exists() and (not target.is_dir() or any(target.iterdir())):
        raise ShardError("exists and is not empty; not overwriting", path=target)
    target.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))
    n_joints = len(joint_names)
    records: list[list[MotionRecord]] = [[] for _ in range(n_shards)]
    ranges: list[list[np.ndarray]] = [[] for _ in range(n_shards)]
    totals = [0] * n_shards
    try:
        with ExitStack() as stack:
            gens = [
                stack.enter_context(_new_generation(staging / shard_name(k)))
                for k in range(n_shards)
            ]
            handles = [stack.enter_context(open(g / FRAMES_FILE, "wb")) for g in gens]
            motion_id = 0
            for m in motions:
                angles = np.asarray(m.angles, dtype=np.float64)
                if angles.ndim != 3 or angles.shape[1:] != (n_joints, 3) or not angles.shape[0]:
                    raise MotionDbError(
                        f"angles of shape (n_frames > 0, {n_joints}, 3) expected, "
                        f"got {angles.shape}",
                        path=m.source,
                    )
                motion_id += 1
                k = min(range(n_shards), key=lambda s: (totals[s], s))
                wrapped = wrap_angles(angles)
                handles[k].write(np.ascontiguousarray(wrapped, dtype=np.float32).tobytes())
                n = int(angles.shape[0])
                records[k].append(m.record(motion_id, totals[k], n))
                ranges[k].append(joint_ranges(wrapped))
                totals[k] += n
            empty = [shard_name(k) for k in range(n_shards) if not records[k]]
            if empty:
                raise ShardError(
                    f"{motion_id} motions for {n_shards} shards: {', '.join(empty)} would be empty",
                    token="shards",
                )
            for k, gen in enumerate(gens):
                handles[k].flush()
                os.fsync(handles[k].fileno())
                handles[k].close()
                info = {
                    "format_version": str(FORMAT_VERSION),
                    "rig": rig,
                    "joint_names": json.dumps(list(joint_names)),
                    "euler_order": euler_order,
                    "fps": repr(float(fps)),
                    "total_frames": str(totals[k]),
                    "next_id": str(motion_id + 1),
                }
                _write_meta(gen, info, records[k], ranges[k])
        manifest = Manifest(
            rig,
            tuple(joint_names),
            euler_order,
            float(fps),
            motion_id + 1,
            tuple(shard_info(staging, shard_name(k)) for k in range(n_shards)),
        )
        write_manifest(staging, manifest)
        if target.exists():
            target.rmdir()
        staging.replace(target)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return ShardedDb(target)


def _with_shards(manifest: Manifest, root: Path, changed: dict[int, None], next_id: int) -> None:
    infos = list(manifest.shards)
    for k in changed:
        infos[k] = shard_info(root, infos[k].name)
    write_manifest(
        root,
        Manifest(
            manifest.rig,
            manifest.joint_names,
            manifest.euler_order,
            manifest.fps,
            next_id,
            tuple(infos),
        ),
    )


def add_to_shards(path: str | Path, motions: Iterable[NewMotion]) -> list[MotionRecord]:
    """Add motions to a sharded database, each to the shard with the fewest frames.

    Returns
    -------
    list of MotionRecord
        The records added, with their new global ids.
    """
    root = Path(path)
    sharded = ShardedDb(root)
    manifest = sharded.manifest
    totals = [s.frames for s in manifest.shards]
    pending: dict[int, list[_Entry]] = {}
    added: list[MotionRecord] = []
    for entry in _new_entries(motions, manifest.next_id):
        lightest = min(range(len(totals)), key=lambda s: (totals[s], s))
        pending.setdefault(lightest, []).append(entry)
        totals[lightest] += entry.record.n_frames
        added.append(entry.record)
    if not added:
        return []
    next_id = added[-1].id + 1
    base = Manifest(**{**asdict(manifest), "next_id": next_id, "shards": ()})
    for k, new in pending.items():
        db = sharded.open(k)
        old = list(_entries(db, [r.id for r in db.records]))
        _write_shard(root / manifest.shards[k].name, old + new, base)
        del db, old
    _with_shards(manifest, root, dict.fromkeys(pending), next_id)
    return added


def remove_from_shards(path: str | Path, motion_ids: Iterable[int]) -> list[MotionRecord]:
    """Remove motions by id from a sharded database, then rebalance (:func:`rebalance`).

    Raises
    ------
    MotionDbError
        If an id is in no shard (nothing is changed then).
    """
    root = Path(path)
    sharded = ShardedDb(root)
    catalog = sharded.catalog()
    wanted = set(motion_ids)
    known = {r.id for r in catalog.records}
    missing = wanted - known
    if missing:
        raise MotionDbError(
            f"no motion with id {', '.join(str(i) for i in sorted(missing))}", path=path
        )
    removed = [r for r in catalog.records if r.id in wanted]
    touched: dict[int, None] = {}
    base = Manifest(**{**asdict(sharded.manifest), "shards": ()})
    for k in range(len(sharded.shards)):
        db = sharded.open(k)
        if any(r.id in wanted for r in db.records):
            kept = [r.id for r in db.records if r.id not in wanted]
            _write_shard(root / sharded.shards[k].name, list(_entries(db, kept)), base)
            touched[k] = None
        del db
    _with_shards(sharded.manifest, root, touched, sharded.manifest.next_id)
    rebalance(root)
    return removed


def rebalance(path: str | Path) -> int:
    """Move motions from the heaviest shard to the lightest while needed; return how many.

    Motions move while the heaviest and the lightest shard differ by more than the longest
    motion (each move narrows the gap).
    """
    root = Path(path)
    sharded = ShardedDb(root)
    catalog = sharded.catalog()
    n = len(sharded.shards)
    lengths = {r.id: r.n_frames for r in catalog.records}
    holder = {r.id: int(s) for r, s in zip(catalog.records, catalog.shard_of_row, strict=True)}
    if n < 2 or not lengths:
        return 0
    longest = max(lengths.values())
    totals = [0] * n
    for motion_id, s in holder.items():
        totals[s] += lengths[motion_id]
    moves: dict[int, int] = {}
    for _ in range(len(lengths)):
        heavy = max(range(n), key=lambda s: (totals[s], -s))
        light = min(range(n), key=lambda s: (totals[s], s))
        gap = totals[heavy] - totals[light]
        if gap <= longest:
            break
        # the motion closest to half the gap (any under the gap narrows it)
        choices = [m for m, s in holder.items() if s == heavy and lengths[m] < gap]
        if not choices:
            break
        pick = min(choices, key=lambda m: (abs(2 * lengths[m] - gap), m))
        holder[pick] = light
        moves[pick] = light
        totals[heavy] -= lengths[pick]
        totals[light] += lengths[pick]
    if not moves:
        return 0
    base = Manifest(**{**asdict(sharded.manifest), "shards": ()})
    dbs = {k: sharded.open(k) for k in range(n)}
    new_content: dict[int, list[_Entry]] = {}
    for k in range(n):
        ids_now = [r.id for r in dbs[k].records]
        stay = [m for m in ids_now if holder[m] == k]
        arriving = sorted(m for m, s in moves.items() if s == k and m not in ids_now)
        if len(stay) == len(ids_now) and not arriving:
            continue
        entries = list(_entries(dbs[k], stay))
        for m in arriving:
            entries += list(_entries(dbs[catalog.shard_of(m)], [m]))
        new_content[k] = sorted(entries, key=lambda e: e.record.id)
    # a rewritten shard's old generation is unlinked, never changed: the memory-mapped
    # views of the entries still read the frames that were there
    for k, entries in new_content.items():
        _write_shard(root / sharded.shards[k].name, entries, base)
    _with_shards(sharded.manifest, root, dict.fromkeys(new_content), sharded.manifest.next_id)
    return len(moves)


def build_sharded_database(
    sources: Iterable[str | Path],
    output: str | Path,
    n_shards: int,
    *,
    rig_name: str = "humanoid-10",
    fps: float | None = None,
    labels: str | Path | None = None,
    progress: Callable[[Path], None] | None = None,
    files: list[Path] | None = None,
) -> BuildReport:
    """Build a database from motion files (``db build --shards N``), then shard it.

    The motions are converted as by :func:`~puppetcap.motiondb.build.build_database` into a
    temporary database beside ``output``, which :func:`shard_database` splits.
    """
    target = Path(output)
    if target.exists() and (not target.is_dir() or any(target.iterdir())):
        raise ShardError("exists and is not empty; not overwriting", path=target)
    if n_shards < 1:
        raise ShardError(f"shard count >= 1 expected, got {n_shards}", token="shards")
    target.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".whole", dir=target.parent))
    try:
        whole = staging / "db"
        report = build_database(
            sources,
            whole,
            rig_name=rig_name,
            fps=DEFAULT_FPS if fps is None else fps,
            labels=labels,
            progress=progress,
            files=files,
        )
        if report.added:
            shard_database(whole, min(n_shards, report.added), target)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return BuildReport(target, report.added, report.skipped)


def add_files_to_shards(
    path: str | Path,
    sources: Iterable[str | Path],
    *,
    labels: str | Path | None = None,
    progress: Callable[[Path], None] | None = None,
    files: list[Path] | None = None,
) -> BuildReport:
    """Add motion files to a sharded database (``db add``), each to the lightest shard."""
    manifest = read_manifest(path)
    rig = load_rig(manifest.rig)
    files = find_motion_files(sources) if files is None else files
    user_labels = read_labels_csv(labels) if labels is not None else None
    skipped: list[Skipped] = []
    stream = _converted(
        files, rig, manifest.fps, default_cmu_index(), user_labels, skipped, progress
    )
    added = add_to_shards(path, stream)
    return BuildReport(Path(path), len(added), tuple(skipped))
