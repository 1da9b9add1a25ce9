"""A query's joint states weight its joints: a predicted joint counts half (the default)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from puppetcap.pose.states import JointState
from puppetcap.pose.trackfile import Track, TrackFrame, write_track
from puppetcap.retrieval.errors import RetrievalError
from puppetcap.retrieval.query import load_query
from puppetcap.retrieval.search import VARIANTS, Query, SearchEngine

OBSERVED, INFERRED, PREDICTED, UNKNOWN = (int(s) for s in JointState)


def _walk(engine: SearchEngine, first: int = 20, n: int = 60) -> tuple[int, np.ndarray]:
    record = next(r for r in engine.db.records if r.trial == "35_05")
    angles = np.asarray(engine.db.angles(record.id), dtype=np.float64)[first : first + n]
    return record.id, angles


def test_observed_states_change_nothing(engine: SearchEngine) -> None:
    _, angles = _walk(engine)
    known = np.ones(angles.shape[:2], dtype=bool)
    plain = Query(angles, known, "continuous")
    observed = Query(angles, known, "continuous", np.full(known.shape, OBSERVED))
    inferred = Query(angles, known, "continuous", np.full(known.shape, INFERRED))
    default = VARIANTS["default"]
    assert default.state_weights and default.state_weights[PREDICTED] < 1.0
    expected = engine.search(plain, default, 5)
    assert engine.search(observed, default, 5) == expected
    assert engine.search(inferred, default, 5) == expected
    # a variant without state weights ignores the states
    predicted = Query(angles, known, "continuous", np.full(known.shape, PREDICTED))
    unweighted = VARIANTS["velocity4"]
    assert engine.search(predicted, unweighted, 5) == engine.search(plain, unweighted, 5)


def test_a_predicted_joint_counts_half_of_an_observed_one(engine: SearchEngine) -> None:
    _, angles = _walk(engine)
    known = np.ones(angles.shape[:2], dtype=bool)
    states = np.full(known.shape, OBSERVED)
    shin = engine.rig.index("shin_r")
    states[10:30, shin] = PREDICTED
    query = Query(angles, known, "continuous", states)
    variant = VARIANTS["default"]
    chosen = engine.joint_selection(query, variant)
    assert chosen[shin]
    kind = variant.feature_kind("continuous")
    options = variant.dtw_options("continuous")
    args = (query, chosen, kind, options, variant.root_tilt, variant.part_weights)
    plain = engine.prepared_query(*args)
    weighted = engine.prepared_query(*args, variant.state_weights)
    np.testing.assert_allclose(weighted.weights.sum(axis=1), 1.0, rtol=1e-5)
    joint = (weighted.columns % (3 * engine.db.n_joints)) // 3
    ratio = weighted.weights / plain.weights
    # frames without a predicted joint are untouched; in the others the shin's terms
    # weigh half as much, relative to the rest, as they did
    np.testing.assert_allclose(ratio[:10], 1.0, rtol=1e-5)
    np.testing.assert_allclose(ratio[30:], 1.0, rtol=1e-5)
    rest = ratio[10:30][:, joint != shin]
    np.testing.assert_allclose(ratio[10:30][:, joint == shin] / rest[:, :1], 0.5, rtol=1e-5)
    np.testing.assert_allclose(rest / rest[:, :1], 1.0, rtol=1e-5)


def test_a_wrong_predicted_joint_misleads_less(engine: SearchEngine) -> None:
    """A limb the pose stage predicted badly costs the true clip less when it counts half."""
    motion_id, angles = _walk(engine)
    known = np.ones(angles.shape[:2], dtype=bool)
    shin = engine.rig.index("shin_r")
    wrong = angles.copy()
    wrong[15:45, shin, 0] += 1.0  # a predicted shin 57 degrees off for a second
    states = np.full(known.shape, OBSERVED)
    states[15:45, shin] = PREDICTED
    query = Query(wrong, known, "continuous", states)
    weighted = engine.search(query, VARIANTS["default"], 5)
    unweighted = engine.search(query, VARIANTS["velocity4"], 5)
    assert weighted[0].motion_id == motion_id
    own = {m.motion_id: m.score for m in unweighted}
    assert weighted[0].score < 0.85 * own[motion_id], (weighted[0].score, own[motion_id])


def test_bad_states_are_named(engine: SearchEngine, tmp_path: Path) -> None:
    _, angles = _walk(engine, n=10)
    known = np.ones(angles.shape[:2], dtype=bool)
    with pytest.raises(RetrievalError, match="query states of shape"):
        Query(angles, known, "continuous", np.zeros((10, 3), dtype=np.int64))
    with pytest.raises(RetrievalError, match="integers 0-3"):
        Query(angles, known, "continuous", np.full(known.shape, 4))
    with pytest.raises(RetrievalError, match="integers 0-3"):
        Query(angles, known, "continuous", np.full(known.shape, 0.5))
    query = Query(angles, known, "continuous", np.full(known.shape, PREDICTED))
    for weights in ((1.0, 1.0), (1.0, 1.0, 0.0)):
        with pytest.raises(RetrievalError, match="state_weights must be 3 weights > 0"):
            engine.search(query, replace(VARIANTS["default"], state_weights=weights), 3)


def test_a_track_files_states_reach_the_query(engine: SearchEngine, tmp_path: Path) -> None:
    _, angles = _walk(engine, n=30)
    fps = engine.db.fps
    shin = engine.rig.index("shin_r")
    states = np.full(angles.shape[:2], OBSERVED)
    states[5:15, shin] = PREDICTED
    frames = tuple(TrackFrame(k / fps, (), angles[k], states[k]) for k in range(len(angles)))
    path = tmp_path / "take.json"
    write_track(path, Track("humanoid-10", fps, frames))
    query = load_query(path, engine.rig, fps, "continuous")
    assert query.states is not None
    np.testing.assert_array_equal(query.states, states)
    short = tuple(TrackFrame(f.t, (), f.angles, f.states[:4]) for f in frames)
    write_track(path, Track("humanoid-10", fps, short))
    with pytest.raises(RetrievalError, match=r"frames\[0\]\.states: 10 joint states expected"):
        load_query(path, engine.rig, fps, "continuous")
