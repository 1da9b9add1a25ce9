"""On-disk motion database: SQLite metadata plus one memory-mapped float32 frames array.

Layout of a database directory ``DB``::

    DB/current -> gen-000003        symbolic link to the live generation
    DB/gen-000003/meta.sqlite       metadata (tables info, motions, joint_ranges)
    DB/gen-000003/frames.f32        float32 array, shape (total_frames, n_joints, 3)
    DB/gen-000003/checksums.json    CRC-32 and size of the two files above

Conventions this module relies on:

- ``frames.f32`` holds the rig's joint angles in radians, Euler order ``info.euler_order``
  (the rig's ``parent_from_child`` per segment), wrapped to ``[-pi, pi]``, C order. Motion
  ``id`` occupies rows ``offset : offset + n_frames``, at ``info.fps`` frames per second.
- ``joint_ranges`` stores, per motion, joint and Euler axis, the 5th and 95th percentile of
  the angle's deviation from its circular mean (radians). The affected-joints index
  (:mod:`puppetcap.motiondb.index`) is computed from these at query time, so its rule and
  threshold can change without re-reading motion files.
- Writing never touches the live generation: a new generation is written beside it and
  ``current`` is switched by an atomic rename of a new link, then old generations are
  removed. An interrupted build, add or remove (SIGINT or SIGTERM) leaves the previous
  database intact and removes its own partial generation; one a kill left behind is
  removed by the next write. A database that does not exist yet is built in a temporary
  directory beside ``DB`` and renamed into place. A build or add that stores no motion
  (every source failed) changes nothing: a database is never replaced by an empty one.
- ``checksums.json`` is checked when a database is opened: a damaged file is named in the
  error instead of being searched. Databases written before it existed open unchecked.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import sqlite3
import tempfile
import zlib
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import numpy as np
from numpy.typing import NDArray

from puppetcap.io_utils import hold_signals, install_termination_handler, release_signals
from puppetcap.motiondb.errors import EmptyDatabaseError, MotionDbError


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask


FORMAT_VERSION = 1
FRAMES_FILE = "frames.f32"
META_FILE = "meta.sqlite"
CHECKSUMS_FILE = "checksums.json"
CURRENT_LINK = "current"
#: Bytes read at a time when checksumming.
_CHUNK = 16 * 1024 * 1024

#: Percentiles stored per joint and axis for the affected-joints index.
RANGE_PERCENTILES = (5.0, 95.0)

_SCHEMA = """
CREATE TABLE info (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE motions (
    id INTEGER PRIMARY KEY,
    source TEXT NOT NULL,
    trial TEXT NOT NULL,
    description TEXT NOT NULL,
    class TEXT NOT NULL,
    frame_offset INTEGER NOT NULL,
    n_frames INTEGER NOT NULL,
    source_fps REAL NOT NULL
);
CREATE TABLE joint_ranges (
    motion_id INTEGER NOT NULL,
    joint INTEGER NOT NULL,
    axis INTEGER NOT NULL,
    low REAL NOT NULL,
    high REAL NOT NULL,
    PRIMARY KEY (motion_id, joint, axis)
);
"""


@dataclass(frozen=True)
class MotionRecord:
    """Metadata of one stored motion.

    Attributes
    ----------
    id : int
        Stable identifier (kept by ``db add`` / ``db remove``).
    source : str
        The file it was read from (absolute path).
    trial : str
        Trial id (CMU ``10_01``, the Bandai file stem, ...).
    description : str
    label : str
        Coarse class (``walk``, ``kick``, ...; see :mod:`puppetcap.motiondb.classes`).
    frame_offset : int
        First row in the frames array.
    n_frames : int
        Number of frames at the database rate.
    source_fps : float
        Frame rate of the source file.
    """

    id: int
    source: str
    trial: str
    description: str
    label: str
    frame_offset: int
    n_frames: int
    source_fps: float


@dataclass(frozen=True)
class NewMotion:
    """A motion to store: metadata and its joint angles.

    Attributes
    ----------
    source, trial, description, label : str
    source_fps : float
    angles : ndarray, shape (n_frames, n_joints, 3), radians
    """

    source: str
    trial: str
    description: str
    label: str
    source_fps: float
    angles: np.ndarray

    def record(self, motion_id: int, frame_offset: int, n_frames: int) -> MotionRecord:
        """Return this motion's record, stored as ``motion_id`` at ``frame_offset``."""
        return MotionRecord(
            motion_id,
            self.source,
            self.trial,
            self.description,
            self.label,
            frame_offset,
            n_frames,
            float(self.source_fps),
        )


def wrap_angles(angles: np.ndarray) -> np.ndarray:
    """Angles wrapped to ``[-pi, pi)``, same shape."""
    return np.asarray((angles + np.pi) % (2.0 * np.pi) - np.pi)


def joint_ranges(angles: np.ndarray) -> NDArray[np.float64]:
    """Percentiles of each angle's deviation from its circular mean.

    Parameters
    ----------
    angles : ndarray, shape (n_frames, n_joints, 3), radians

    Returns
    -------
    ndarray, shape (n_joints, 3, 2), radians
        ``[..., 0]`` the low and ``[..., 1]`` the high percentile of :data:`RANGE_PERCENTILES`.
    """
    a = np.asarray(angles, dtype=np.float64)
    mean = np.arctan2(np.sin(a).mean(axis=0), np.cos(a).mean(axis=0))
    deviation = wrap_angles(a - mean[None])
    low, high = np.percentile(deviation, RANGE_PERCENTILES, axis=0)
    return np.stack([low, high], axis=-1)


class MotionDb:
    """A loaded (memory-mapped) motion database; see the module docstring for the layout.

    Attributes
    ----------
    path : Path
        The database directory.
    rig : str
        Rig name the angles belong to.
    joint_names : tuple of str
        Rig segments, one per joint column of the frames array.
    euler_order : str
    fps : float
        Frames per second of every stored motion.
    records : list of MotionRecord
        In ``id`` order.
    frames : ndarray, shape (total_frames, n_joints, 3), float32, radians
        Memory-mapped, read-only.
    ranges : ndarray, shape (n_motions, n_joints, 3, 2), radians
        Per-joint percentile ranges (see :func:`joint_ranges`), rows in ``records`` order.
    info : dict of str to str
        Everything in the ``info`` table.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        gen = _live_generation(self.path)
        meta = gen / META_FILE
        verify_checksums(gen)
        try:
            with contextlib.closing(sqlite3.connect(f"file:{meta}?mode=ro", uri=True)) as con:
                self.info = dict(con.execute("SELECT key, value FROM info").fetchall())
                rows = con.execute(
                    "SELECT id, source, trial, description, class, frame_offset, n_frames, "
                    "source_fps FROM motions ORDER BY id"
                ).fetchall()
                range_rows = con.execute(
                    "SELECT motion_id, joint, axis, low, high FROM joint_ranges"
                ).fetchall()
        except sqlite3.Error as exc:
            raise MotionDbError(f"not a readable motion database ({exc})", path=meta) from None
        try:
            self._read_info(meta, rows)
        except (KeyError, ValueError, TypeError) as exc:
            raise MotionDbError(
                f"damaged database metadata ({type(exc).__name__}: {exc})", path=meta
            ) from None
        n_joints = len(self.joint_names)
        total = int(self.info["total_frames"])
        for r in self.records:
            if r.frame_offset < 0 or r.n_frames < 1 or r.frame_offset + r.n_frames > total:
                raise MotionDbError(
                    f"damaged database metadata: motion {r.id} rows "
                    f"{r.frame_offset}:{r.frame_offset + r.n_frames} outside {total} frames",
                    path=meta,
                )
        frames_path = gen / FRAMES_FILE
        expected_bytes = total * n_joints * 3 * 4
        if not frames_path.is_file() or frames_path.stat().st_size != expected_bytes:
            raise MotionDbError(
                f"frames array of {expected_bytes} bytes expected (total_frames={total})",
                path=frames_path,
            )
        if total:
            self.frames = np.memmap(frames_path, dtype=np.float32, mode="r").reshape(
                total, n_joints, 3
            )
        else:
            self.frames = np.zeros((0, n_joints, 3), dtype=np.float32)
        row_of = {r.id: k for k, r in enumerate(self.records)}
        self.ranges = np.zeros((len(self.records), n_joints, 3, 2))
        for motion_id, joint, axis, low, high in range_rows:
            if motion_id not in row_of or not (0 <= joint < n_joints and 0 <= axis < 3):
                raise MotionDbError(
                    f"damaged database metadata: joint range of motion {motion_id}, joint "
                    f"{joint}, axis {axis}",
                    path=meta,
                )
            self.ranges[row_of[motion_id], joint, axis] = (low, high)
        self._row_of = row_of

    def _read_info(self, meta: Path, rows: list[tuple[object, ...]]) -> None:
        """Check and unpack the ``info`` table (raises KeyError/ValueError if damaged)."""
        if int(self.info.get("format_version", "-1")) != FORMAT_VERSION:
            raise MotionDbError(
                f"format_version {FORMAT_VERSION} expected, "
                f"found {self.info.get('format_version')}",
                path=meta,
                token="format_version",
            )
        self.rig = self.info["rig"]
        self.joint_names = tuple(str(n) for n in json.loads(self.info["joint_names"]))
        self.euler_order = self.info["euler_order"]
        self.fps = float(self.info["fps"])
        if not (self.joint_names and 0 < self.fps <= 1e4 and int(self.info["total_frames"]) >= 0):
            raise ValueError("joint_names, fps or total_frames out of range")
        self.records = [MotionRecord(*row) for row in rows]  # type: ignore[arg-type]

    @property
    def n_joints(self) -> int:
        """Number of rig joints per frame."""
        return len(self.joint_names)

    @property
    def total_frames(self) -> int:
        """Frames over all motions."""
        return int(sum(r.n_frames for r in self.records))

    def record(self, motion_id: int) -> MotionRecord:
        """Return the record with id ``motion_id``."""
        try:
            return self.records[self._row_of[motion_id]]
        except KeyError:
            raise MotionDbError(f"no motion with id {motion_id}", path=self.path) from None

    def angles(self, motion_id: int) -> np.ndarray:
        """Joint angles of one motion, shape (n_frames, n_joints, 3), float32 radians (a view)."""
        r = self.record(motion_id)
        return self.frames[r.frame_offset : r.frame_offset + r.n_frames]

    def summary(self) -> dict[str, object]:
        """Return the counts per class, sizes and settings, for ``db info``."""
        classes: dict[str, int] = {}
        for r in self.records:
            classes[r.label] = classes.get(r.label, 0) + 1
        return {
            "path": str(self.path),
            "rig": self.rig,
            "joints": list(self.joint_names),
            "fps": self.fps,
            "motions": len(self.records),
            "frames": self.total_frames,
            "seconds": self.total_frames / self.fps,
            "bytes": int(self.frames.nbytes),
            "classes": dict(sorted(classes.items())),
            "skipped_at_build": int(self.info.get("skipped", "0")),
        }


def _file_checksum(path: Path) -> tuple[str, int]:
    """Return the CRC-32 (8 hex digits) and size of a file, read in chunks."""
    crc = 0
    size = 0
    with open(path, "rb") as handle:
        while chunk := handle.read(_CHUNK):
            crc = zlib.crc32(chunk, crc)
            size += len(chunk)
    return f"{crc:08x}", size


def _seal(gen: Path) -> None:
    """Write the generation's ``checksums.json`` (its last file, before it goes live)."""
    sums = {}
    for name in (FRAMES_FILE, META_FILE):
        crc, size = _file_checksum(gen / name)
        sums[name] = {"crc32": crc, "bytes": size}
    with open(gen / CHECKSUMS_FILE, "w", encoding="utf-8") as handle:
        json.dump({"format": 1, "files": sums}, handle)
        handle.flush()
        os.fsync(handle.fileno())


def verify_checksums(gen: Path) -> None:
    """Check a generation's files against its ``checksums.json`` (if it has one).

    Raises
    ------
    MotionDbError
        Naming the damaged file.
    """
    listing = gen / CHECKSUMS_FILE
    if not listing.exists():
        return
    try:
        files = json.loads(listing.read_text(encoding="utf-8"))["files"]
        expected = {name: (str(files[name]["crc32"]), int(files[name]["bytes"])) for name in files}
    except (OSError, ValueError, KeyError, TypeError):
        raise MotionDbError("damaged database: unreadable checksums", path=listing) from None
    for name in (FRAMES_FILE, META_FILE):
        target = gen / name
        if name not in expected:
            raise MotionDbError(f"damaged database: no checksum for {name}", path=listing)
        if not target.is_file():
            raise MotionDbError("damaged database: the file is missing", path=target)
        crc, size = _file_checksum(target)
        if (crc, size) != expected[name]:
            raise MotionDbError(
                f"damaged database: the file does not match its checksum (CRC-32 {crc}, "
                f"{size} bytes; written as {expected[name][0]}, {expected[name][1]} bytes); "
                "rebuild it with `puppetcap db build`",
                path=target,
            )


def _live_generation(path: Path) -> Path:
    link = path / CURRENT_LINK
    if not path.is_dir():
        if path.exists():
            raise MotionDbError(
                "is a file; expected a motion database (a folder made by `db build`)", path=path
            )
        raise MotionDbError("no motion database here (a folder made by `db build`)", path=path)
    if not link.is_symlink() and not link.exists():
        raise MotionDbError(f"not a motion database (no {CURRENT_LINK!r} link)", path=path)
    gen = link.resolve()
    if not gen.is_dir() or gen.parent != path.resolve():
        raise MotionDbError(
            f"damaged database: {CURRENT_LINK!r} does not point to a generation in it", path=path
        )
    return gen


def _remove_stale(root: Path, live: str | None) -> None:
    """Remove generations and link temporaries an earlier write left (it was killed)."""
    for old in root.glob("gen-*"):
        if old.name != live and old.is_dir() and not old.is_symlink():
            shutil.rmtree(old, ignore_errors=True)
    for link in root.glob(f".{CURRENT_LINK}.*.tmp"):
        link.unlink(missing_ok=True)


def _generation_number(path: Path) -> int:
    try:
        return int(_live_generation(path).name.split("-")[1])
    except (IndexError, ValueError):
        raise MotionDbError("damaged database: bad generation name", path=path) from None


@contextlib.contextmanager
def _new_generation(path: Path) -> Iterator[Path]:
    """Directory for a new generation of ``path``; made live when the block succeeds."""
    install_termination_handler()
    fresh = not (path / CURRENT_LINK).is_symlink()
    if fresh:
        if path.exists() and not path.is_dir():
            raise MotionDbError("exists and is a file; not overwriting it", path=path)
        if path.exists() and any(path.iterdir()):
            raise MotionDbError("exists and is not a motion database; not overwriting", path=path)
        number = 1
    else:
        live = _live_generation(path).name
        number = _generation_number(path) + 1
        _remove_stale(path, live)
    created: Path | None = None
    # signals wait while a temporary folder is made (so none is left unowned) and while
    # the new generation goes live
    held = hold_signals()
    try:
        try:
            if fresh:
                path.parent.mkdir(parents=True, exist_ok=True)
                root = Path(
                    tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
                )
                created = root
                os.chmod(root, 0o777 & ~_umask())
            else:
                root = path
            gen = root / f"gen-{number:06d}"
            gen.mkdir()
            if not fresh:
                created = gen
        except OSError as exc:
            raise MotionDbError(f"cannot write: {exc.strerror or exc}", path=path) from None
        release_signals(held)
        held = False
        yield gen
        _seal(gen)
        held = hold_signals()
        link_tmp = root / f".{CURRENT_LINK}.{number}.tmp"
        link_tmp.unlink(missing_ok=True)
        os.symlink(gen.name, link_tmp)
        os.replace(link_tmp, root / CURRENT_LINK)
        if fresh:
            if path.exists():
                path.rmdir()
            os.replace(root, path)
        else:
            for old in path.glob("gen-*"):
                if old.name != gen.name:
                    shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        if created is not None:
            shutil.rmtree(created, ignore_errors=True)
        raise
    finally:
        release_signals(held)


def _write_meta(
    gen: Path,
    info: dict[str, str],
    records: Sequence[MotionRecord],
    ranges: Sequence[np.ndarray],
) -> None:
    con = sqlite3.connect(gen / META_FILE)
    try:
        con.executescript(_SCHEMA)
        con.executemany("INSERT INTO info VALUES (?, ?)", sorted(info.items()))
        con.executemany(
            "INSERT INTO motions VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            [
                (
                    r.id,
                    r.source,
                    r.trial,
                    r.description,
                    r.label,
                    r.frame_offset,
                    r.n_frames,
                    r.source_fps,
                )
                for r in records
            ],
        )
        rows = []
        for r, rng in zip(records, ranges, strict=True):
            for joint in range(rng.shape[0]):
                for axis in range(3):
                    rows.append(
                        (r.id, joint, axis, float(rng[joint, axis, 0]), float(rng[joint, axis, 1]))
                    )
        con.executemany("INSERT INTO joint_ranges VALUES (?, ?, ?, ?, ?)", rows)
        con.commit()
    finally:
        con.close()


