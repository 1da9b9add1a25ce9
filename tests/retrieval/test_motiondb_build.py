"""The motion database: what a build of the shared data holds, add/remove, safety, CLI."""

from __future__ import annotations

import json
import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from puppetcap.cli import main
from puppetcap.formats.io import load_motion
from puppetcap.motiondb.build import BuildReport, add_files, build_database, motion_angles
from puppetcap.motiondb.classes import classify, read_labels_csv
from puppetcap.motiondb.errors import LabelError, MotionDbError
from puppetcap.motiondb.index import (
    affected_joints,
    candidate_mask,
    joint_spread,
    judged_joints,
    moved_joints,
)
from puppetcap.motiondb.storage import MotionDb, NewMotion, remove_motions, write_db
from puppetcap.rig import load_rig


def test_shared_build_holds_every_file_with_labels(
    shared_build: BuildReport, shared_db: MotionDb, data_dir: Path
) -> None:
    n_files = (
        len(list((data_dir / "cmu" / "bvh").glob("*.bvh")))
        + len(list((data_dir / "cmu" / "asfamc").glob("*.amc")))
        + len(list((data_dir / "bandai").rglob("*.bvh")))
    )
    assert shared_build.skipped == ()
    assert len(shared_db.records) == n_files == shared_build.added
    assert shared_db.fps == 30.0
    assert shared_db.joint_names == load_rig("humanoid-10").names
    by_trial = {r.trial: r for r in shared_db.records}
    assert by_trial["10_01"].description == "soccer - kick ball"
    assert by_trial["10_01"].label == "kick"
    assert by_trial["10_04"].label == "walk"
    assert by_trial["143_20"].label == "throw"
    assert by_trial["79_92"].label == "throw"  # frisbee
    assert by_trial["60_03"].label == "dance"
    bandai = by_trial["dataset-1_walk-back_happy_001"]
    assert (bandai.description, bandai.label) == ("walk-back (happy)", "walk")
    assert by_trial["dataset-1_dash_normal_001"].label == "run"
    # AMC and BVH of trial 01_01 are both present, from their own files
    sources = {Path(r.source).suffix for r in shared_db.records if r.trial == "01_01"}
    assert sources == {".bvh", ".amc"}
    classes = shared_db.summary()["classes"]
    assert isinstance(classes, dict)
    assert classes["kick"] >= 7 and classes["walk"] >= 70 and classes["throw"] == 3


def test_frames_are_the_rig_angles_at_30_fps(shared_db: MotionDb, data_dir: Path) -> None:
    record = next(r for r in shared_db.records if r.trial == "10_04")
    motion = load_motion(data_dir / "cmu" / "bvh" / "10_04.bvh")
    # 120 fps file without its reference first frame, resampled to 30 fps
    expected_frames = int(np.floor((motion.n_frames - 2) / motion.fps * 30 + 1e-9)) + 1
    assert record.n_frames == expected_frames
    assert record.source_fps == pytest.approx(120.0, rel=1e-3)
    stored = shared_db.angles(record.id)
    assert stored.dtype == np.float32 and stored.shape == (expected_frames, 10, 3)
    again = motion_angles(load_rig("humanoid-10"), motion, 30.0)
    wrapped = (again + np.pi) % (2 * np.pi) - np.pi
    assert np.allclose(stored, wrapped, atol=1e-5)
    # the reference T-pose is gone: no jump between the first two stored frames
    assert np.degrees(np.abs(stored[1, 1:] - stored[0, 1:])).max() < 20


