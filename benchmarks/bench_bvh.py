"""BVH parse throughput: puppetcap against the BVH readers from PyPI, in the same run.

For the largest shared BVH files, each reader parses the file a few times (best time
kept, the readers taking turns) and the figures are MB/s and frames/s. Readers:
``puppetcap.formats.bvh.read_bvh`` (hierarchy + all channel values, compiled reader after
its one-off start-up, which is printed), the same with ``reader="numpy"`` (what a single
short command uses), ``load_bvh`` (compiled read plus conversion to a Motion with
quaternions), ``bvhio.readAsBvh`` and ``pybvh.read_bvh_file`` (values, radians, world-up
guess). A reader that cannot read
a file (pybvh assumes three channels on non-root joints, so not the Bandai files) is
shown as failing there and left out of that file's ratio. The ratio is puppetcap's
``read_bvh`` throughput over the fastest other reader's on the same file; the target is 5.

Run: ``python benchmarks/bench_bvh.py`` or ``make bench``.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

from puppetcap.formats.bvh import load_bvh, read_bvh, use_compiled_reader
from puppetcap.paths import resolve_data_dir

TARGET_RATIO = 5.0
N_FILES = 4
REPEATS = 7
BUDGET_S = 2.0


def _readers() -> dict[str, Callable[[Path], Any]]:
    readers: dict[str, Callable[[Path], Any]] = {
        "puppetcap read_bvh": read_bvh,
        "puppetcap read_bvh numpy": lambda p: read_bvh(p, reader="numpy"),
        "puppetcap load_bvh": load_bvh,
    }
    try:
        import bvhio

        readers["bvhio 1.5 readAsBvh"] = lambda p: bvhio.readAsBvh(str(p))
    except ImportError:
        pass
    try:
        import pybvh

        def read_pybvh(path: Path) -> Any:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                return pybvh.read_bvh_file(path)

        readers["pybvh 0.9 read_bvh_file"] = read_pybvh
    except ImportError:
        pass
    return readers


def _best_times(readers: dict[str, Callable[[Path], Any]], path: Path) -> dict[str, float]:
    """Best wall time per reader; rounds go round-robin so that load changes hit all alike.

    A reader that raises is left out. Each reader runs up to ``REPEATS`` times, fewer once
    it has used ``BUDGET_S`` seconds (the pure-Python readers take about a second a file).
    """
    best: dict[str, float] = {}
    spent: dict[str, float] = dict.fromkeys(readers, 0.0)
    failed: dict[str, str] = {}
    for _ in range(REPEATS):
        for name, read in readers.items():
            if name in failed or spent[name] > BUDGET_S:
                continue
            start = time.perf_counter()
            try:
                read(path)
            except Exception as exc:  # another library failing on a file is a result
                failed[name] = type(exc).__name__
                continue
            elapsed = time.perf_counter() - start
            spent[name] += elapsed
            best[name] = min(best.get(name, float("inf")), elapsed)
    for name, error in failed.items():
        print(f"{path.name:<44} {name:<26} {'fails: ' + error:>20}")
    return best


def main() -> None:
    data = resolve_data_dir()
    files = sorted(data.rglob("*.bvh"), key=lambda p: p.stat().st_size)[-N_FILES:]
    if not files:
        raise SystemExit(f"no BVH files under {data}")
    readers = _readers()
    start = time.perf_counter()
    use_compiled_reader()  # a long-running process pays this once
    print(
        f"start-up of the compiled reader (numba import, cache load or compile): "
        f"{time.perf_counter() - start:.2f} s, once per process"
    )
    print(f"best of up to {REPEATS} runs (round-robin); MB = 10^6 bytes\n")
    header = f"{'file':<44} {'reader':<26} {'MB/s':>8} {'frames/s':>11}"
    print(header)
    print("-" * len(header))
    ratios: list[float] = []
    for path in files:
        size_mb = path.stat().st_size / 1e6
        n_frames = read_bvh(path).n_frames
        speeds: dict[str, float] = {}
        for name, seconds in _best_times(readers, path).items():
            speeds[name] = size_mb / seconds
            print(f"{path.name:<44} {name:<26} {speeds[name]:8.1f} {n_frames / seconds:11.0f}")
        others = {k: v for k, v in speeds.items() if not k.startswith("puppetcap")}
        if others:
            fastest = max(others, key=lambda k: others[k])
            ratio = speeds["puppetcap read_bvh"] / others[fastest]
            ratios.append(ratio)
            print(f"{'':<44} ratio read_bvh / {fastest}: {ratio:.1f}x ({size_mb:.2f} MB)")
        print()
    if ratios:
        worst = min(ratios)
        verdict = "meets" if worst >= TARGET_RATIO else "misses"
        print(
            f"ratio to the fastest other reader: min {worst:.1f}x, max {max(ratios):.1f}x "
            f"({verdict} the {TARGET_RATIO:.0f}x target)"
        )


if __name__ == "__main__":
    main()
