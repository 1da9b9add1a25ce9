"""ASF/AMC reader: the real CMU files, hand-checked small skeletons, and bad input."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from puppetcap.cli import main
from puppetcap.errors import PuppetcapError
from puppetcap.formats.asfamc import read_amc, read_asf
from puppetcap.formats.asfamc_motion import amc_to_motion, asf_to_skeleton, load_amc
from puppetcap.formats.errors import AsfAmcParseError
from puppetcap.skeleton import end_site_positions, forward_kinematics, rest_motion

DEG = math.pi / 180


# --------------------------------------------------------------------------- real files


def test_real_asf_fields_match_the_text(data_dir: Path) -> None:
    path = data_dir / "cmu" / "asfamc" / "01.asf"
    asf = read_asf(path)
    text = path.read_text()
    assert asf.version == "1.10"
    assert asf.units.length == 0.45
    assert asf.units.angle == "deg"
    assert asf.units.metres_per_unit == pytest.approx((1 / 0.45) * 0.0254)
    assert asf.root.order == ("TX", "TY", "TZ", "RX", "RY", "RZ")
    assert asf.root.axis == "XYZ"
    names_in_text = re.findall(r"^\s*name\s+(\S+)", text, flags=re.M)
    assert list(asf.bones) == names_in_text
    assert len(asf.bones) == 30
    femur = asf.bones["lfemur"]
    assert femur.id == 2
    np.testing.assert_allclose(femur.direction, [0.34202, -0.939693, 0])
    assert femur.length == 7.1578
    np.testing.assert_allclose(femur.axis, [0, 0, 20 * DEG])
    assert femur.dof == ("rx", "ry", "rz")
    np.testing.assert_allclose(femur.limits, np.array([[-160, 20], [-70, 70], [-60, 70]]) * DEG)
    foot = asf.bones["lfoot"]
    assert foot.dof == ("rx", "rz")
    assert foot.limits.shape == (2, 2)
    assert asf.bones["lhipjoint"].dof == ()
    assert asf.children["root"] == ("lhipjoint", "rhipjoint", "lowerback")
    assert asf.children["thorax"] == ("lowerneck", "lclavicle", "rclavicle")
    assert asf.joint_names[0] == "root"
    assert len(asf.joint_names) == 31


def test_real_amc_values_match_the_text(data_dir: Path) -> None:
    asf = read_asf(data_dir / "cmu" / "asfamc" / "01.asf")
    path = data_dir / "cmu" / "asfamc" / "01_01.amc"
    amc = read_amc(path, asf)
    text = path.read_text()
    frame_lines = re.findall(r"^(\d+)\s*$", text, flags=re.M)
    assert amc.n_frames == len(frame_lines) == 2751
    np.testing.assert_array_equal(amc.frame_numbers, np.arange(1, 2752))
    assert amc.fully_specified
    assert amc.angle_unit == "deg"
    assert set(amc.channels) == {"root"} | {n for n, b in asf.bones.items() if b.dof}
    # Spot-check lines of the last frame against the text.
    last = text[text.rindex("\n2751") :]
    root = [float(v) for v in re.search(r"^root (.*)$", last, flags=re.M).group(1).split()]
    np.testing.assert_allclose(amc.channels["root"][-1, :3], root[:3])
    np.testing.assert_allclose(amc.channels["root"][-1, 3:], np.array(root[3:]) * DEG)
    foot = [float(v) for v in re.search(r"^rfoot (.*)$", last, flags=re.M).group(1).split()]
    np.testing.assert_allclose(amc.channels["rfoot"][-1], np.array(foot) * DEG)


def test_rest_pose_puts_each_bone_end_at_the_sum_of_bone_vectors(data_dir: Path) -> None:
    asf = read_asf(data_dir / "cmu" / "asfamc" / "01.asf")
    skeleton = asf_to_skeleton(asf)
    motion = rest_motion(skeleton)
    pose = forward_kinematics(motion)
    ends = end_site_positions(motion, pose)
    parent_of = asf.parent_of
    for j, name in enumerate(skeleton.names):
        # The start of a bone is the sum of its ancestors' direction * length.
        start = np.zeros(3)
        walk = name
        while walk != "root":
            walk = parent_of[walk]
            if walk != "root":
                start += asf.bones[walk].direction * asf.bones[walk].length
        np.testing.assert_allclose(pose.positions[0, j], start, atol=1e-9)
        if j in ends:
            np.testing.assert_allclose(ends[j][0], start + asf.bones[name].vector, atol=1e-9)
    assert sorted(skeleton.names[j] for j in ends) == sorted(
        ["ltoes", "rtoes", "head", "lfingers", "lthumb", "rfingers", "rthumb"]
    )


def test_soccer_kick_loads_and_keeps_bone_lengths(data_dir: Path) -> None:
    directory = data_dir / "cmu" / "asfamc"
    motion = load_amc(directory / "11_01.amc", directory / "11.asf")
    assert motion.name == "11_01"
    assert motion.fps == 120.0
    pose = forward_kinematics(motion)
    assert np.all(np.isfinite(pose.positions))
    parents = motion.skeleton.parents
    bone = np.linalg.norm(pose.positions[:, 1:] - pose.positions[:, parents[1:]], axis=-1)
    rest = np.linalg.norm(motion.skeleton.offsets[1:], axis=-1)
    np.testing.assert_allclose(bone, np.broadcast_to(rest, bone.shape), atol=1e-9)
    # The subject kicks: a foot moves (in metres) by more than half a metre.
    foot = motion.skeleton.index("rfoot")
    travel = np.ptp(pose.positions[:, foot], axis=0).max() * motion.skeleton.metres_per_unit
    assert travel > 0.5


# --------------------------------------------------------------------------- hand-checked

ASF_TEMPLATE = """\
# a two-bone arm
:version 1.10
:name test
:units
  mass 1.0
  length {length}
  angle {angle}
