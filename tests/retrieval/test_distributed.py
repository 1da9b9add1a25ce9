"""Sharded databases searched on a Dask LocalCluster of two worker processes.

The shared data's database (CMU, Bandai Namco dataset-1 and dataset-2) is sharded; the
ranked lists over the cluster must equal the single-process search, a worker killed while
it runs a shard must be survived (the shard rescheduled) and a corrupt or missing shard
must be named.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from distributed import Client, LocalCluster

from puppetcap.cli import main
from puppetcap.motiondb.build import BuildReport
from puppetcap.motiondb.errors import ShardError
from puppetcap.motiondb.shards import (
    ShardedDb,
    balanced_assignment,
    rebalance,
    remove_from_shards,
    shard_database,
    verify_shard,
)
from puppetcap.motiondb.storage import MotionDb
from puppetcap.retrieval.distributed import QueryReport, ShardedSearch
from puppetcap.retrieval.errors import ShardedSearchError
from puppetcap.retrieval.query import keyframe_indices
from puppetcap.retrieval.search import DEFAULT_VARIANT, VARIANTS, Query, SearchEngine

VARIANT = VARIANTS[DEFAULT_VARIANT]


@pytest.fixture(scope="module")
def sharded_path(shared_build: BuildReport, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sharded") / "db"
    shard_database(shared_build.path, 3, out)
    return out


@pytest.fixture(scope="module")
def client() -> Iterator[Client]:
    cluster = LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    )
    with Client(cluster, set_as_default=False) as c:
        yield c
    cluster.close()


def _queries(db: MotionDb, trials: list[str]) -> list[tuple[int, Query]]:
    """Key poses and 4 s continuous input from real clips, with noise and unknown joints."""
    rng = np.random.default_rng(3)
    out = []
    for trial in trials:
        record = next(r for r in db.records if r.trial == trial)
        angles = np.asarray(db.angles(record.id), dtype=np.float64)
        for mode in ("keyframe", "continuous"):
            a = angles[keyframe_indices(len(angles), 5)] if mode == "keyframe" else angles[:120]
            a = a + rng.normal(0.0, 0.05, size=a.shape)
            known = rng.random(a.shape[:2]) > 0.1
            out.append((record.id, Query(a, known, mode)))
    return out


TRIALS = [
    "dataset-2_raise-up-left-hand_active_001",
    "dataset-2_walk-turn-left_elderly_002",
    "10_04",
]


def test_cluster_ranking_equals_single_process(
    shared_db: MotionDb, sharded_path: Path, client: Client
) -> None:
    single = SearchEngine(shared_db)
    here = ShardedSearch(sharded_path)
    distributed = ShardedSearch(sharded_path, client, timeout=120)
    distributed.warm()
    rounds = set()
    for motion_id, query in _queries(shared_db, TRIALS):
        expected = single.search(query, VARIANT, 5, exclude={motion_id})
        report = QueryReport()
        got = distributed.search(query, VARIANT, 5, exclude={motion_id}, report=report)
        assert got == expected, query.mode
        assert here.search(query, VARIANT, 5, exclude={motion_id}) == expected
        assert motion_id not in {m.motion_id for m in got}
        assert set(report.workers.values()) <= set(client.scheduler_info()["workers"])
        assert report.bytes_sent > 0 and report.bytes_received > 0
        rounds.add(report.rounds)
    # the shared threshold's second round ran, and the workers pruned with it
    assert 2 in rounds


def test_a_worker_killed_mid_query_is_survived(
    shared_db: MotionDb, sharded_path: Path, client: Client, tmp_path: Path
) -> None:
    # a copy of the shards: no worker has opened them, so the first query runs for seconds
    # (each worker memory-maps its shards and computes their features)
    copy = tmp_path / "copy"
    shutil.copytree(sharded_path, copy, symlinks=True)
    search = ShardedSearch(copy, client, timeout=240)
    motion_id, query = _queries(shared_db, ["10_04"])[1]
    expected = SearchEngine(shared_db).search(query, VARIANT, 5, exclude={motion_id})
    pids = client.run(os.getpid)
    result: dict[str, object] = {}

    def run() -> None:
        report = QueryReport()
        try:
            result["matches"] = search.search(query, VARIANT, 5, exclude={motion_id}, report=report)
        except ShardedSearchError as exc:
            result["error"] = str(exc)
        result["report"] = report

    thread = threading.Thread(target=run)
    thread.start()
    victim = None
    deadline = time.monotonic() + 60
    while victim is None and time.monotonic() < deadline and thread.is_alive():
        for worker, tasks in client.processing().items():
            if any("first_round" in str(t) for t in tasks):
                victim = worker
                break
        time.sleep(0.01)
    assert victim is not None, "no shard task seen running"
    os.kill(pids[victim], signal.SIGKILL)
    thread.join(240)
    assert not thread.is_alive()
    if "error" in result:  # failing is allowed only with one line naming the shard
        assert "shard shard-" in str(result["error"])
        assert "\n" not in str(result["error"])
    else:
        assert result["matches"] == expected
        report = result["report"]
        assert isinstance(report, QueryReport)
        # every shard was answered by a worker that is not the one killed
        assert victim not in report.workers.values()


def test_corrupt_and_missing_shards_are_named(
    shared_db: MotionDb, sharded_path: Path, client: Client, tmp_path: Path
) -> None:
    copy = tmp_path / "corrupt"
    shutil.copytree(sharded_path, copy, symlinks=True)
    frames = (copy / "shard-001" / "current").resolve() / "frames.f32"
    with open(frames, "r+b") as handle:
        handle.seek(1000)
        handle.write(b"\x7f\x7f\x7f\x7f")
    _, query = _queries(shared_db, ["10_04"])[0]
    # the client opens every shard (its checksums are checked then) or a worker finds it
    named = (
        r"frames\.f32: shard shard-001: damaged database|shard shard-001 is corrupt: frames\.f32"
    )
    with pytest.raises((ShardError, ShardedSearchError), match=named):
        ShardedSearch(copy, client, timeout=120).search(query, VARIANT, 5)
    with pytest.raises(ShardError, match=named):
        ShardedSearch(copy).search(query, VARIANT, 5)
    missing = tmp_path / "missing"
    shutil.copytree(sharded_path, missing, symlinks=True)
    shutil.rmtree(missing / "shard-002")
    with pytest.raises(ShardError, match="shard shard-002 is missing"):
        ShardedSearch(missing, client)


def test_a_query_times_out_naming_its_shards(
    shared_db: MotionDb, sharded_path: Path, client: Client, tmp_path: Path
) -> None:
    copy = tmp_path / "cold"
    shutil.copytree(sharded_path, copy, symlinks=True)
    _, query = _queries(shared_db, ["10_04"])[1]
    with pytest.raises(ShardedSearchError, match=r"did not answer within 0\.05 s"):
        ShardedSearch(copy, client, timeout=0.05).search(query, VARIANT, 5)


def test_search_cli_on_a_cluster_and_bad_input(
    sharded_path: Path, client: Client, data_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    address = client.scheduler.address
    motion = data_dir / "cmu" / "bvh" / "10_04.bvh"
    args = ["search", str(motion), "--db", str(sharded_path), "--keyframes", "5", "--json"]
    assert main([*args, "--cluster", address]) == 0
    on_cluster = json.loads(capsys.readouterr().out)
    assert main(args) == 0
    assert json.loads(capsys.readouterr().out) == on_cluster
    assert on_cluster[0]["trial"] == "10_04"
    assert main([*args, "--cluster", "tcp://127.0.0.1:9", "--timeout", "2"]) == 2
    err = capsys.readouterr().err.strip()
    assert "no Dask scheduler answers at tcp://127.0.0.1:9" in err and "\n" not in err


def test_shards_stay_balanced_and_checked(
    shared_build: BuildReport, data_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "s"
    assert main(["db", "shard", str(shared_build.path), "-n", "4", "-o", str(out)]) == 0
    sharded = ShardedDb(out)
    whole = MotionDb(shared_build.path)
    longest = max(r.n_frames for r in whole.records)
    frames = [s.frames for s in sharded.shards]
    assert sum(frames) == whole.total_frames and max(frames) - min(frames) <= longest
    catalog = sharded.catalog()
    assert sorted(r.id for r in catalog.records) == [r.id for r in whole.records]
    some = catalog.records[5]
    assert np.array_equal(catalog.angles(some.id), whole.angles(some.id))
    # remove most of one shard's motions: the shards are rebalanced
    victims = [r.id for r in sharded.open(0).records][:-5]
    remove_from_shards(out, victims)
    after = ShardedDb(out)
    left = [r.n_frames for r in after.catalog().records]
    frames = [s.frames for s in after.shards]
    assert (
        sum(frames)
        == sum(left)
        == whole.total_frames - sum(r.n_frames for r in whole.records if r.id in set(victims))
    )
    assert max(frames) - min(frames) <= max(left)
    for info in after.shards:
        verify_shard(out, info)
    assert rebalance(out) == 0
    # added motions take new global ids and go to the lightest shards
    assert main(["db", "add", str(out), str(data_dir / "cmu" / "asfamc")]) == 0
    added = ShardedDb(out)
    ids = [r.id for r in added.catalog().records]
    assert len(ids) == len(set(ids)) and max(ids) >= added.manifest.next_id - 1
    assert max(ids) > max(r.id for r in whole.records)
    capsys.readouterr()
    assert main(["db", "info", str(out), "--json", "--verify"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["verified"] and len(info["shards"]) == 4
    assert info["motions"] == len(ids)


def test_balanced_assignment_known_answer() -> None:
    groups = balanced_assignment([10, 9, 8, 1, 1, 1], 2)
    assert groups == [[0, 3, 4, 5], [1, 2]]


def test_cluster_local_command_serves_a_search(
    sharded_path: Path, data_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import subprocess
    import sys

    proc = subprocess.Popen(
        [sys.executable, "-m", "puppetcap", "cluster", "local", "-n", "1", "--port", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        assert "Dask cluster at tcp://" in line, line
        address = line.split(" at ")[1].split()[0]
        motion = data_dir / "cmu" / "bvh" / "10_04.bvh"
        args = ["search", str(motion), "--db", str(sharded_path), "--mode", "continuous"]
        args += ["--frames", "0:120", "--json"]
        assert main([*args, "--cluster", address, "--timeout", "120"]) == 0
        on_cluster = json.loads(capsys.readouterr().out)
        assert main(args) == 0
        assert json.loads(capsys.readouterr().out) == on_cluster
    finally:
        # Ctrl-C stops it, also when this test runs with SIGINT ignored (as a shell
        # script's background job does: the command restores its handler)
        proc.send_signal(signal.SIGINT)
        proc.wait(120)
    assert proc.returncode == 130
