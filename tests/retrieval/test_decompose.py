"""``eval multiview --decompose``: where the studio's queries lose against the true angles."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from puppetcap.cli import main
from puppetcap.evaluation.decompose import (
    CASES,
    decompose_studio,
    decomposition_queries,
    joint_errors_deg,
)
from puppetcap.evaluation.retrieval import HumanModel, StudioSample, evaluate, synthesise_input
from puppetcap.motiondb.storage import MotionDb
from puppetcap.pose import JointState
from puppetcap.retrieval.search import VARIANTS, SearchEngine
from puppetcap.rig.model import load_rig

#: One second of continuous input (30 frames rendered a query) keeps the test lean.
SHORT = HumanModel(continuous_s=1.0)


def test_each_case_takes_the_truth_or_the_studio_where_it_says() -> None:
    rng = np.random.default_rng(3)
    truth = rng.uniform(-1.0, 1.0, (4, 10, 3))
    tracked = truth + 0.1
    states = rng.integers(0, 4, (4, 10))
    states[0] = [0, 1, 2, 3, 0, 1, 2, 3, 0, 1]
    tracked[states == JointState.UNKNOWN] = np.nan
    q = decomposition_queries(truth, tracked, states, "continuous")
    assert set(q) == {key for key, _ in CASES} - {"direct"}
    known = states != JointState.UNKNOWN
    assert q["truth"].known.all() and np.array_equal(q["truth"].angles, truth)
    assert np.array_equal(q["truth-where-known"].known, known)
    assert np.array_equal(q["truth-where-known"].angles[known], truth[known])
    mixed = q["observed-else-truth"]
    assert np.array_equal(mixed.known, known)
    observed = states == JointState.OBSERVED
    assert np.array_equal(mixed.angles[observed], tracked[observed])
    guessed = known & ~observed
    assert np.array_equal(mixed.angles[guessed], truth[guessed])
    assert np.array_equal(q["studio"].angles[known], tracked[known])
    assert np.array_equal(q["studio"].known, known)
    assert np.array_equal(
        q["studio-without-predicted"].known, known & (states != JointState.PREDICTED)
    )
    # unknown joints are zero in every query, as the search expects
    for case in ("truth-where-known", "observed-else-truth", "studio"):
        assert not q[case].angles[~known].any()
    with pytest.raises(ValueError, match="must match"):
        decomposition_queries(truth, tracked[:2], states[:2], "continuous")


def test_joint_error_is_the_rotation_angle_between_truth_and_track() -> None:
    rig = load_rig("humanoid-10")
    truth = np.random.default_rng(1).uniform(-0.8, 0.8, (3, rig.n_segments, 3))
    tracked = truth.copy()
    hinge = next(s for s, seg in enumerate(rig.segments) if seg.dof == 1)
    ball = next(s for s, seg in enumerate(rig.segments) if s > 0 and seg.dof == 3)
    # one Euler angle of a ball joint, or a hinge's angle: the rotation turns that much
    tracked[0, ball, 1] += np.radians(7.0)
    tracked[2, hinge, 0] -= np.radians(4.0)
    tracked[1, 5] = np.nan
    error = joint_errors_deg(rig, truth, tracked)
    assert error[0, ball] == pytest.approx(7.0, abs=1e-6)
    assert error[2, hinge] == pytest.approx(4.0, abs=1e-6)
    assert np.isnan(error[1, 5]) and np.isfinite(error[1, 4])
    error[0, ball] = error[2, hinge] = 0.0
    assert np.nanmax(error) < 1e-5


def test_decomposition_rows_reproduce_studio_and_direct_retrieval(engine: SearchEngine) -> None:
    """Two walks through the studio: the ``studio`` case is what ``evaluate`` gives without
    the decomposition (rendered and tracked again), the ``direct`` case what ``--via
    direct`` gives, and the truth each query is decomposed with is the input filmed."""
    variant = [VARIANTS["default"]]
    rows, result = decompose_studio(
        engine, ["walk"], [0], variant, seed=2, max_clips=2, model=SHORT
    )
    samples: list[StudioSample] = []
    plain = evaluate(
        engine, ["walk"], ["continuous"], [0], variant, via="studio", seed=2, max_clips=2,
        model=SHORT, observer=samples.append,
    )  # fmt: skip
    direct = evaluate(
        engine, ["walk"], ["continuous"], [0], variant, seed=2, max_clips=2, model=SHORT
    )
    assert rows == plain and len(samples) == 2
    assert [r.case for r in result.rows] == [key for key, _ in CASES]
    assert all(r.n == 2 and r.n_by_class == {"walk": 2} for r in result.rows)
    studio, via_direct = result.row("studio", 0, "default"), result.row("direct", 0, "default")
    assert (studio.top1, studio.top3) == (plain[0].top1, plain[0].top3)
    assert studio.top1_by_class["walk"] == plain[0].top1_classes.get("walk", 0)
    assert (via_direct.top1, via_direct.top3) == (direct[0].top1, direct[0].top3)
    for sample in samples:
        again = synthesise_input(
            sample.clip_angles,
            engine.db.fps,
            engine.rig,
            "continuous",
            np.random.default_rng(list(sample.rng_key)),
            SHORT,
        )
        assert np.array_equal(again, sample.puppet_angles)
        assert sample.observation.angles.shape == sample.puppet_angles.shape
    # the studio's observed joints are near the truth it was given (a misaligned truth is not)
    errors = {e.state: e for e in result.errors}
    assert set(errors) == {"observed", "inferred", "predicted", "unknown"}
    assert sum(e.share for e in errors.values()) == pytest.approx(1.0)
    observed = errors["observed"]
    print(
        f"observed joints: median {observed.median_deg:.2f} deg (limit 4), "
        f"share {observed.share:.2f}"
    )
    assert observed.n > 0 and observed.median_deg < 4.0
    # the other walk's input, against this walk's track: far off
    first, other = samples
    n = min(len(first.puppet_angles), len(other.puppet_angles))
    crossed = joint_errors_deg(engine.rig, other.puppet_angles[:n], first.observation.angles[:n])
    print(f"against the other walk's input: median {np.nanmedian(crossed[:, 1:]):.1f} deg")
    assert np.nanmedian(crossed[:, 1:]) > 3.0 * observed.median_deg
    assert result.as_dict()["rows"][0]["case"] == "truth"


def test_decompose_needs_a_database(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["eval", "multiview", "--decompose", "--setups", "0"]) == 2
    err = capsys.readouterr().err
    assert "--decompose: needs --db" in err and len(err.strip().splitlines()) == 1


def test_eval_multiview_decompose_prints_and_saves_the_cases(
    shared_db: MotionDb, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The command: one throw, 0 and 2 hidden; its ``studio`` rows are the retrieval rows
    the same run reports, and the tables are printed."""
    saved = tmp_path / "mv.json"
    argv = ["eval", "multiview", "--db", str(shared_db.path), "--classes", "throw"]
    argv += ["--max-clips", "1", "--frames", "1", "--setups", "0", "--seed", "2"]
    assert main([*argv, "--decompose", "--save", str(saved)]) == 0
    out = capsys.readouterr().out
    assert "where the studio loses: humanoid-10, 1 camera" in out
    assert "the studio's joint errors per joint state" in out
    setup = json.loads(saved.read_text())["setups"][0]
    rows = setup["decomposition"]["rows"]
    assert [r["case"] for r in rows] == [key for key, _ in CASES] * 2
    for plain in setup["retrieval"]:
        studio = next(r for r in rows if r["case"] == "studio" and r["occlude"] == plain["occlude"])
        assert (studio["top1"], studio["top3"], studio["n"]) == (
            plain["top1"],
            plain["top3"],
            plain["n"],
        )
    states = {(e["occlude"], e["state"]) for e in setup["decomposition"]["joint_errors"]}
    assert len(states) == 8