def test_affected_joint_index_from_stored_ranges(shared_db: MotionDb) -> None:
    rows = {r.trial: k for k, r in enumerate(shared_db.records)}
    names = shared_db.joint_names
    walk = affected_joints(shared_db.ranges[[rows["10_04"]]])[0]
    assert walk[names.index("thigh_l")] and walk[names.index("shin_r")]
    assert not walk[0]  # the root is never indexed
    # the rule changes without re-reading files: a huge threshold leaves nothing affected
    assert not affected_joints(shared_db.ranges, threshold=np.pi * 2).any()
    spread = joint_spread(shared_db.ranges)
    assert spread.shape == (len(shared_db.records), 10) and np.all(spread >= 0)
    legs = np.zeros(10, dtype=bool)
    legs[[names.index(n) for n in ("thigh_l", "shin_l", "thigh_r", "shin_r")]] = True
    mask = candidate_mask(affected_joints(shared_db.ranges), legs)
    assert mask[rows["10_04"]] and 0 < mask.sum() < len(mask)


def _copy_small(tmp_path: Path, data_dir: Path) -> Path:
    src = tmp_path / "src"
    src.mkdir()
    for name in ("10_04.bvh", "35_05.bvh", "10_01.bvh"):
        shutil.copy(data_dir / "cmu" / "bvh" / name, src / name)
    return src


def test_add_and_remove_without_rebuild(tmp_path: Path, data_dir: Path) -> None:
    src = _copy_small(tmp_path, data_dir)
    db_path = tmp_path / "small.db"
    report = build_database([src / "10_04.bvh", src / "35_05.bvh"], db_path)
    assert report.added == 2
    before = MotionDb(db_path)
    kept = np.array(before.angles(before.records[1].id))
    added = add_files(db_path, [src / "10_01.bvh"])
    assert added.added == 1
    after = MotionDb(db_path)
    assert [r.trial for r in after.records] == ["10_04", "35_05", "10_01"]
    assert after.records[2].id == 3
    removed = remove_motions(db_path, [1])
    assert [r.trial for r in removed] == ["10_04"]
    final = MotionDb(db_path)
    assert [r.id for r in final.records] == [2, 3]
    assert np.array_equal(final.angles(2), kept)  # compacted, same values
    assert final.records[0].frame_offset == 0
    assert len(list(db_path.glob("gen-*"))) == 1  # old generations cleaned up
    with pytest.raises(MotionDbError, match="no motion with id 99"):
        remove_motions(db_path, [99])


def test_interrupted_build_keeps_previous_database(tmp_path: Path, data_dir: Path) -> None:
    src = _copy_small(tmp_path, data_dir)
    db_path = tmp_path / "safe.db"
    build_database([src / "10_04.bvh"], db_path)
    summary = MotionDb(db_path).summary()

    def failing() -> Iterator[NewMotion]:
        angles = np.zeros((40, 10, 3))
        yield NewMotion("a.bvh", "a", "walk", "walk", 30.0, angles)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_db(
            db_path,
            failing(),
            rig="humanoid-10",
            joint_names=[f"j{i}" for i in range(10)],
            euler_order="YXZ",
            fps=30.0,
        )
    assert MotionDb(db_path).summary() == summary
    assert len(list(db_path.glob("gen-*"))) == 1
    # a fresh path that is interrupted leaves nothing behind
    fresh = tmp_path / "fresh.db"
    with pytest.raises(KeyboardInterrupt):
        write_db(
            fresh,
            failing(),
            rig="humanoid-10",
            joint_names=[f"j{i}" for i in range(10)],
            euler_order="YXZ",
            fps=30.0,
        )
    assert not fresh.exists()
    assert not list(tmp_path.glob(".fresh.db.*"))


