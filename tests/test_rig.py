"""Rig files: built-ins, validation messages, save/load, rig forward kinematics."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from puppetcap.cli import main
from puppetcap.rig import (
    builtin_rig_names,
    forward_kinematics,
    joint_angles_from_rotations,
    joint_rotations_from_angles,
    joint_rotations_from_poses,
    load_rig,
    rest_pose,
    save_rig,
)
from puppetcap.rig.errors import RigError
from puppetcap.rig.kinematics import constrain_rotations, hinge_angle, segment_points
from puppetcap.rig.model import rig_to_dict
from puppetcap.skeleton.rotations import matrix_angle, matrix_from_quaternion, random_quaternions


def test_builtin_rigs_load_and_humanoid_has_the_papers_ten_segments() -> None:
    assert {"humanoid-10", "lamp-4"} <= set(builtin_rig_names())
    rig = load_rig("humanoid-10")
    assert rig.names == (
        "pelvis", "chest", "upper_arm_l", "forearm_l", "upper_arm_r", "forearm_r",
        "thigh_l", "shin_l", "thigh_r", "shin_r",
    )  # fmt: skip
    assert [s.dof for s in rig.segments] == [6, 3, 3, 1, 3, 1, 3, 1, 3, 1]
    assert len(set(rig.marker_ids)) == 10
    assert np.all(rig.parents[1:] < np.arange(1, 10))
    joints, ends = segment_points(rig, rest_pose(rig))
    points = np.concatenate([joints, ends])
    height = points[:, 1].max() - points[:, 1].min()
    span = points[:, 0].max() - points[:, 0].min()
    assert 0.2 < height < 0.4, height  # a ~30 cm puppet
    assert 0.2 < span < 0.4, span  # T-pose arm span
    assert all(0.015 <= s.marker_size <= 0.035 for s in rig.segments)
    # every marker sits on the front of its segment, facing forward (+z)
    assert np.all(rig.segment_from_marker[:, 2, 3] > 0)


def test_lamp_rig_is_not_a_humanoid() -> None:
    lamp = load_rig("lamp-4")
    assert lamp.marker_dictionary == "apriltag_36h11"
    assert [s.dof for s in lamp.segments] == [6, 3, 1, 3]
    # the shade's marker is turned to face up
    assert np.allclose(lamp.segments[3].segment_from_marker[:3, 2], [0, 1, 0])


def _write(tmp_path: Path, data: dict, name: str = "my.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (
            lambda d: d["segments"][3]["marker"].__setitem__("size", -2),
            "segments[3].marker.size: expected a positive number in metres, found -2",
        ),
        (
            lambda d: d["segments"][2].__setitem__("parent", "nope"),
            "segments[2].parent: expected the name of an earlier segment",
        ),
        (
            lambda d: d["segments"][5]["joint"].__setitem__("dof", 2),
            "segments[5].joint.dof: expected 1 or 3, found 2",
        ),
        (
            lambda d: d["segments"][5]["joint"].pop("axis"),
            "segments[5].joint.axis: expected a list of 3 numbers, found None",
        ),
        (
            lambda d: d["segments"][4]["marker"].__setitem__("id", 2),
            "segments[4].marker.id: expected an id not used by segment 'upper_arm_l', found 2",
        ),
        (
            lambda d: d.__setitem__("marker_dictionary", "qr"),
            "marker_dictionary: expected one of 4x4_50",
        ),
        (
            lambda d: d["segments"][1].__setitem__("length", "long"),
            "segments[1].length: expected a positive number in metres, found 'long'",
        ),
        (
            lambda d: d["segments"][7]["joint"].__setitem__("limits_deg", [10, 5]),
            "segments[7].joint.limits_deg: expected lo <= hi",
        ),
    ],
)
def test_bad_rig_fields_are_named(tmp_path: Path, edit, message: str) -> None:
    data = rig_to_dict(load_rig("humanoid-10"))
    edit(data)
    path = _write(tmp_path, data)
    with pytest.raises(RigError) as info:
        load_rig(path)
    assert str(info.value).startswith(f"{path}: {message}"), str(info.value)


def test_bad_yaml_and_unknown_name(tmp_path: Path) -> None:
    path = tmp_path / "broken.yaml"
    path.write_text("name: x\nsegments: [\n", encoding="utf-8")
    with pytest.raises(RigError, match=r"broken\.yaml:\d+: not valid YAML"):
        load_rig(path)
    with pytest.raises(RigError, match="unknown rig 'humanoid-11'"):
        load_rig("humanoid-11")


def test_rig_error_through_cli_is_one_line_exit_2(tmp_path: Path, capsys) -> None:
    data = rig_to_dict(load_rig("humanoid-10"))
    data["segments"][3]["marker"]["size"] = -2
    rig_path = _write(tmp_path, data)
    track = tmp_path / "t.json"
    track.write_text('{"format": "puppetcap-track", "version": 1, "rig": "x", "fps": 30,'
                     ' "frames": []}', encoding="utf-8")  # fmt: skip
    code = main(
        ["rig", "calibrate", str(track), "--rig", str(rig_path), "-o", str(tmp_path / "o.yaml")]
    )
    err = capsys.readouterr().err
    assert code == 2
    assert err.strip() == (
        f"{rig_path}: segments[3].marker.size: expected a positive number in metres, found -2"
    )


def test_save_and_load_round_trip(tmp_path: Path) -> None:
    for name in builtin_rig_names():
        rig = load_rig(name)
        path = tmp_path / f"{name}.yaml"
        save_rig(rig, path)
        again = load_rig(path)
        assert again.names == rig.names
        assert again.marker_dictionary == rig.marker_dictionary
        for a, b in zip(rig.segments, again.segments, strict=True):
            assert a.parent == b.parent and a.dof == b.dof and a.marker_id == b.marker_id
            assert np.allclose(a.position, b.position) and np.isclose(a.length, b.length)
            assert np.allclose(a.segment_from_marker, b.segment_from_marker)
            assert np.allclose(a.axis, b.axis)
            assert (a.limits is None) == (b.limits is None)
            if a.limits is not None:
                assert np.allclose(a.limits, b.limits)


def test_forward_kinematics_round_trips_joint_rotations() -> None:
    rng = np.random.default_rng(3)
    for name in builtin_rig_names():
        rig = load_rig(name)
        n = rig.n_segments
        rot = matrix_from_quaternion(random_quaternions(50 * n, rng)).reshape(50, n, 3, 3)
        rot = constrain_rotations(rig, rot, clamp=False)
        root = rng.normal(size=(50, 3))
        poses = forward_kinematics(rig, rot, root)
        assert np.allclose(joint_rotations_from_poses(rig, poses), rot, atol=1e-12)
        assert np.allclose(poses[:, 0, :3, 3], root)
        # joint positions follow the parent's frame: p_child = p_parent + R_parent @ offset
        for s, seg in enumerate(rig.segments[1:], start=1):
            p = seg.parent
            expected = poses[:, p, :3, 3] + np.einsum(
                "fij,j->fi", poses[:, p, :3, :3], seg.position
            )
            assert np.allclose(poses[:, s, :3, 3], expected)
        angles = joint_angles_from_rotations(rig, rot)
        back = joint_rotations_from_angles(rig, angles)
        assert np.max(matrix_angle(back, rot)) < 1e-6
        for s, seg in enumerate(rig.segments):
            if seg.dof == 1:
                assert np.all(angles[:, s, 1:] == 0)
                assert np.allclose(angles[:, s, 0], hinge_angle(rig, s, rot[:, s]))


def test_rest_pose_is_identity_joints_and_t_pose() -> None:
    rig = load_rig("humanoid-10")
    rest = rest_pose(rig)
    assert np.allclose(rest[:, :3, :3], np.eye(3))
    joints, ends = segment_points(rig, rest)
    # left hand end is at +x, right at -x, feet below the pelvis
    assert ends[rig.index("forearm_l"), 0] > 0.1 and ends[rig.index("forearm_r"), 0] < -0.1
    assert ends[rig.index("shin_l"), 1] < joints[0, 1] - 0.1


def test_rig_show_draws_a_png(tmp_path: Path) -> None:
    for name in builtin_rig_names():
        out = tmp_path / f"{name}.png"
        assert main(["rig", "show", name, "-o", str(out)]) == 0
        assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 5000
