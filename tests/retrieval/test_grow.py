"""Databases grown from real clips: mirror images, re-timing, labels, sizes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from puppetcap.cli import main
from puppetcap.motiondb.classes import label_for
from puppetcap.motiondb.errors import ShardError
from puppetcap.motiondb.grow import grow_database, grow_sharded_database, mirror_angles, retime
from puppetcap.motiondb.shards import verify_shard
from puppetcap.motiondb.storage import MotionDb, NewMotion, write_db
from puppetcap.rig import load_rig
from puppetcap.rig.kinematics import forward_kinematics, joint_rotations_from_angles, segment_points


def _bone_ends(angles: np.ndarray) -> np.ndarray:
    rig = load_rig("humanoid-10")
    poses = forward_kinematics(rig, joint_rotations_from_angles(rig, angles), np.zeros(3))
    return segment_points(rig, poses)[1]


def test_mirrored_angles_pose_the_mirror_image(shared_db: MotionDb) -> None:
    rig = load_rig(shared_db.rig)
    record = next(r for r in shared_db.records if r.label == "raise-left")
    angles = np.asarray(shared_db.angles(record.id), dtype=np.float64)[::10]
    mirrored = mirror_angles(rig, angles)
    ends, mirrored_ends = _bone_ends(angles), _bone_ends(mirrored)
    swap = [
        rig.names.index(n.replace("_l", "_R").replace("_r", "_l").replace("_R", "_r"))
        for n in rig.names
    ]
    expected = ends[:, swap] * np.array([-1.0, 1.0, 1.0])
    np.testing.assert_allclose(mirrored_ends, expected, atol=1e-9)
    np.testing.assert_allclose(mirror_angles(rig, mirrored), angles, atol=1e-12)
    # a raised left hand is higher than the right one; mirrored, the right one is
    hand_l, hand_r = rig.names.index("forearm_l"), rig.names.index("forearm_r")
    top = int(np.argmax(ends[:, hand_l, 1]))
    assert ends[top, hand_l, 1] > ends[top, hand_r, 1] + 0.02
    assert mirrored_ends[top, hand_r, 1] > mirrored_ends[top, hand_l, 1] + 0.02


def test_retime_speeds_up_and_keeps_the_ends() -> None:
    t = np.linspace(0.0, 3.0, 91)
    angles = np.zeros((91, 10, 3))
    angles[:, 2, 0] = np.sin(t)
    faster = retime(angles, 1.25, 0.0)
    assert faster.shape[0] == 73
    np.testing.assert_allclose(faster[[0, -1], 2, 0], angles[[0, -1], 2, 0], atol=1e-12)
    np.testing.assert_allclose(faster[:, 2, 0], np.sin(np.linspace(0.0, 3.0, 73)), atol=2e-4)
    warped = retime(angles, 1.0 / 0.9, 0.25)
    assert np.all(np.diff(warped[:, 2, 0][:30]) > 0)  # still monotone where sin rises
    # angles across the wrap are interpolated the short way round
    wrap = np.zeros((3, 10, 3))
    wrap[:, 1, 0] = [3.1, -3.1, 3.1]
    assert np.all(np.abs(retime(wrap, 0.5, 0.0)[:, 1, 0]) > 3.0)


def test_a_grown_database_reaches_its_size_from_real_clips(
    shared_db: MotionDb, tmp_path: Path
) -> None:
    picked = [r for r in shared_db.records if r.label == "raise-left"][:3]
    picked += [r for r in shared_db.records if r.trial == "10_04"]
    source_path = write_db(
        tmp_path / "source",
        (
            NewMotion(
                r.source, r.trial, r.description, r.label, r.source_fps, shared_db.angles(r.id)
            )
            for r in picked
        ),
        rig=shared_db.rig,
        joint_names=shared_db.joint_names,
        euler_order=shared_db.euler_order,
        fps=shared_db.fps,
    )
    source = MotionDb(source_path)
    target = source.total_frames * 4
    grown = MotionDb(grow_database(source_path, tmp_path / "grown", target, seed=1))
    longest = max(r.n_frames for r in source.records)
    assert target <= grown.total_frames < target + 1.25 * longest + 2
    copies = [r for r in grown.records if "~g" in r.trial]
    assert len(copies) == len(grown.records) - len(source.records)
    assert len({r.trial for r in copies}) == len(copies)
    assert all("[grown:" in r.description for r in copies)
    by_trial = {r.trial: r for r in source.records}
    swapped = 0
    for r in copies:
        original = by_trial[r.trial.split("~g")[0]]
        assert r.n_frames != original.n_frames or not np.array_equal(
            grown.angles(r.id), source.angles(original.id)
        )
        if original.label == "raise-left":
            # mirrored copies of a sided class change side; the others keep it
            assert r.label == ("raise-right" if "mirrored" in r.description else "raise-left")
            swapped += r.label == "raise-right"
    assert swapped > 0
    assert label_for("dataset-2_raise-up-right-hand_active_001", {})[1].label == "raise-right"


def test_growing_straight_into_shards_equals_growing_whole(
    shared_db: MotionDb, tmp_path: Path
) -> None:
    picked = [r for r in shared_db.records if r.label in ("raise-left", "walk")][:12]
    source_path = write_db(
        tmp_path / "source",
        (
            NewMotion(
                r.source, r.trial, r.description, r.label, r.source_fps, shared_db.angles(r.id)
            )
            for r in picked
        ),
        rig=shared_db.rig,
        joint_names=shared_db.joint_names,
        euler_order=shared_db.euler_order,
        fps=shared_db.fps,
    )
    target = MotionDb(source_path).total_frames * 3
    whole = MotionDb(grow_database(source_path, tmp_path / "whole", target, seed=2))
    sharded = grow_sharded_database(source_path, tmp_path / "sharded", target, 3, seed=2)
    catalog = sharded.catalog()
    by_id = {r.id: r for r in catalog.records}
    assert sorted(by_id) == [r.id for r in whole.records]
    for k, r in enumerate(whole.records):
        got = by_id[r.id]
        assert (got.trial, got.label, got.n_frames) == (r.trial, r.label, r.n_frames)
        np.testing.assert_array_equal(catalog.angles(r.id), whole.angles(r.id))
        np.testing.assert_array_equal(catalog.ranges[catalog._row_of[r.id]], whole.ranges[k])
    frames = [s.frames for s in sharded.shards]
    assert sum(frames) == whole.total_frames
    assert max(frames) - min(frames) <= max(r.n_frames for r in whole.records)
    assert sharded.manifest.next_id == len(whole.records) + 1
    for info in sharded.shards:
        verify_shard(sharded.path, info)
    # more shards than motions: refused, nothing left behind
    with pytest.raises(ShardError, match="would be empty"):
        grow_sharded_database(source_path, tmp_path / "too-many", 10, 5)
    assert not (tmp_path / "too-many").exists()
    assert not list(tmp_path.glob(".too-many*"))


def test_db_grow_shards_on_the_command_line(
    shared_db: MotionDb, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    picked = [r for r in shared_db.records if r.label == "wave-left"][:4]
    source = write_db(
        tmp_path / "source",
        (
            NewMotion(
                r.source, r.trial, r.description, r.label, r.source_fps, shared_db.angles(r.id)
            )
            for r in picked
        ),
        rig=shared_db.rig,
        joint_names=shared_db.joint_names,
        euler_order=shared_db.euler_order,
        fps=shared_db.fps,
    )
    out = tmp_path / "grown.shards"
    args = ["db", "grow", str(source), "--frames", "3000", "-o", str(out), "--shards", "2"]
    assert main(args) == 0
    assert "grew" in capsys.readouterr().out
    assert main(["db", "info", str(out), "--verify", "--json"]) == 0
    assert '"verified": true' in capsys.readouterr().out
    # into a directory that holds something: refused in one line, nothing overwritten
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert "not empty" in err and "\n" not in err
    assert main([*args[:-1], "0", "-o", str(tmp_path / "none")]) == 2
    assert "shard count >= 1 expected" in capsys.readouterr().err