:documentation
  anything (even numbers 1 2 3) is ignored here
  :-) and so is a line that starts with a colon but no keyword
:root
  order {root_order}
  axis XYZ
  position {position}
  orientation {orientation}
:bonedata
  begin
    id 1
    name upper
    direction 1 0 0
    length 2
    axis {upper_axis} XYZ
    dof {upper_dof}
    limits {upper_limits}
  end
  begin
    id 2
    name lower
    direction 1 0 0
    length 1
    axis 0 0 0 XYZ
  end
:hierarchy
  begin
    root upper
    upper lower
  end
"""


def _write_arm(
    tmp_path: Path,
    *,
    angle: str = "deg",
    length: str = "1.0",
    root_order: str = "TX TY TZ RX RY RZ",
    position: str = "0 0 0",
    orientation: str = "0 0 0",
    upper_axis: str = "0 0 0",
    upper_dof: str = "rx ry rz",
    upper_limits: str = "(-180 180) (-180 180) (-180 180)",
) -> Path:
    path = tmp_path / "arm.asf"
    path.write_text(
        ASF_TEMPLATE.format(
            angle=angle,
            length=length,
            root_order=root_order,
            position=position,
            orientation=orientation,
            upper_axis=upper_axis,
            upper_dof=upper_dof,
            upper_limits=upper_limits,
        )
    )
    return path


def _write_amc(tmp_path: Path, body: str, name: str = "arm.amc") -> Path:
    path = tmp_path / name
    path.write_text(body)
    return path


def _arm_ends(asf_path: Path, amc_path: Path) -> np.ndarray:
    """Joint positions plus the lower bone's tip, shape (n_frames, 4, 3)."""
    motion = load_amc(amc_path, asf_path)
    pose = forward_kinematics(motion)
    tip = end_site_positions(motion, pose)[2]
    return np.concatenate([pose.positions, tip[:, None]], axis=1)


def test_axis_frame_rotates_the_dof_axes(tmp_path: Path) -> None:
    # The upper bone's axis frame is turned 90 deg about z, so its local x is world y:
    # rx = 90 deg turns the bone (along world +x) about world y, to world -z.
    asf = _write_arm(tmp_path, upper_axis="0 0 90")
    amc = _write_amc(tmp_path, ":FULLY-SPECIFIED\n:DEGREES\n1\nroot 0 0 0 0 0 0\nupper 90 0 0\n")
    points = _arm_ends(asf, amc)[0]
    np.testing.assert_allclose(points[2], [0, 0, -2], atol=1e-12)  # elbow
    np.testing.assert_allclose(points[3], [0, 0, -3], atol=1e-12)  # tip


