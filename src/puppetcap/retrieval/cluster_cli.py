"""Command ``puppetcap cluster local -n N``: a local Dask cluster to search sharded databases.

It starts a scheduler on ``tcp://HOST:PORT`` (default ``tcp://127.0.0.1:8786``) and ``N``
worker processes (one thread each: the DTW kernels spread over cores themselves), prints
the address and serves until interrupted. ``puppetcap search QUERY --db SHARDED
--cluster tcp://127.0.0.1:8786`` then runs each shard on a worker
(:mod:`puppetcap.retrieval.distributed`). On several machines start ``dask scheduler`` and
``dask worker tcp://HOST:8786`` instead (Dask's own commands, installed with puppetcap).
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from typing import TYPE_CHECKING

from puppetcap.retrieval.errors import RetrievalError

if TYPE_CHECKING:
    from distributed import Client

    from puppetcap.commands import CommandGroups


def register(commands: argparse._SubParsersAction, groups: CommandGroups) -> None:
    """Add ``cluster local``."""
    cluster = commands.add_parser(
        "cluster", help="start a local Dask cluster for distributed search"
    ).add_subparsers(dest="cluster_command", metavar="COMMAND", required=True)
    local = cluster.add_parser(
        "local",
        help="a scheduler and N worker processes on this machine, until interrupted",
        description="Start a Dask scheduler and N worker processes here and print the "
        "address to pass to `puppetcap search --cluster`.",
    )
    local.add_argument("-n", "--workers", type=int, default=2, metavar="N")
    local.add_argument("--host", default="127.0.0.1")
    local.add_argument("--port", type=int, default=8786)
    local.add_argument("--threads", type=int, default=1, help="threads per worker")
    local.add_argument(
        "--memory-limit", default="auto", help="per worker, e.g. 4GiB (default: RAM / N)"
    )
    local.set_defaults(handler=run_local)


def run_local(args: argparse.Namespace) -> int:
    """``cluster local``."""
    from distributed import LocalCluster

    if args.workers < 1 or args.threads < 1:
        raise RetrievalError(
            f"workers and threads must be >= 1, got {args.workers} and {args.threads}",
            token="workers",
        )
    # Ctrl-C (SIGINT) stops it even when started in the background of a script, where the
    # shell starts it with SIGINT ignored
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        cluster = LocalCluster(
            n_workers=args.workers,
            threads_per_worker=args.threads,
            processes=True,
            host=args.host,
            scheduler_port=args.port,
            dashboard_address=None,
            memory_limit=args.memory_limit,
        )
    except OSError as exc:
        raise RetrievalError(
            f"cannot start a scheduler on {args.host}:{args.port} ({exc})", token="port"
        ) from None
    sys.stdout.write(
        f"Dask cluster at {cluster.scheduler_address} with {args.workers} worker processes; "
        "Ctrl-C stops it\n"
    )
    sys.stdout.flush()
    try:
        while True:
            time.sleep(1.0)
    finally:
        cluster.close()


def connect(address: str, timeout: float) -> Client:
    """Connect to the scheduler at ``address``, or fail with one line naming it."""
    from distributed import Client

    try:
        return Client(address, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError) as exc:
        raise RetrievalError(
            f"no Dask scheduler answers at {address} ({type(exc).__name__}; start one with "
            "`puppetcap cluster local -n 2`)",
            token="cluster",
        ) from None