def _append(
    handle: IO[bytes],
    motions: Iterable[NewMotion],
    n_joints: int,
    first_id: int,
    first_offset: int,
) -> tuple[list[MotionRecord], list[np.ndarray]]:
    records: list[MotionRecord] = []
    ranges: list[np.ndarray] = []
    offset = first_offset
    next_id = first_id
    for m in motions:
        angles = np.asarray(m.angles, dtype=np.float64)
        if angles.ndim != 3 or angles.shape[1:] != (n_joints, 3) or angles.shape[0] == 0:
            raise MotionDbError(
                f"angles of shape (n_frames > 0, {n_joints}, 3) expected, got {angles.shape}",
                path=m.source,
            )
        wrapped = wrap_angles(angles)
        handle.write(np.ascontiguousarray(wrapped, dtype=np.float32).tobytes())
        records.append(m.record(next_id, offset, int(angles.shape[0])))
        ranges.append(joint_ranges(wrapped))
        offset += int(angles.shape[0])
        next_id += 1
    return records, ranges


def write_db(
    path: str | Path,
    motions: Iterable[NewMotion],
    *,
    rig: str,
    joint_names: Sequence[str],
    euler_order: str,
    fps: float,
    extra_info: dict[str, str] | None = None,
    late_info: Callable[[], dict[str, str]] | None = None,
    require_motions: bool = False,
) -> Path:
    """Write a new database (replacing any database at ``path`` only once complete).

    Parameters
    ----------
    path : str or Path
        Database directory.
    motions : iterable of NewMotion
        Consumed once, lazily (so a caller can load files one at a time).
    rig : str
    joint_names : sequence of str
    euler_order : str
    fps : float
    extra_info : dict, optional
        Extra ``info`` entries.
    late_info : callable, optional
        Called once ``motions`` is consumed; its entries are added too (e.g. ``skipped``).
    require_motions : bool
        Refuse (:class:`EmptyDatabaseError`, nothing written or replaced) when ``motions``
        yields none.

    Returns
    -------
    Path
    """
    target = Path(path)
    with _new_generation(target) as gen:
        with open(gen / FRAMES_FILE, "wb") as handle:
            records, ranges = _append(handle, motions, len(joint_names), 1, 0)
            handle.flush()
            os.fsync(handle.fileno())
        if require_motions and not records:
            raise EmptyDatabaseError("no motion to store; nothing was written", path=target)
        info = {
            "format_version": str(FORMAT_VERSION),
            "rig": rig,
            "joint_names": json.dumps(list(joint_names)),
            "euler_order": euler_order,
            "fps": repr(float(fps)),
            "total_frames": str(sum(r.n_frames for r in records)),
            "next_id": str(len(records) + 1),
        }
        info.update(extra_info or {})
        if late_info is not None:
            info.update(late_info())
        _write_meta(gen, info, records, ranges)
    return target