def test_dof_order_is_the_rotation_order(tmp_path: Path) -> None:
    # "rx rz": first 90 about x (no effect on +x), then 90 about z: bone -> +y.
    # "rz rx": first 90 about z (bone -> +y), then 90 about x: bone -> +z.
    for dof, expected in (("rx rz", [0, 1, 0]), ("rz rx", [0, 0, 1])):
        asf = _write_arm(tmp_path, upper_dof=dof, upper_limits="(-180 180) (-180 180)")
        amc = _write_amc(tmp_path, "1\nupper 90 90\nroot 0 0 0 0 0 0\n")
        tip = _arm_ends(asf, amc)[0, 3]
        np.testing.assert_allclose(tip, np.array(expected) * 3, atol=1e-12)


def test_root_order_gives_value_order_and_rotation_order(tmp_path: Path) -> None:
    # Root rotations about fixed axes in listed order; translations anywhere in the list.
    asf = _write_arm(tmp_path, root_order="RZ TX RX TY TZ")
    amc = _write_amc(tmp_path, "1\nroot 90 5 90 6 7\n")
    points = _arm_ends(asf, amc)[0]
    np.testing.assert_allclose(points[0], [5, 6, 7], atol=1e-12)
    # First 90 about z (+x -> +y), then 90 about x (+y -> +z).
    np.testing.assert_allclose(points[3] - points[0], [0, 0, 3], atol=1e-12)


def test_radians_in_asf_and_amc_keyword_override(tmp_path: Path) -> None:
    (tmp_path / "d").mkdir()
    (tmp_path / "r").mkdir()
    asf_deg = _write_arm(tmp_path / "d")
    amc_deg = _write_amc(tmp_path, "1\nupper 0 0 90\n", "deg.amc")
    asf_rad = _write_arm(
        tmp_path / "r", angle="rad", upper_limits="(-3.2 3.2) (-3.2 3.2) (-3.2 3.2)"
    )
    amc_rad = _write_amc(tmp_path, f"1\nupper 0 0 {math.pi / 2!r}\n", "rad.amc")
    amc_keyword = _write_amc(tmp_path, ":DEGREES\n1\nupper 0 0 90\n", "kw.amc")
    expected = _arm_ends(asf_deg, amc_deg)
    np.testing.assert_allclose(expected[0, 3], [0, 3, 0], atol=1e-12)
    np.testing.assert_allclose(_arm_ends(asf_rad, amc_rad), expected, atol=1e-12)
    np.testing.assert_allclose(_arm_ends(asf_rad, amc_keyword), expected, atol=1e-12)
    assert read_asf(asf_rad).bones["upper"].limits[0, 1] == 3.2
    assert read_asf(asf_deg).bones["upper"].limits[0, 1] == pytest.approx(math.pi)
    radians = _write_amc(tmp_path, ":RADIANS\n1\nupper 0 0 1.5707963267948966\n", "r2.amc")
    np.testing.assert_allclose(_arm_ends(asf_deg, radians), expected, atol=1e-12)


def test_omitted_bones_are_zero_and_bones_come_in_any_order(tmp_path: Path) -> None:
    asf = _write_arm(tmp_path)
    amc = _write_amc(
        tmp_path,
        "# comment\n:FULLY-SPECIFIED\n7\nupper 0 0 90\nroot 1 2 3 0 0 0\n8\nroot 1 2 3 0 0 0\n9\n",
    )
    asf_data = read_asf(asf)
    parsed = read_amc(amc, asf_data)
    np.testing.assert_array_equal(parsed.frame_numbers, [7, 8, 9])
    np.testing.assert_allclose(parsed.channels["upper"][:, 2], [math.pi / 2, 0, 0])
    points = _arm_ends(asf, amc)
    np.testing.assert_allclose(points[0, 3], [1, 5, 3], atol=1e-12)
    np.testing.assert_allclose(points[1, 3], [4, 2, 3], atol=1e-12)
    np.testing.assert_allclose(points[2, 3], [3, 0, 0], atol=1e-12)  # all zero: rest pose