def test_cli_build_reports_skipped_files_and_info(
    tmp_path: Path, data_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = _copy_small(tmp_path, data_dir)
    (src / "broken.bvh").write_text("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 zz\n")
    labels = tmp_path / "labels.csv"
    labels.write_text("trial,description,class\n10_04,my own walk,stroll\n")
    db_path = tmp_path / "cli.db"
    assert main(["db", "build", str(src), "-o", str(db_path), "--labels", str(labels)]) == 0
    captured = capsys.readouterr()
    assert "stored 3 motions" in captured.out and "skipped 1 file(s)" in captured.out
    assert "broken.bvh: line 4:" in captured.err
    assert main(["db", "info", str(db_path), "--json", "--motions"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["motions"] == 3 and info["skipped_at_build"] == 1
    own = next(m for m in info["motion_list"] if m["trial"] == "10_04")
    assert (own["description"], own["class"]) == ("my own walk", "stroll")
    # only broken input: one clear line, exit 2
    only_bad = tmp_path / "bad"
    only_bad.mkdir()
    shutil.move(src / "broken.bvh", only_bad / "broken.bvh")
    assert main(["db", "build", str(only_bad), "-o", str(tmp_path / "none.db")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no motion could be read from 1 file(s)" in err[0]
    assert "broken.bvh: line 4:" in err[0] and not (tmp_path / "none.db").exists()
    assert main(["db", "info", str(tmp_path / "nowhere")]) == 2
    assert "no motion database here" in capsys.readouterr().err


def test_labels_csv_and_classes(tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("name,text\nx,y\n")
    with pytest.raises(LabelError, match=r"bad\.csv:1: header row with a 'trial' column"):
        read_labels_csv(bad)
    empty_trial = tmp_path / "empty.csv"
    empty_trial.write_text("trial,description\n,walk\n")
    with pytest.raises(LabelError, match=r"empty\.csv:2: a trial id expected"):
        read_labels_csv(empty_trial)
    assert classify("soccer - kick ball") == "kick"
    assert classify("Catch And Throw") == "throw"
    assert classify("playground - forward jumps, turn around") == "jump"
    assert classify("salsa dance") == "dance"
    assert classify("washing") == "other"


def test_joints_a_query_rarely_shows_are_not_judged_still() -> None:
    """A raised arm the tracker lost in most key poses counts neither as moved nor as still."""
    n_frames, n_joints = 5, 4
    known = np.ones((n_frames, n_joints), dtype=bool)
    known[:3, 2] = False  # joint 2 known in 2 of 5 frames
    known[:, 3] = False
    known[4, 3] = True  # joint 3 known once
    angles = np.zeros((n_frames, n_joints, 3))
    angles[:, 1, 0] = np.radians(np.linspace(0.0, 60.0, n_frames))  # joint 1 moves
    moved = moved_joints(angles, known)
    assert moved.tolist() == [False, True, False, False]
    judged = judged_joints(known, moved)
    assert judged.tolist() == [True, True, False, False]
    # a motion moving joints 1 and 2 (Jaccard 1/2 with moved {1}) and one moving 1 only
    affected = np.array([[False, True, True, False], [False, True, False, False]])
    assert candidate_mask(affected, moved, 0.6).tolist() == [False, True]
    # with joint 2 unjudged both motions fully agree with the query
    assert candidate_mask(affected, moved, 0.6, judged=judged).tolist() == [True, True]
    # seen in 3 of 5 frames and still: judged still, so the first motion is out again
    known[2, 2] = True
    judged = judged_joints(known, moved)
    assert candidate_mask(affected, moved, 0.6, judged=judged).tolist() == [False, True]


def test_a_few_frames_of_tracker_noise_do_not_make_a_held_joint_moved() -> None:
    """Continuous input: the spread between the 5th and 95th percentile, as the database's,
    ignores a 4-frame flip in 120 frames that the minimum-to-maximum spread takes for a move;
    a real movement counts either way."""
    n_frames = 120
    angles = np.zeros((n_frames, 3, 3))
    angles[50:54, 1, 1] = np.radians(40.0)  # joint 1 held, flipped for 4 frames
    angles[:, 2, 0] = np.radians(30.0) * np.sin(np.linspace(0.0, 4.0 * np.pi, n_frames))
    known = np.ones((n_frames, 3), dtype=bool)
    assert moved_joints(angles, known).tolist() == [False, True, True]
    assert moved_joints(angles, known, percentile=5.0).tolist() == [False, False, True]
    # the same spike as 1 of 5 key poses is the pose, so key poses keep minimum to maximum
    keys = angles[[0, 25, 52, 80, 110]]
    assert moved_joints(keys, known[:5]).tolist() == [False, True, True]
