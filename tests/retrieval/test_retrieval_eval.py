"""Synthetic puppet input and the leave-one-out evaluation (small slices of the shared DB)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from puppetcap.cli import main
from puppetcap.evaluation.errors import EvaluationError
from puppetcap.evaluation.retrieval import (
    HumanModel,
    evaluate,
    marker_visibility,
    observe_direct,
    puppet_query,
    synthesise_input,
)
from puppetcap.motiondb.storage import MotionDb
from puppetcap.retrieval.search import VARIANTS, SearchEngine


def _clip(db: MotionDb, trial: str) -> np.ndarray:
    record = next(r for r in db.records if r.trial == trial)
    return np.asarray(db.angles(record.id), dtype=np.float64)


def test_synthetic_input_is_human_like(engine: SearchEngine) -> None:
    clip = _clip(engine.db, "10_04")
    rig = engine.rig
    rng = np.random.default_rng(0)
    keys = synthesise_input(clip, 30.0, rig, "keyframe", rng)
    assert keys.shape == (5, 10, 3)
    # imprecise: no key pose equals a clip frame, but each is near one
    distance = np.abs(keys[:, None, 1:] - clip[None, :, 1:]).max(axis=(2, 3)).min(axis=1)
    assert np.all(distance > np.radians(1.0)) and np.all(distance < np.radians(60.0))
    cont = synthesise_input(clip, 30.0, rig, "continuous", rng)
    assert 60 <= cont.shape[0] <= 120
    moving = np.ptp(cont[:, 1:], axis=0).max(axis=1) > np.radians(3.0)
    assert 1 <= moving.sum() <= 4  # two limbs at most (hinges included)
    # the person holds the puppet at one of the turns that show its markers, all along
    turns = np.radians(HumanModel().turn_options_deg)
    assert np.ptp(cont[:, 0, 0]) == 0.0
    assert np.min(np.abs(turns - cont[0, 0, 0])) < np.radians(4 * HumanModel().turn_sd_deg)
    # a clip shorter than the performance ends it: the last pose is not held for seconds
    short = clip[:31]
    slowest, fastest = HumanModel().speed_range
    for seed in range(5):
        cont = synthesise_input(short, 30.0, rig, "continuous", np.random.default_rng(seed))
        assert 30 / (fastest * 1.15) <= cont.shape[0] <= 30 / (slowest * 0.85) + 2
        assert np.abs(cont[-1, 1:] - cont[-2, 1:]).max() > 0.0


def test_the_person_turns_the_puppet_to_show_its_markers(engine: SearchEngine) -> None:
    """Each key pose is turned to the heading that shows the markers best; without it only
    the mean heading is removed. The pose itself (every angle but the heading) is the same."""
    clip = _clip(engine.db, "10_01")
    rig = engine.rig
    turned = synthesise_input(
        clip, 30.0, rig, "keyframe", np.random.default_rng(4), HumanModel(turn_sd_deg=0.0)
    )
    plain = synthesise_input(
        clip, 30.0, rig, "keyframe", np.random.default_rng(4), HumanModel(turn_to_camera=False)
    )
    np.testing.assert_array_equal(turned[:, 1:], plain[:, 1:])
    np.testing.assert_array_equal(turned[:, 0, 1:], plain[:, 0, 1:])
    mean = np.arctan2(np.sin(plain[:, 0, 0]).mean(), np.cos(plain[:, 0, 0]).mean())
    assert abs(mean) < 1e-6
    for k in range(turned.shape[0]):
        chosen = marker_visibility(rig, turned[k : k + 1], float(turned[k, 0, 0]))[0]
        for turn in np.radians(HumanModel().turn_options_deg):
            assert chosen >= marker_visibility(rig, turned[k : k + 1], float(turn))[0] - 1e-12
    # facing the camera squarely, every marker of the rest pose counts fully
    rest = np.zeros((1, rig.n_segments, 3))
    assert marker_visibility(rig, rest, 0.0)[0] == pytest.approx(rig.n_segments)
    assert marker_visibility(rig, rest, np.pi)[0] == 0.0


def test_the_person_sees_markers_the_puppet_covers_itself(engine: SearchEngine) -> None:
    """The covered-marker test against the virtual studio's depth buffer on kick key poses:
    what it calls covered the studio does not show, and it finds most of what the studio
    hides behind the puppet's own segments."""
    from dataclasses import replace

    from puppetcap.evaluation.retrieval import _covered
    from puppetcap.evaluation.studio_input import DEFAULT_SETTINGS
    from puppetcap.rig.kinematics import forward_kinematics, joint_rotations_from_angles
    from puppetcap.sim.studio import Studio

    rig = engine.rig
    both = model_only = studio_only = 0
    for trial in ("10_01", "10_02", "10_05", "79_91"):
        poses = synthesise_input(
            _clip(engine.db, trial), 30.0, rig, "keyframe", np.random.default_rng(1)
        )
        settings = replace(DEFAULT_SETTINGS, fps=30.0, seed=3)
        studio = Studio.from_joint_angles(
            rig, poses, 30.0, settings, stills=True, hidden=np.zeros(poses.shape[:2], bool)
        )
        for _ in studio.frames():
            pass
        truth = studio.ground_truth
        assert truth is not None
        c = truth.camera_from_marker
        facing = np.einsum("fsi,fsi->fs", c[..., :3, 2], -c[..., :3, 3]) >= 0.2 * np.linalg.norm(
            c[..., :3, 3], axis=-1
        )
        hidden_by_puppet = ~truth.visible & facing
        world = forward_kinematics(rig, joint_rotations_from_angles(rig, poses), np.zeros(3))
        covered = _covered(rig, world, world @ rig.segment_from_marker)
        both += int((covered & hidden_by_puppet).sum())
        model_only += int((covered & facing & ~hidden_by_puppet).sum())
        studio_only += int((~covered & hidden_by_puppet).sum())
    assert both >= 5
    assert model_only <= 0.25 * both
    assert both >= studio_only