def add_motions(
    path: str | Path, motions: Iterable[NewMotion], require_motions: bool = False
) -> list[MotionRecord]:
    """Append motions to a database without re-reading the stored ones.

    ``require_motions``: refuse (:class:`EmptyDatabaseError`, the database unchanged) when
    ``motions`` yields none.

    Returns
    -------
    list of MotionRecord
        The records added (their ids are new and never reused).
    """
    db = MotionDb(path)
    target = Path(path)
    live = _live_generation(target)
    with _new_generation(target) as gen:
        shutil.copyfile(live / FRAMES_FILE, gen / FRAMES_FILE)
        with open(gen / FRAMES_FILE, "ab") as handle:
            added, added_ranges = _append(
                handle,
                motions,
                db.n_joints,
                int(db.info.get("next_id", len(db.records) + 1)),
                int(db.info["total_frames"]),
            )
            handle.flush()
            os.fsync(handle.fileno())
        if require_motions and not added:
            raise EmptyDatabaseError("no motion to add; the database is unchanged", path=target)
        info = dict(db.info)
        info["total_frames"] = str(int(db.info["total_frames"]) + sum(r.n_frames for r in added))
        info["next_id"] = str(added[-1].id + 1 if added else int(info.get("next_id", 1)))
        old_ranges = [db.ranges[k] for k in range(len(db.records))]
        _write_meta(gen, info, db.records + added, old_ranges + added_ranges)
    del db
    return added


