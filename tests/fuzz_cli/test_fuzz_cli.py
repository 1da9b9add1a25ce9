"""The CLI fuzz harness (issue 14): every command against a table of bad inputs.

Each case runs ``python -m puppetcap`` as a subprocess under an address-space limit and
checks the invariant of :mod:`fuzz_runner`: exit 2 with exactly one line on stderr and
no traceback, or exit 0 with valid output; nothing partial or temporary left behind; an
earlier output left whole; peak memory under the bound. The table (commands by kinds of
input, with counts) is printed and written to ``out/fuzz-cli-table.txt``.
Run it alone with ``.venv/bin/python tests/fuzz_cli/run.py``.
"""

from __future__ import annotations

import time
from pathlib import Path

from fuzz_cases import build_cases, select_cases
from fuzz_fixtures import make_fixtures
from fuzz_runner import failures, run_cases, table

#: The issue asks for at least this many cases.
MIN_CASES = 300


def test_every_bad_input_gets_one_line_and_exit_2(data_dir: Path, tmp_path: Path) -> None:
    start = time.monotonic()
    fx = make_fixtures(data_dir, tmp_path / "fx")
    cases = select_cases(build_cases(fx, tmp_path / "inputs"))
    assert len(cases) >= MIN_CASES
    commands = {c.command for c in cases}
    for command in (
        "info", "convert", "data fetch", "rig show", "rig calibrate", "markers",
        "calibrate-camera", "detect", "track", "simulate", "db build", "db add", "db remove",
        "db info", "search", "retarget", "render", "eval occlusion", "eval tracking",
        "eval retrieval",
    ):  # fmt: skip
        assert command in commands
    outcomes = run_cases(cases, tmp_path / "cases", data_dir, workers=2)
    report = table(outcomes) + f"\n{len(outcomes)} cases in {time.monotonic() - start:.0f} s\n"
    out = Path(__file__).resolve().parents[2] / "out"
    out.mkdir(exist_ok=True)
    (out / "fuzz-cli-table.txt").write_text(report)
    print(report)
    assert all(o.ok for o in outcomes), failures(outcomes)
