"""Command ``puppetcap data fetch cmu``: download CMU ASF/AMC trials with their labels.

``puppetcap data fetch cmu (--trials 02_01,10_01 | --subjects 2,10 | --all)
[--dest DIR] [--base-url URL] [--index FILE] [--timeout S] [--retries N]``

Files go to ``DIR`` (default ``<cache>/cmu/asfamc``), ``labels.tsv`` beside them; see
:mod:`puppetcap.data.fetch` for resuming and where the trial index comes from.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from rich.console import Console

from puppetcap.data.errors import DataError

if TYPE_CHECKING:
    from puppetcap.commands import CommandGroups


def register(commands: argparse._SubParsersAction, groups: CommandGroups) -> None:
    """Add ``data fetch cmu`` to the ``puppetcap`` command line."""
    fetch = groups.group("data").add_parser(
        "fetch", help="download a dataset", description="Download a motion capture dataset."
    )
    datasets = fetch.add_subparsers(dest="dataset", metavar="DATASET", required=True)
    cmu = datasets.add_parser(
        "cmu",
        help="CMU motion capture database (ASF/AMC)",
        description="Download CMU ASF/AMC trials (resumable) with their descriptions.",
        arguments=_cmu_arguments,
    )
    cmu.set_defaults(handler=run_fetch_cmu)


def _cmu_arguments(cmu: argparse.ArgumentParser) -> None:
    from puppetcap.data.fetch import DEFAULT_BASE_URL

    which = cmu.add_mutually_exclusive_group(required=True)
    which.add_argument("--trials", metavar="LIST", help="trial ids, e.g. 02_01,10_01")
    which.add_argument("--subjects", metavar="LIST", help="subject numbers, e.g. 2,10")
    which.add_argument("--all", action="store_true", help="every trial in the CMU index")
    cmu.add_argument(
        "--dest", metavar="DIR", type=Path, default=None, help="output directory (default: cache)"
    )
    cmu.add_argument(
        "--base-url", default=DEFAULT_BASE_URL, help=f"server root (default {DEFAULT_BASE_URL})"
    )
    cmu.add_argument(
        "--index",
        metavar="FILE",
        type=Path,
        default=None,
        help="trial index text (default: DATA/cmu/cmu-mocap-index-text.txt, else downloaded)",
    )
    cmu.add_argument("--timeout", type=float, default=30.0, help="seconds per connect/read")
    cmu.add_argument(
        "--retries", type=int, default=3, help="resumes of a dropped download (default 3)"
    )


def _split(text: str) -> list[str]:
    return [part.strip() for part in text.split(",") if part.strip()]


def _subjects(text: str) -> list[int]:
    subjects = []
    for part in _split(text):
        if not (part.isascii() and part.isdecimal()) or len(part) > 3:
            raise DataError(f"--subjects: expected subject numbers like 2,10, found {part!r}")
        subjects.append(int(part))
    if not subjects:
        raise DataError("--subjects: expected at least one subject number")
    return subjects


def run_fetch_cmu(args: argparse.Namespace) -> int:
    """Run ``data fetch cmu``; return the exit code."""
    from puppetcap.data.cmu_index import read_cmu_index
    from puppetcap.data.fetch import (
        check_base_url,
        default_dest,
        fetch_cmu,
        find_index,
        select_trials,
    )

    if not args.timeout > 0:
        raise DataError(f"--timeout: expected a positive number of seconds, found {args.timeout}")
    if args.retries < 0:
        raise DataError(f"--retries: expected 0 or more, found {args.retries}")
    base_url = check_base_url(args.base_url)
    trials = None
    if args.trials is not None:
        trials = _split(args.trials)
        if not trials:
            raise DataError("--trials: expected at least one trial id like 02_01")
    subjects = _subjects(args.subjects) if args.subjects is not None else None
    dest = (args.dest if args.dest is not None else default_dest()).expanduser().resolve()
    index_path = find_index(
        dest,
        base_url,
        index_path=args.index,
        data_dir=getattr(args, "data", None),
        timeout=args.timeout,
    )
    index = read_cmu_index(index_path)
    chosen = select_trials(index, trials=trials, subjects=subjects, all_trials=args.all)
    result = fetch_cmu(
        chosen,
        dest,
        index,
        base_url=base_url,
        timeout=args.timeout,
        retries=args.retries,
    )
    megabytes = result.bytes_received / 1e6
    Console().print(
        f"{len(chosen)} trials: fetched {len(result.fetched)} files ({megabytes:.1f} MB), "
        f"{len(result.skipped)} already complete, in {dest}; labels in {result.labels_path.name}",
        highlight=False,
        soft_wrap=True,
    )
    return 0