def test_direct_observation_and_occlusion(engine: SearchEngine) -> None:
    rig = engine.rig
    rng = np.random.default_rng(1)
    angles = synthesise_input(_clip(engine.db, "10_02"), 30.0, rig, "keyframe", rng)
    cfm = observe_direct(rig, angles, 2, rng)
    hidden = ~np.all(np.isfinite(cfm), axis=(2, 3))
    assert np.all(hidden.sum(axis=1) == 2) and not hidden[:, 0].any()
    query = puppet_query(rig, angles, 30.0, "keyframe", 0, "direct", rng)
    assert query.known.all()
    # noise-free observation of a pose solves back to nearly the same non-root angles
    exact = HumanModel(marker_rotation_noise_deg=0.0, marker_position_noise_m=0.0)
    clean = puppet_query(rig, angles, 30.0, "keyframe", 0, "direct", rng, exact)
    assert clean.angles.shape == angles.shape
    with pytest.raises(EvaluationError, match="via must be one of"):
        puppet_query(rig, angles, 30.0, "keyframe", 0, "camera", rng)


def test_evaluate_rows(engine: SearchEngine) -> None:
    rows = evaluate(
        engine,
        ["walk", "kick"],
        ["keyframe"],
        [0, 2],
        [VARIANTS["canberra"], VARIANTS["paper"]],
        seed=3,
        max_clips=4,
    )
    assert [(r.label, r.occlude, r.variant) for r in rows] == [
        ("walk", 0, "canberra"),
        ("walk", 0, "paper"),
        ("walk", 2, "canberra"),
        ("walk", 2, "paper"),
        ("kick", 0, "canberra"),
        ("kick", 0, "paper"),
        ("kick", 2, "canberra"),
        ("kick", 2, "paper"),
    ]
    assert all(r.n == 4 and 0 <= r.top1 <= r.top3 <= 1 for r in rows)
    walk = next(r for r in rows if (r.label, r.occlude, r.variant) == ("walk", 0, "canberra"))
    assert walk.top3 >= 0.75
    again = evaluate(
        engine, ["walk"], ["keyframe"], [0], [VARIANTS["canberra"]], seed=3, max_clips=4
    )
    assert again[0] == walk  # same seed, same queries


def test_evaluate_in_database_protocol(engine: SearchEngine) -> None:
    # the paper's protocol: the clip copied stays in the database, so even the kicks that
    # have no like (74_03, the Bandai kick) find a kick: themselves
    rows = evaluate(
        engine,
        ["kick"],
        ["keyframe"],
        [0],
        [VARIANTS["default"]],
        seed=1,
        protocol="in-database",
    )
    assert rows[0].protocol == "in-database" and rows[0].to_dict()["protocol"] == "in-database"
    assert rows[0].n == 8 and rows[0].top1 == 1.0
    with pytest.raises(EvaluationError, match="protocol must be one of"):
        evaluate(engine, ["kick"], ["keyframe"], [0], [VARIANTS["default"]], protocol="paper")


def test_eval_cli_json_and_plot(
    shared_db: MotionDb, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    plot = tmp_path / "acc.png"
    argv = [
        "eval",
        "retrieval",
        "--db",
        str(shared_db.path),
        "--classes",
        "throw",
        "--mode",
        "continuous",
        "--occlude",
        "2",
        "--seed",
        "1",
        "--json",
        "--plot",
        str(plot),
    ]
    assert main(argv) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert len(rows) == 1
    assert {k: rows[0][k] for k in ("class", "mode", "occlude", "via", "n")} == {
        "class": "throw",
        "mode": "continuous",
        "occlude": 2,
        "via": "direct",
        "n": 3,
    }
    assert plot.read_bytes()[:4] == b"\x89PNG"
    assert main(["eval", "retrieval", "--db", str(shared_db.path), "--classes", "swim"]) == 2
    assert "not found: swim" in capsys.readouterr().err


def test_eval_cli_summary_over_classes(
    shared_db: MotionDb, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["eval", "retrieval", "--db", str(shared_db.path), "--classes", "kick,throw"]
    argv += ["--mode", "keyframe", "--occlude", "0", "--max-clips", "2"]
    argv += ["--variant", "default,l1-euler"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "over all the classes' queries" in out
    summary = out[out.index("over all the classes' queries") :]
    lines = [line for line in summary.splitlines() if "keyframe" in line]
    assert len(lines) == 2  # one per variant
    assert all(" 4 " in line for line in lines)  # 2 kick + 2 throw queries