def test_root_position_and_orientation_preset(tmp_path: Path) -> None:
    asf = _write_arm(tmp_path, position="10 0 0", orientation="0 0 90")
    amc = _write_amc(tmp_path, "1\nroot 1 0 0 0 0 0\n")
    points = _arm_ends(asf, amc)[0]
    np.testing.assert_allclose(points[0], [11, 0, 0], atol=1e-12)
    # The bone vectors are in world axes at rest whatever the root's axis frame.
    np.testing.assert_allclose(points[3], [14, 0, 0], atol=1e-12)
    # The root's own rotation is about its (turned) axis frame: rx is about world y.
    amc2 = _write_amc(tmp_path, "1\nroot 0 0 0 90 0 0\n", "turn.amc")
    np.testing.assert_allclose(_arm_ends(asf, amc2)[0, 3], [10, 0, -3], atol=1e-12)


def test_translation_dof_moves_the_bone_in_its_axis_frame(tmp_path: Path) -> None:
    asf = _write_arm(
        tmp_path, upper_axis="0 0 90", upper_dof="tx rz", upper_limits="(-1 1) (-180 180)"
    )
    amc = _write_amc(tmp_path, "1\nupper 0.5 0\n")
    points = _arm_ends(asf, amc)[0]
    # Local x of the upper bone's axis frame is world y.
    np.testing.assert_allclose(points[1], [0, 0.5, 0], atol=1e-12)
    np.testing.assert_allclose(points[3], [3, 0.5, 0], atol=1e-12)


def test_units_give_metres_per_unit(tmp_path: Path) -> None:
    asf = read_asf(_write_arm(tmp_path, length="0.45"))
    assert asf.units.metres_per_unit == pytest.approx(0.0254 / 0.45)
    skeleton = asf_to_skeleton(asf)
    assert skeleton.metres_per_unit == asf.units.metres_per_unit
    motion = amc_to_motion(asf, read_amc(_write_amc(tmp_path, "1\n"), asf), fps=60)
    assert motion.frame_time == pytest.approx(1 / 60)


# --------------------------------------------------------------------------- bad input


def _asf_error(tmp_path: Path, text: str) -> AsfAmcParseError:
    path = tmp_path / "bad.asf"
    path.write_text(text)
    with pytest.raises(AsfAmcParseError) as info:
        read_asf(path)
    return info.value


def _good_asf_text(tmp_path: Path) -> str:
    return _write_arm(tmp_path).read_text()


def _line_of(text: str, fragment: str) -> int:
    return text[: text.index(fragment)].count("\n") + 1


@pytest.mark.parametrize(
    ("old", "new", "token", "words"),
    [
        ("direction 1 0 0\n    length 2", "direction 1 0\n    length 2", "direction", "3 numbers"),
        ("length 2", "length two", "two", "number"),
        ("length 2", "length -2", "-2", ">= 0"),
        ("dof rx ry rz", "dof rx ry qq", "qq", "dofs"),
        ("dof rx ry rz", "dof rx l rz", "l", "not supported"),
        ("(-180 180) (-180 180) (-180 180)", "(-180 180) (-180 180)", "limits", "6 limit"),
        ("(-180 180) (-180 180) (-180 180)", "(180 -180) (0 0) (0 0)", "limits", "min <= max"),
        ("axis 0 0 0 XYZ\n  end", "axis 0 0 0 XYW\n  end", "XYW", "rotation order"),
        ("angle deg", "angle grad", "grad", "'deg' or 'rad'"),
        ("length 1.0\n", "length 0\n", "0", "positive"),
        (":units", ":unitz", ":unitz", "keyword"),
        ("order TX", "order QX", "QX", "root channels"),
        ("    upper lower\n", "    upper elbow\n", "elbow", "bone name"),
        ("    upper lower\n", "    wrist lower\n", "wrist", "bone name or 'root'"),
        ("    upper lower\n", "    upper lower\n    root lower\n", "lower", "one parent"),
        ("name lower", "name upper", None, "unique bone names"),
        ("name lower", "name root", "root", "other than 'root'"),
        ("    id 2\n", "    id 2\n    id 3\n", "id", "one 'id'"),
        ("    id 2\n", "    colour red\n", "colour", "bone field"),
    ],
)
def test_malformed_asf_names_line_token_and_expectation(
    tmp_path: Path, old: str, new: str, token: str | None, words: str
) -> None:
    good = _good_asf_text(tmp_path)
    assert old in good
    bad = good.replace(old, new, 1)
    error = _asf_error(tmp_path, bad)
    assert isinstance(error, ValueError)
    assert isinstance(error, PuppetcapError)
    assert error.path == str(tmp_path / "bad.asf")
    assert error.token == token
    assert words in error.message
    if token is not None and error.line is not None:
        assert token in bad.split("\n")[error.line - 1] or token == "limits"
    assert str(error).startswith(f"{tmp_path / 'bad.asf'}:")


