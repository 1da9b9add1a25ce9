"""Atomic writes: the final name appears only with complete content."""

from __future__ import annotations

import os
import stat
import subprocess
import sys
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


def test_sigterm_removes_the_temporary_file_and_keeps_the_earlier_output(tmp_path: Path) -> None:
    import signal
    import subprocess
    import sys
    import time

    target = tmp_path / "out.txt"
    target.write_text("earlier")
    script = (
        "import sys, time\n"
        "from puppetcap.io_utils import Terminated, atomic_write\n"
        "try:\n"
        f"    with atomic_write({str(target)!r}) as handle:\n"
        "        handle.write('half')\n"
        "        print('ready', flush=True)\n"
        "        time.sleep(30)\n"
        "except Terminated:\n"
        "    sys.exit(143)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == "ready"
    time.sleep(0.1)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=20) == 143
    assert target.read_text() == "earlier"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]


def test_errors_name_the_final_path(tmp_path: Path) -> None:
    from puppetcap.io_utils import OutputError

    with pytest.raises(OutputError, match=r"^/proc/nope\.txt: cannot write"):
        atomic_write_text("/proc/nope.txt", "x")
    (tmp_path / "folder.txt").mkdir()
    with pytest.raises(OutputError, match="is a folder"):
        atomic_write_text(tmp_path / "folder.txt", "x")
    refused = pytest.raises(OutputError, match=r"out\.txt: expected a PNG ending in \.png")
    with refused, atomic_path(tmp_path / "out.txt", (".png",), what="a PNG"):
        pass
    empty = pytest.raises(OutputError, match=r"out\.png: nothing was written")
    with empty, atomic_path(tmp_path / "out.png"):
        pass
    assert sorted(p.name for p in tmp_path.iterdir()) == ["folder.txt"]


def test_atomic_dir_replaces_the_whole_folder_or_refuses(tmp_path: Path) -> None:
    from puppetcap.io_utils import OutputError, atomic_dir

    frames = tmp_path / "frames"
    frames.mkdir()
    for k in range(5):
        (frames / f"frame_{k:05d}.png").write_bytes(b"old")
    with atomic_dir(frames, ("frame_*.png",)) as tmp:
        (tmp / "frame_00000.png").write_bytes(b"new")
    assert sorted(p.name for p in frames.iterdir()) == ["frame_00000.png"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["frames"]
    (frames / "notes.txt").write_text("mine")
    with pytest.raises(OutputError, match="not replacing it"), atomic_dir(frames, ("frame_*.png",)):
        pass
    with pytest.raises(RuntimeError), atomic_dir(tmp_path / "new", ("frame_*.png",)) as tmp:
        (tmp / "frame_00000.png").write_bytes(b"half")
        raise RuntimeError("interrupted")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["frames"]
    assert (frames / "notes.txt").read_text() == "mine"


def test_a_signal_inside_a_finaliser_ends_the_run_with_143_and_no_traceback(
    tmp_path: Path,
) -> None:
    # SIGTERM striking while Python runs a finaliser (a writer's __del__, a generator
    # being closed) cannot be raised there: Python prints "Exception ignored" and goes on.
    # The command line must still end as terminated, with one line and no traceback.
    script = tmp_path / "late.py"
    script.write_text(
        "import os, signal, sys\n"
        "from puppetcap import cli\n"
        "class Writer:\n"
        "    def __del__(self):\n"
        "        os.kill(os.getpid(), signal.SIGTERM)\n"
        "def handler(args):\n"
        "    Writer()\n"
        "    return 0\n"
        "class Args:\n"
        "    handler = staticmethod(handler)\n"
        "class Parser:\n"
        "    def parse_args(self, argv):\n"
        "        return Args()\n"
        "cli.build_parser = Parser\n"
        "sys.exit(cli.main([]))\n"
    )
    done = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 143
    assert done.stderr.strip().splitlines() == ["puppetcap: terminated"]
