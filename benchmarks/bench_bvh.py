"""BVH parse throughput: puppetcap against the BVH readers from PyPI, in the same run.

For the largest shared BVH files every reader parses each file once untimed (warm-up:
page cache, imports, lazy set-up) and then ``REPEATS`` times, the readers taking turns
(round-robin, so that load from other processes hits all alike); the best time counts.
Every reader gets the same files and the same number of runs. Figures are MB/s
(10^6 bytes of file) and frames/s from wall time, and MB/s from the process's CPU
time, which leaves out time lost to other processes on a busy machine.

Readers, each doing the full parse of the file into numbers (hierarchy and every
channel value as float64):

- ``puppetcap read_bvh``: the compiled MOTION reader after its one-off start-up, which
  is timed separately (in this process, and in fresh processes: cache load, and compile
  with an empty cache);
- ``puppetcap read_bvh numpy``: the :func:`numpy.loadtxt` path a short single command
  takes before the compiled reader pays for its start-up;
- ``puppetcap load_bvh``: ``read_bvh`` plus conversion to a Motion (quaternions);
- ``pybvh read_bvh_file`` with ``world_up="+y"`` (no up-axis guess, though that costs
  it nothing measurable; values in radians), and ``bvhio readAsBvh`` (values into
  per-joint keyframe lists). pybvh assumes three channels on non-root joints and so cannot read
  the Bandai files; a failing reader is shown and left out of that file's ratio.

The ratio is ``read_bvh``'s throughput over the fastest other library's on the same
file; the target is 5. The ratio of CPU times is printed beside it. As a check that
the work is the same, pybvh's root positions must equal ``read_bvh``'s values bit for
bit.

Run: ``python benchmarks/run.py bvh`` or ``make bench``.
"""

from __future__ import annotations

import importlib.metadata
import os
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from puppetcap.formats.bvh import load_bvh, read_bvh, use_compiled_reader
from puppetcap.paths import resolve_data_dir

TARGET_RATIO = 5.0
N_FILES = 4
REPEATS = 10
OURS = "puppetcap read_bvh"


def _version(package: str) -> str:
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return "?"


def _read_pybvh(path: Path) -> Any:
    import pybvh

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return pybvh.read_bvh_file(path, world_up="+y")


def _readers() -> dict[str, Callable[[Path], Any]]:
    readers: dict[str, Callable[[Path], Any]] = {
        OURS: lambda p: read_bvh(p, reader="compiled"),
        "puppetcap read_bvh numpy": lambda p: read_bvh(p, reader="numpy"),
        "puppetcap load_bvh": load_bvh,
    }
    try:
        import pybvh  # noqa: F401

        readers[f"pybvh {_version('pybvh')} read_bvh_file"] = _read_pybvh
    except ImportError:
        pass
    try:
        import bvhio

        readers[f"bvhio {_version('bvhio')} readAsBvh"] = lambda p: bvhio.readAsBvh(str(p))
    except ImportError:
        pass
    return readers


def _best_times(
    readers: dict[str, Callable[[Path], Any]], path: Path
) -> dict[str, tuple[float, float]]:
    """Best (wall, CPU) seconds per reader: ``REPEATS`` round-robin runs after a warm-up.

    The CPU time of the process (all readers are single-threaded) leaves out the time
    other processes hold the core, so it is the steadier figure on a busy machine. A
    reader that raises (on the warm-up) is reported and left out.
    """
    working: dict[str, Callable[[Path], Any]] = {}
    for name, read in readers.items():
        try:
            read(path)
        except Exception as exc:  # another library failing on a file is a result
            print(f"{path.name:<40} {name:<28} {'fails: ' + type(exc).__name__:>20}")
            continue
        working[name] = read
    wall = dict.fromkeys(working, float("inf"))
    cpu = dict.fromkeys(working, float("inf"))
    for _ in range(REPEATS):
        for name, read in working.items():
            start_cpu = time.process_time()
            start = time.perf_counter()
            read(path)
            wall[name] = min(wall[name], time.perf_counter() - start)
            cpu[name] = min(cpu[name], time.process_time() - start_cpu)
    return {name: (wall[name], cpu[name]) for name in working}


