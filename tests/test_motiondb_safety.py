"""A database is never replaced by a failed or empty build, and a damaged file is named."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from puppetcap.motiondb.build import build_database
from puppetcap.motiondb.storage import (
    EmptyDatabaseError,
    MotionDb,
    MotionDbError,
    NewMotion,
    add_motions,
    write_db,
)

JOINTS = ("root", "a", "b")


def _motion(seed: int, n: int = 20) -> NewMotion:
    angles = np.random.default_rng(seed).uniform(-1, 1, (n, len(JOINTS), 3))
    return NewMotion(f"/x/{seed}.bvh", f"t{seed}", "test", "walk", 30.0, angles)


def _write(path: Path, motions: list[NewMotion], **kw: object) -> Path:
    return write_db(path, motions, rig="r", joint_names=JOINTS, euler_order="YXZ", fps=30.0, **kw)  # type: ignore[arg-type]


def _tree(path: Path) -> list[str]:
    return sorted(str(p.relative_to(path)) for p in path.rglob("*"))


def test_empty_build_changes_nothing(tmp_path: Path) -> None:
    db = _write(tmp_path / "db", [_motion(1), _motion(2)])
    before = _tree(tmp_path)
    with pytest.raises(EmptyDatabaseError):
        _write(db, [], require_motions=True)
    with pytest.raises(EmptyDatabaseError):
        _write(tmp_path / "new", [], require_motions=True)
    with pytest.raises(EmptyDatabaseError):
        add_motions(db, [], require_motions=True)
    assert _tree(tmp_path) == before
    assert len(MotionDb(db).records) == 2


def test_build_from_unreadable_files_keeps_the_database(tmp_path: Path) -> None:
    db = _write(tmp_path / "db", [_motion(1)])
    bad = tmp_path / "bad.bvh"
    bad.write_bytes(b"HIERARCHY\n")
    with pytest.raises(EmptyDatabaseError, match=r"database there is unchanged; .*bad\.bvh"):
        build_database([bad], db)
    assert len(MotionDb(db).records) == 1
    with pytest.raises(EmptyDatabaseError, match="no database was written"):
        build_database([bad], tmp_path / "other")
    assert not (tmp_path / "other").exists()


def test_damaged_files_are_named(tmp_path: Path) -> None:
    db = _write(tmp_path / "db", [_motion(1), _motion(2)])
    gen = db / os.readlink(db / "current")
    frames = gen / "frames.f32"
    data = bytearray(frames.read_bytes())
    data[100] ^= 1
    frames.write_bytes(bytes(data))
    with pytest.raises(MotionDbError, match=r"frames\.f32: damaged database: the file does not"):
        MotionDb(db)
    data[100] ^= 1
    frames.write_bytes(bytes(data))
    MotionDb(db)
    meta = gen / "meta.sqlite"
    raw = bytearray(meta.read_bytes())
    raw[-10] ^= 0xFF
    meta.write_bytes(bytes(raw))
    with pytest.raises(MotionDbError, match=r"meta\.sqlite: damaged database"):
        MotionDb(db)


def test_a_stale_generation_left_by_a_kill_is_removed_by_the_next_write(tmp_path: Path) -> None:
    db = _write(tmp_path / "db", [_motion(1)])
    (db / "gen-000002").mkdir()
    (db / "gen-000002" / "frames.f32").write_bytes(b"half")
    add_motions(db, [_motion(3)])
    assert len(MotionDb(db).records) == 2
    assert sorted(p.name for p in db.iterdir()) == ["current", "gen-000002"]
    assert os.readlink(db / "current") == "gen-000002"