def remove_motions(path: str | Path, motion_ids: Iterable[int]) -> list[MotionRecord]:
    """Remove motions by id; the frames array is compacted.

    Returns
    -------
    list of MotionRecord
        The removed records.

    Raises
    ------
    MotionDbError
        If an id is not in the database (nothing is changed then).
    """
    db = MotionDb(path)
    wanted = set(motion_ids)
    missing = wanted - {r.id for r in db.records}
    if missing:
        raise MotionDbError(
            f"no motion with id {', '.join(str(i) for i in sorted(missing))}", path=path
        )
    removed = [r for r in db.records if r.id in wanted]
    kept_rows = [k for k, r in enumerate(db.records) if r.id not in wanted]
    target = Path(path)
    with _new_generation(target) as gen:
        records: list[MotionRecord] = []
        offset = 0
        with open(gen / FRAMES_FILE, "wb") as handle:
            for k in kept_rows:
                r = db.records[k]
                handle.write(np.ascontiguousarray(db.angles(r.id)).tobytes())
                records.append(
                    MotionRecord(
                        r.id,
                        r.source,
                        r.trial,
                        r.description,
                        r.label,
                        offset,
                        r.n_frames,
                        r.source_fps,
                    )
                )
                offset += r.n_frames
            handle.flush()
            os.fsync(handle.fileno())
        info = dict(db.info)
        info["total_frames"] = str(offset)
        _write_meta(gen, info, records, [db.ranges[k] for k in kept_rows])
    del db
    return removed
