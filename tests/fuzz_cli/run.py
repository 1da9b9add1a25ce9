"""Run the CLI fuzz harness on its own and print its table.

``.venv/bin/python tests/fuzz_cli/run.py [--all] [--only TEXT] [--workers N] [--keep DIR]``
(the same cases as ``tests/fuzz_cli/test_fuzz_cli.py`` in ``make test``; ``--all``: every
generated case, about twice as many).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from fuzz_cases import build_cases, select_cases
from fuzz_fixtures import make_fixtures
from fuzz_runner import failures, run_cases, table

from puppetcap.paths import resolve_data_dir


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--only", default=None, help="run cases whose command or kind has this")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--keep", type=Path, default=None, help="work in this folder (kept)")
    parser.add_argument(
        "--all", action="store_true", help="every generated case, not the make-test selection"
    )
    args = parser.parse_args()
    data = resolve_data_dir()
    start = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="puppetcap-fuzz-") as tmp:
        root = args.keep if args.keep is not None else Path(tmp)
        root.mkdir(parents=True, exist_ok=True)
        fx = make_fixtures(data, root / "fx")
        cases = build_cases(fx, root / "inputs")
        if not args.all:
            cases = select_cases(cases)
        if args.only:
            cases = [
                c for c in cases if args.only in f"{c.command} / {c.kind} / {' '.join(c.args)}"
            ]
        made = time.monotonic()
        outcomes = run_cases(cases, root / "cases", data, workers=args.workers)
    done = time.monotonic()
    print(table(outcomes))
    print(failures(outcomes))
    slowest = sorted(outcomes, key=lambda o: -o.seconds)[:5]
    print(
        f"fixtures {made - start:.0f} s, {len(outcomes)} cases {done - made:.0f} s "
        f"({args.workers} at a time); slowest: "
        + ", ".join(f"{o.case.command} {o.seconds:.1f} s" for o in slowest)
        + f"; peak memory {max((o.peak_bytes for o in outcomes), default=0) / 1024**2:.0f} MiB"
    )
    return 0 if all(o.ok for o in outcomes) else 1


if __name__ == "__main__":
    sys.exit(main())
