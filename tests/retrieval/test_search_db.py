"""Search over the shared database: exact pruning, shards, queries from files, the CLI."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from puppetcap.cli import main
from puppetcap.evaluation.retrieval import HumanModel, observe_direct
from puppetcap.motiondb.storage import MotionDb
from puppetcap.pose.trackfile import MarkerObservation, Track, TrackFrame, write_track
from puppetcap.retrieval.errors import RetrievalError
from puppetcap.retrieval.query import keyframe_indices, load_query
from puppetcap.retrieval.search import (
    VARIANTS,
    Match,
    Query,
    SearchEngine,
    SearchStats,
    merge_top,
    search_sharded,
)


def _query(db: MotionDb, trial: str, mode: str, rng: np.random.Generator) -> Query:
    record = next(r for r in db.records if r.trial == trial)
    angles = np.asarray(db.angles(record.id), dtype=np.float64)
    angles = angles[keyframe_indices(len(angles), 5)] if mode == "keyframe" else angles[20:80]
    angles = angles + rng.normal(0.0, 0.05, size=angles.shape)
    known = rng.random(angles.shape[:2]) > 0.1
    # the pose stage's states: a known joint observed, inferred or predicted
    states = np.where(known, rng.integers(0, 3, size=known.shape), 3)
    return Query(angles, known, mode, states)


def _brute_force(engine: SearchEngine, query: Query, name: str, top: int) -> list[Match]:
    """Every candidate compared in full (no bounds, no abandoning)."""
    variant = ALL_VARIANTS[name]
    stats = SearchStats()
    engine.search(query, variant, 1, stats=stats)  # for the compared joints
    chosen = np.isin(engine.db.joint_names, stats.compared_joints)
    prepared, options, kind = engine.variant_query(query, variant, chosen)
    rows = engine.candidate_rows(query, variant, chosen, np.arange(len(engine.ids)))
    clips = engine.clip_set(kind)
    costs, starts, ends = clips.dtw_many(prepared, rows, options)
    found = [
        Match(int(engine.ids[r]), float(c), int(s), int(e), engine.trials[r])
        for r, c, s, e in zip(rows, costs, starts, ends, strict=True)
    ]
    return merge_top([found], top)


#: Configurations the engine supports beyond the named variants: every joint with a candidate
#: floor, no index, and whole-clip DTW in a Sakoe-Chiba band.
TEST_VARIANTS = {
    "l1-all-min20": replace(
        VARIANTS["l1-euler"], name="l1-all-min20", joints="all", continuous_joints="moved",
        min_candidates=20,
    ),
    "canberra-all": replace(VARIANTS["canberra"], name="canberra-all", joints="all"),
    "canberra-noindex": replace(VARIANTS["canberra"], name="canberra-noindex", use_index=False),
    "canberra-band": replace(
        VARIANTS["canberra"], name="canberra-band", subsequence=False, norm="sum", band=30,
        keyframe_step=False,
    ),
}  # fmt: skip
ALL_VARIANTS = {**VARIANTS, **TEST_VARIANTS}


@pytest.mark.parametrize(
    "name", ["default", "l1-euler", "l1-all-min20", "swing", "canberra", "paper", "canberra-band"]
)
def test_pruned_search_equals_brute_force_and_shards_merge(engine: SearchEngine, name: str) -> None:
    rng = np.random.default_rng(7)
    for trial, mode in (("10_02", "keyframe"), ("35_05", "continuous"), ("60_02", "keyframe")):
        query = _query(engine.db, trial, mode, rng)
        stats = SearchStats()
        got = engine.search(query, ALL_VARIANTS[name], 5, stats=stats)
        expected = _brute_force(engine, query, name, 5)
        assert [m.motion_id for m in got] == [m.motion_id for m in expected]
        assert [m.score for m in got] == pytest.approx([m.score for m in expected], rel=1e-6)
        assert [(m.start, m.end) for m in got] == [(m.start, m.end) for m in expected]
        assert stats.completed + stats.abandoned + stats.pruned_by_bound == stats.candidates
        sharded = search_sharded(engine, query, ALL_VARIANTS[name], 5, 3)
        assert sharded == got
        direct = SearchEngine(engine.db, engine.rig, direct_below=10**6)
        assert direct.search(query, ALL_VARIANTS[name], 5) == got


def test_pruning_skips_most_candidates(engine: SearchEngine) -> None:
    rng = np.random.default_rng(1)
    query = _query(engine.db, "10_04", "continuous", rng)
    stats = SearchStats()
    engine.search(query, TEST_VARIANTS["canberra-noindex"], 3, stats=stats)
    assert stats.candidates == len(engine.db.records)
    assert stats.completed < 0.25 * stats.candidates


def test_key_pose_bounds_leave_few_candidates_for_the_kernel(engine: SearchEngine) -> None:
    # key poses are bounded from fine envelopes: most candidates never reach the kernel
    # (with the coarse ones alone, over half of them did)
    rng = np.random.default_rng(7)
    for trial in ("10_02", "60_02", "35_05", "01_01"):
        query = _query(engine.db, trial, "keyframe", rng)
        stats = SearchStats()
        engine.search(query, TEST_VARIANTS["canberra-noindex"], 5, stats=stats)
        assert stats.candidates == len(engine.db.records)
        assert stats.completed + stats.abandoned < 0.4 * stats.candidates


def test_subsequence_reports_the_window(engine: SearchEngine, data_dir: Path) -> None:
    query = load_query(
        data_dir / "cmu" / "bvh" / "10_04.bvh", engine.rig, 30.0, "continuous", frames=(30, 90)
    )
    best = engine.search(query, VARIANTS["canberra"], 3)[0]
    record = engine.db.record(best.motion_id)
    assert record.trial == "10_04"
    assert best.score < 1e-4
    assert (best.start, best.end) == (30, 89)
    keyframes = load_query(
        data_dir / "cmu" / "asfamc" / "11_01.amc", engine.rig, 30.0, "keyframe", keyframes=6
    )
    assert keyframes.angles.shape[0] == 6
    top = engine.search(keyframes, VARIANTS["canberra"], 3)
    assert engine.db.record(top[0].motion_id).trial == "11_01"


def test_a_trial_stored_twice_is_listed_once(engine: SearchEngine, data_dir: Path) -> None:
    """01_01 is in the database as BVH and as ASF/AMC: one place in the list, its best."""
    copies = [r.id for r in engine.db.records if r.trial == "01_01"]
    assert len(copies) == 2
    query = load_query(
        data_dir / "cmu" / "asfamc" / "01_01.amc", engine.rig, 30.0, "continuous", frames=(60, 150)
    )
    for name in ("default", "canberra", "l1-euler"):
        top = engine.search(query, VARIANTS[name], 5)
        trials = [engine.db.record(m.motion_id).trial for m in top]
        assert trials[0] == "01_01"
        assert trials.count("01_01") == 1
        assert len(top) == 5
        # the listed copy is the better one of the two
        other = next(i for i in copies if i != top[0].motion_id)
        alone = engine.search(query, VARIANTS[name], 5, exclude={top[0].motion_id})
        assert alone[0].motion_id == other
        assert alone[0].score >= top[0].score


def test_unknown_joints_and_bad_queries(engine: SearchEngine) -> None:
    rng = np.random.default_rng(2)
    query = _query(engine.db, "10_02", "keyframe", rng)
    nothing = Query(query.angles, np.zeros_like(query.known), "keyframe")
    with pytest.raises(RetrievalError, match="no known joints"):
        engine.search(nothing, VARIANTS["canberra"], 3)
    with pytest.raises(RetrievalError, match="joint must be one of"):
        engine.search(query, VARIANTS["canberra"], 3, joints="tail")
    legs = engine.search(query, VARIANTS["canberra"], 3, joints="thigh_l,shin_l")
    assert len(legs) == 3
    # a joint unknown in every frame is never compared: its values do not matter
    known = query.known.copy()
    known[:, engine.db.joint_names.index("forearm_r")] = False
    changed = query.angles.copy()
    changed[:, engine.db.joint_names.index("forearm_r")] += 1.0
    a = engine.search(Query(query.angles, known, "keyframe"), TEST_VARIANTS["canberra-all"], 3)
    b = engine.search(Query(changed, known, "keyframe"), TEST_VARIANTS["canberra-all"], 3)
    assert a == b
    with pytest.raises(RetrievalError, match="mode"):
        Query(query.angles, known, "dance")


def test_an_upper_body_seen_in_two_key_poses_still_finds_the_throw(
    engine: SearchEngine,
) -> None:
    """The index does not take arms the tracker lost for arms held still (``index_judged``).

    Five key poses from the throw's middle; the chest and arms were seen in the last two
    only, in the same pose, so they do not look moved.
    """
    db = engine.db
    record = next(r for r in db.records if r.trial == "143_20")
    angles = np.asarray(db.angles(record.id), dtype=np.float64)
    poses = angles[np.linspace(100, 250, 5).astype(np.int64)]
    names = ("chest", "upper_arm_l", "forearm_l", "upper_arm_r", "forearm_r")
    upper = [db.joint_names.index(n) for n in names]
    poses[4, upper] = poses[3, upper]
    known = np.ones(poses.shape[:2], dtype=bool)
    known[:3, upper] = False
    query = Query(poses, known, "keyframe")
    found = engine.search(query, VARIANTS["default"], 3)
    assert found[0].motion_id == record.id
    # counted as still, the lost arms rule the throw out of the candidates
    unjudged = engine.search(query, VARIANTS["centered-unjudged"], 3)
    assert record.id not in [m.motion_id for m in unjudged]


def test_continuous_input_of_two_limbs_keeps_motions_that_move_more(
    engine: SearchEngine,
) -> None:
    """In continuous input a person moves a limb or two and holds the rest: the index asks
    that a candidate moves the query's moved joints (``index_moved_only``), and held joints
    count neither way. Counted as still, the held chest and arms would rule out the walk
    the legs came from (it swings them: 4 of its 9 affected joints moved)."""
    from dataclasses import replace

    db, rig = engine.db, engine.rig
    record = next(r for r in db.records if r.trial == "dataset-1_walk_angry_001")
    angles = np.asarray(db.angles(record.id), dtype=np.float64)[20:140]
    legs = [rig.index(n) for n in ("thigh_l", "shin_l", "thigh_r", "shin_r")]
    held = np.setdiff1d(np.arange(1, rig.n_segments), legs)
    angles[:, held] = angles[:1, held]
    query = Query(angles, np.ones(angles.shape[:2], dtype=bool), "continuous")
    row = int(np.flatnonzero(engine.ids == record.id)[0])
    rows = np.arange(len(engine.ids))
    default = VARIANTS["default"]
    chosen = engine.joint_selection(query, default)
    assert row in engine.candidate_rows(query, default, chosen, rows)
    as_still = replace(default, index_moved_only=())
    assert row not in engine.candidate_rows(query, as_still, chosen, rows)
    assert db.record(engine.search(query, default, 3)[0].motion_id).label == "walk"


def test_track_file_query(engine: SearchEngine, tmp_path: Path) -> None:
    db = engine.db
    record = next(r for r in db.records if r.trial == "10_02")
    angles = np.asarray(db.angles(record.id), dtype=np.float64)[
        keyframe_indices(record.n_frames, 5)
    ]
    angles[:, 0] = 0.0  # the puppet faces the camera
    cfm = observe_direct(engine.rig, angles, 0, np.random.default_rng(3), HumanModel())
    frames = tuple(
        TrackFrame(
            float(k),
            tuple(
                MarkerObservation(engine.rig.marker_ids[s], cfm[k, s])
                for s in range(engine.rig.n_segments)
            ),
        )
        for k in range(len(angles))
    )
    path = tmp_path / "query.json"
    write_track(path, Track("humanoid-10", 1.0, frames))
    query = load_query(path, engine.rig, db.fps, "keyframe")
    assert query.angles.shape == (5, 10, 3) and query.known.all()
    best = engine.search(query, VARIANTS["canberra"], 3)
    assert db.record(best[0].motion_id).label == "kick"


def test_continuous_track_file_is_smoothed(
    engine: SearchEngine, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    db = engine.db
    record = next(r for r in db.records if r.trial == "10_04")
    truth = np.asarray(db.angles(record.id), dtype=np.float64)[30:90]
    truth[:, 0] = 0.0  # the puppet faces the camera
    model = HumanModel(marker_rotation_noise_deg=3.0)
    cfm = observe_direct(engine.rig, truth, 0, np.random.default_rng(4), model)
    hidden = engine.rig.index("forearm_l")
    frames = tuple(
        TrackFrame(
            k / db.fps,
            tuple(
                MarkerObservation(engine.rig.marker_ids[s], cfm[k, s])
                for s in range(engine.rig.n_segments)
                if not (s == hidden and 20 <= k < 25)
            ),
        )
        for k in range(len(truth))
    )
    path = tmp_path / "walk.json"
    write_track(path, Track("humanoid-10", db.fps, frames))
    smoothed = load_query(path, engine.rig, db.fps, "continuous", smooth=True)
    raw = load_query(path, engine.rig, db.fps, "continuous")
    np.testing.assert_array_equal(smoothed.known, raw.known)
    assert not smoothed.known[20:25, hidden].any() and smoothed.known.sum() > 0.9 * raw.known.size
    # the smoothed track is nearer the performance (non-root joints, known frames)
    error = {}
    for name, query in (("smoothed", smoothed), ("raw", raw)):
        diff = np.abs((query.angles - truth + np.pi) % (2 * np.pi) - np.pi)[:, 1:]
        error[name] = np.median(diff[query.known[:, 1:]])
    assert error["smoothed"] < 0.8 * error["raw"]
    for flag in ([], ["--smooth"], ["--no-smooth"]):
        argv = ["search", str(path), "--db", str(db.path), "--mode", "continuous", "--json"]
        assert main(argv + flag) == 0
        assert json.loads(capsys.readouterr().out)[0]["class"] == "walk"
    # a frame that does not come after the one before it is named, not smoothed over
    shuffled = tmp_path / "shuffled.json"
    write_track(shuffled, Track("humanoid-10", db.fps, frames[:30] + frames[29:30] + frames[31:]))
    argv = ["search", str(shuffled), "--db", str(db.path), "--mode", "continuous"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "frames[30].t: expected a time after frames[29]" in err[0], err


def test_search_cli_json_and_plot(
    shared_db: MotionDb, data_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    plot = tmp_path / "match.png"
    bvh = data_dir / "cmu" / "bvh" / "10_05.bvh"
    argv = ["search", str(bvh), "--db", str(shared_db.path), "--top", "4", "--json"]
    assert main(argv + ["--plot", str(plot)]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["rank"] for r in rows] == [1, 2, 3, 4]
    assert set(rows[0]) >= {"rank", "motion_id", "description", "class", "score", "frames"}
    assert rows[0]["class"] == "kick" and rows[0]["score"] <= rows[1]["score"]
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["search", str(bvh), "--db", str(shared_db.path), "--frames", "9:3"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "frames A:B with 0 <= A < B expected" in err[0]
    assert main(["search", str(bvh), "--db", str(shared_db.path), "--mode", "continuous"]) == 0
    assert "10_05" in capsys.readouterr().out


@pytest.mark.parametrize("mode", ["keyframe", "continuous"])
@pytest.mark.parametrize("name", ["default", "paper", "l1-euler"])
def test_the_plotted_path_is_the_listed_match(engine: SearchEngine, mode: str, name: str) -> None:
    """``search --plot`` draws the result it illustrates: same frames, same score."""
    query = _query(engine.db, "10_05", mode, np.random.default_rng(4))
    variant = VARIANTS[name]
    for match in engine.search(query, variant, 3):
        drawn, keep, chosen = engine.match_path(query, variant, match)
        assert (drawn.start, drawn.end) == (match.start, match.end)
        assert drawn.path[-1, 1] == match.end
        assert drawn.path[-1, 0] == int(keep.sum()) - 1
        assert drawn.cost == pytest.approx(match.score, rel=1e-4, abs=1e-6)
        assert chosen.sum() > 0