def _same_values(path: Path) -> str:
    """Whether pybvh's root positions equal read_bvh's position columns exactly."""
    try:
        theirs = _read_pybvh(path)
    except Exception:
        return "pybvh cannot read it"
    ours = read_bvh(path)
    columns = [k for k, c in enumerate(ours.joints[0].channels) if c.endswith("position")]
    same = np.array_equal(np.asarray(theirs.root_pos), ours.values[:, columns])
    return "pybvh root positions == read_bvh values" if same else "VALUES DIFFER from pybvh"


def _fresh_process_seconds(code: str, env: dict[str, str]) -> float:
    """Wall time of ``python -c code`` in a new process (interpreter start included)."""
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True, env=env)
    return time.perf_counter() - start


def _start_up_figures(largest: Path) -> None:
    start = time.perf_counter()
    use_compiled_reader()
    print(
        f"start-up of the compiled reader in this process (numba import + cache load or "
        f"compile): {time.perf_counter() - start:.2f} s, once per process, not in the figures"
    )
    env = dict(os.environ)
    read = f"from puppetcap.formats.bvh import read_bvh; read_bvh({str(largest)!r}, reader="
    base = _fresh_process_seconds("import puppetcap.formats.bvh", env)
    numpy_run = _fresh_process_seconds(read + "'numpy')", env)
    cached = _fresh_process_seconds(read + "'compiled')", env)
    with tempfile.TemporaryDirectory() as cache_dir:
        env_empty_cache = dict(env, NUMBA_CACHE_DIR=cache_dir)
        compiling = _fresh_process_seconds(read + "'compiled')", env_empty_cache)
    print(
        f"fresh process reading {largest.name}, beyond the {base:.2f} s of starting Python "
        f"and importing the module: numpy path {numpy_run - base:.2f} s, compiled reader "
        f"{cached - base:.2f} s (numba cache load), {compiling - base:.2f} s with an empty "
        f"cache (compile)"
    )


def main() -> None:
    data = resolve_data_dir()
    files = sorted(data.rglob("*.bvh"), key=lambda p: p.stat().st_size)[-N_FILES:]
    if not files:
        raise SystemExit(f"no BVH files under {data}")
    readers = _readers()
    _start_up_figures(files[-1])
    print(
        f"\nbest of {REPEATS} round-robin runs per reader after 1 warm-up each; MB = 10^6 bytes\n"
    )
    header = f"{'file':<40} {'reader':<28} {'MB/s':>8} {'frames/s':>11} {'CPU MB/s':>9}"
    print(header)
    print("-" * len(header))
    ratios: list[float] = []
    cpu_ratios: list[float] = []
    for path in files:
        size_mb = path.stat().st_size / 1e6
        n_frames = read_bvh(path).n_frames
        speeds: dict[str, float] = {}
        cpu_speeds: dict[str, float] = {}
        for name, (seconds, cpu_seconds) in _best_times(readers, path).items():
            speeds[name] = size_mb / seconds
            cpu_speeds[name] = size_mb / max(cpu_seconds, 1e-9)
            print(
                f"{path.name:<40} {name:<28} {speeds[name]:8.1f} {n_frames / seconds:11.0f} "
                f"{cpu_speeds[name]:9.1f}"
            )
        others = [k for k in speeds if not k.startswith("puppetcap")]
        if others and OURS in speeds:
            fastest = max(others, key=lambda k: speeds[k])
            ratio = speeds[OURS] / speeds[fastest]
            cpu_ratio = cpu_speeds[OURS] / max(cpu_speeds[k] for k in others)
            ratios.append(ratio)
            cpu_ratios.append(cpu_ratio)
            print(
                f"{'':<40} ratio read_bvh / {fastest}: {ratio:.1f}x (CPU time: "
                f"{cpu_ratio:.1f}x)\n"
                f"{'':<40} {size_mb:.2f} MB, {n_frames} frames; {_same_values(path)}"
            )
        print()
    if ratios:
        worst = min(ratios)
        verdict = "meets" if worst >= TARGET_RATIO else "misses"
        print(
            f"ratio to the fastest other reader: min {worst:.1f}x, max {max(ratios):.1f}x "
            f"({verdict} the {TARGET_RATIO:.0f}x target); by CPU time "
            f"min {min(cpu_ratios):.1f}x, max {max(cpu_ratios):.1f}x"
        )


if __name__ == "__main__":
    main()