def test_asf_structure_errors(tmp_path: Path) -> None:
    good = _good_asf_text(tmp_path)
    missing_root = good[: good.index(":root")] + good[good.index(":bonedata") :]
    assert ":root section" in _asf_error(tmp_path, missing_root).message
    unclosed = good.replace("  end\n:hierarchy", ":hierarchy")
    assert "'end'" in _asf_error(tmp_path, unclosed).message
    orphan = good.replace("    upper lower\n", "")
    error = _asf_error(tmp_path, orphan)
    assert error.token == "lower"
    assert error.line == _line_of(orphan, "  begin\n    id 2")
    assert "has no parent" in error.message
    cycle = good.replace("    root upper\n    upper lower\n", "    upper lower\n    lower upper\n")
    assert "in a cycle" in _asf_error(tmp_path, cycle).message
    assert "empty" in _asf_error(tmp_path, "# nothing\n\n").message
    before_keyword = "stray\n" + good
    assert _asf_error(tmp_path, before_keyword).line == 1


def _amc_error(tmp_path: Path, body: str) -> AsfAmcParseError:
    asf = read_asf(_write_arm(tmp_path))
    path = _write_amc(tmp_path, body, "bad.amc")
    with pytest.raises(AsfAmcParseError) as info:
        read_amc(path, asf)
    return info.value


@pytest.mark.parametrize(
    ("body", "line", "token", "words"),
    [
        ("1\nupper 1 2\n", 2, "upper", "expected 3 values"),
        ("1\nupper 1 2 x\n", 2, "x", "number"),
        ("1\nupper 1 2 nan\n", 2, "nan", "finite"),
        ("1\nelbow 1 2 3\n", 2, "elbow", "bone"),
        ("1\nlower 1\n", 2, "lower", "no dof"),
        ("upper 1 2 3\n", 1, "upper", "frame number"),
        ("1\nupper 1 2 3\n3\n", 3, "3", "expected frame 2"),
        ("1\nupper 1 2 3\nupper 1 2 3\n", 3, "upper", "once per frame"),
        (":DEGREES\n:RADIANS\n1\n", 2, ":RADIANS", "both"),
        (":SPEED\n1\n", 1, ":SPEED", ":FULLY-SPECIFIED"),
        ("1\n:DEGREES\n", 2, ":DEGREES", "bone data"),
        ("# only a comment\n", None, None, "at least one frame"),
    ],
)
def test_malformed_amc_names_line_token_and_expectation(
    tmp_path: Path, body: str, line: int | None, token: str | None, words: str
) -> None:
    error = _amc_error(tmp_path, body)
    assert isinstance(error, ValueError)
    assert error.line == line
    assert error.token == token
    assert words in error.message


def test_cli_reports_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """A bad AMC reaches the user as ``FILE:LINE: message`` (via the formats CLI)."""
    asf = _write_arm(tmp_path)
    amc = _write_amc(tmp_path, "1\nupper 1 2\n", "arm.amc")
    code = main(["info", str(amc), "--asf", str(asf)])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1
    assert err.startswith(f"{amc}:2: expected 3 values")
    assert "Traceback" not in err
