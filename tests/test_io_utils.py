"""Atomic writes: the final name appears only with complete content."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from puppetcap.io_utils import atomic_path, atomic_write, atomic_write_text


def test_atomic_write_replaces_only_on_success(tmp_path: Path) -> None:
    target = tmp_path / "sub" / "out.txt"
    atomic_write_text(target, "first")
    with pytest.raises(RuntimeError), atomic_write(target) as handle:
        handle.write("second, half written")
        raise RuntimeError("interrupted")
    assert target.read_text() == "first"
    assert sorted(p.name for p in target.parent.iterdir()) == ["out.txt"]


def test_atomic_files_get_the_usual_permissions(tmp_path: Path) -> None:
    umask = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "a.txt", "x")
        with atomic_path(tmp_path / "b.png") as tmp:
            assert tmp.suffix == ".png"
            tmp.write_bytes(b"png")
    finally:
        os.umask(umask)
    for name in ("a.txt", "b.png"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == 0o644
