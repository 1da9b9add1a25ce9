"""BVH reading, writing and conversion, on the shared real files and tiny known-answer files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from puppetcap.formats.bvh import (
    UNIT_CANDIDATES,
    BvhFile,
    BvhJoint,
    guess_metres_per_unit,
    load_bvh,
    parse_bvh,
    read_bvh,
)
from puppetcap.formats.bvh_write import bvh_from_motion, format_bvh, write_bvh
from puppetcap.formats.errors import BvhParseError
from puppetcap.skeleton import Motion, Skeleton, forward_kinematics, resample
from puppetcap.skeleton.kinematics import end_site_positions
from puppetcap.skeleton.rotations import (
    matrix_about_axis,
    quaternion_angle,
    quaternion_from_axis_angle,
    random_quaternions,
)

CMU_UNIT = 0.0254 / 0.45


def cmu_files(data_dir: Path) -> list[Path]:
    return sorted((data_dir / "cmu" / "bvh").glob("*.bvh"))


def bandai_files(data_dir: Path) -> list[Path]:
    return sorted((data_dir / "bandai" / "dataset-1" / "data").glob("*.bvh"))


TWO_JOINTS = """HIERARCHY
ROOT root
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition {order}
\tJOINT child
\t{{
\t\tOFFSET 1 0 0
\t\tCHANNELS 0
\t\tEnd Site
\t\t{{
\t\t\tOFFSET 0 2 0
\t\t}}
\t}}
}}
MOTION
Frames: 1
Frame Time: 0.04
{values}
"""


def two_joints(order: str, values: str) -> str:
    channels = " ".join(f"{axis}rotation" for axis in order)
    return (
        TWO_JOINTS.replace("{order}", channels)
        .replace("{{", "{")
        .replace("}}", "}")
        .replace("{values}", values)
    )


# ---------------------------------------------------------------- the shared real files


def test_every_cmu_bvh_parses_with_31_joints(data_dir: Path) -> None:
    files = cmu_files(data_dir)
    assert len(files) >= 25
    rates = {}
    for path in files:
        bvh = read_bvh(path)
        assert len(bvh.joints) == 31, path
        assert bvh.joints[0].name == "Hips"
        assert bvh.n_channels == 6 + 30 * 3
        assert bvh.joints[0].channels[:3] == ("Xposition", "Yposition", "Zposition")
        assert all(j.rotation_order == "ZYX" for j in bvh.joints)
        assert bvh.values.shape == (bvh.n_frames, 96)
        assert bvh.n_frames > 100
        rates[path.stem] = round(bvh.fps)
    # README: 120 fps, except the rebuilt 60 fps clips.
    assert {stem for stem, fps in rates.items() if fps == 60} == {
        "74_03",
        "79_91",
        "79_92",
        "143_20",
    }
    assert {fps for fps in rates.values()} == {60, 120}


def test_every_bandai_bvh_parses_with_22_joints(data_dir: Path) -> None:
    files = bandai_files(data_dir)
    assert len(files) == 174
    for path in files:
        bvh = read_bvh(path)
        assert len(bvh.joints) == 22, path
        assert bvh.names[:2] == ("joint_Root", "Hips")
        assert bvh.fps == pytest.approx(30.0, rel=1e-5)
        assert all(len(j.channels) == 6 for j in bvh.joints)
        assert all(j.rotation_order == "ZXY" for j in bvh.joints)


ROUND_TRIP_CHUNKS = 8


@pytest.mark.slow
@pytest.mark.parametrize("chunk", range(ROUND_TRIP_CHUNKS))
def test_read_write_read_is_identical_for_every_shared_file(data_dir: Path, chunk: int) -> None:
    # Every shared file, whole, in eight interleaved chunks (for pytest-xdist).
    files = (cmu_files(data_dir) + bandai_files(data_dir))[chunk::ROUND_TRIP_CHUNKS]
    assert len(files) >= 25
    for path in files:
        bvh = read_bvh(path)
        again = parse_bvh(format_bvh(bvh), path)
        assert np.array_equal(again.values, bvh.values), path
        assert again.frame_time == bvh.frame_time
        for a, b in zip(bvh.joints, again.joints, strict=True):
            assert (a.name, a.parent, a.channels) == (b.name, b.parent, b.channels)
            assert np.array_equal(a.offset, b.offset)
            assert (a.end_site is None) == (b.end_site is None)
            if a.end_site is not None:
                assert np.array_equal(a.end_site, b.end_site)


def test_cmu_first_frame_matches_file_text(data_dir: Path) -> None:
    path = data_dir / "cmu" / "bvh" / "01_01.bvh"
    lines = path.read_text().splitlines()
    motion_at = lines.index("MOTION")
    first = np.array([float(t) for t in lines[motion_at + 3].split()])
    last = np.array([float(t) for t in lines[-1].split()])
    bvh = read_bvh(path)
    assert np.array_equal(bvh.values[0], first)
    assert np.array_equal(bvh.values[-1], last)
    assert bvh.n_frames == int(lines[motion_at + 1].split()[1])
    assert bvh.frame_time == float(lines[motion_at + 2].split()[2])


def test_crlf_files_read_like_their_lf_copies(data_dir: Path, tmp_path: Path) -> None:
    path = data_dir / "cmu" / "bvh" / "143_20.bvh"
    raw = path.read_bytes()
    assert b"\r\n" in raw
    copy = tmp_path / "lf.bvh"
    copy.write_bytes(raw.replace(b"\r\n", b"\n"))
    a, b = read_bvh(path), read_bvh(copy)
    assert np.array_equal(a.values, b.values)
    assert a.names == b.names


def test_bandai_position_channels_repeat_offsets(data_dir: Path) -> None:
    # The evidence for "position channels replace OFFSET": on every joint below the hips
    # the channel values equal the OFFSET, which would double every bone if added.
    bvh = read_bvh(bandai_files(data_dir)[0])
    for j, joint in enumerate(bvh.joints[2:], start=2):
        cols = bvh.values[:, bvh.columns(j)][:, :3]
        assert np.abs(cols - joint.offset).max() < 1e-3, joint.name
    hips = bvh.values[:, bvh.columns(1)][:, :3]
    assert np.ptp(hips, axis=0).max() > 10.0
    # Hence the motion's local translations are the channel values, not offset + values.
    motion = bvh.to_motion()
    assert np.array_equal(motion.local_translations[:, 1], hips)
    # Bone lengths stay those of the OFFSETs (the lower leg keeps its 39.08 cm).
    world = forward_kinematics(motion).positions
    knee, ankle = bvh.names.index("LowerLeg_L"), bvh.names.index("Foot_L")
    shin = np.linalg.norm(world[:, ankle] - world[:, knee], axis=-1)
    assert np.allclose(shin, np.linalg.norm(bvh.joints[ankle].offset), atol=1e-3)


def test_units_guessed_from_skeleton_size(data_dir: Path) -> None:
    cmu = load_bvh(data_dir / "cmu" / "bvh" / "01_01.bvh")
    assert cmu.skeleton.metres_per_unit == pytest.approx(CMU_UNIT)
    bandai = load_bvh(bandai_files(data_dir)[3])
    assert bandai.skeleton.metres_per_unit == 0.01
    # The same skeleton written in other units is recognised as such.
    base = cmu.skeleton
    for name, unit in UNIT_CANDIDATES.items():
        scale = CMU_UNIT / unit
        scaled = Skeleton(
            base.names,
            base.parents,
            base.offsets * scale,
            base.rest_rotations,
            {j: o * scale for j, o in base.end_sites.items()},
        )
        assert guess_metres_per_unit(scaled) == unit, name
    assert load_bvh(data_dir / "cmu" / "bvh" / "01_01.bvh", 0.5).skeleton.metres_per_unit == 0.5


def test_cmu_person_height_in_metres(data_dir: Path) -> None:
    motion = load_bvh(data_dir / "cmu" / "bvh" / "35_05.bvh")
    pose = forward_kinematics(motion)
    head = motion.skeleton.index("Head")
    heights = pose.positions[1:, head, 1] * motion.skeleton.metres_per_unit
    # A walking adult's head joint is between 1.3 m and 1.9 m above the floor.
    assert 1.3 < np.median(heights) < 1.9


# ---------------------------------------------------------------- known answers


@pytest.mark.parametrize("order", ["XYZ", "ZXY", "ZYX", "YXZ"])
def test_euler_order_of_channels_is_kept_and_applied(order: str) -> None:
    angles_deg = {"X": 30.0, "Y": -50.0, "Z": 75.0}
    values = "1 2 3 " + " ".join(str(angles_deg[a]) for a in order)
    bvh = parse_bvh(two_joints(order, values))
    assert bvh.joints[0].rotation_order == order
    motion = bvh.to_motion(1.0)
    pose = forward_kinematics(motion)
    rotation = np.eye(3)
    for axis in order:
        rotation = rotation @ matrix_about_axis("XYZ".index(axis), np.deg2rad(angles_deg[axis]))
    expected_child = np.array([1.0, 2.0, 3.0]) + rotation @ np.array([1.0, 0.0, 0.0])
    assert np.allclose(pose.positions[0, 0], [1, 2, 3])
    assert np.allclose(pose.positions[0, 1], expected_child)
    tip = end_site_positions(motion, pose)[1][0]
    assert np.allclose(tip, expected_child + rotation @ np.array([0.0, 2.0, 0.0]))
    # Writing keeps the order, and the text reads back the same.
    again = parse_bvh(format_bvh(bvh))
    assert again.joints[0].channels == bvh.joints[0].channels


def test_quarter_turn_known_answer() -> None:
    # Root at (1, 2, 3) turned +90 degrees about Z: the child at +X moves to +Y.
    bvh = parse_bvh(two_joints("ZXY", "1 2 3 90 0 0"))
    pose = forward_kinematics(bvh.to_motion(1.0))
    assert np.allclose(pose.positions[0, 1], [1.0, 3.0, 3.0])
    # The end site (0, 2, 0) in the child's frame points along -X in the world.
    assert np.allclose(end_site_positions(bvh.to_motion(1.0))[1][0], [-1.0, 3.0, 3.0])


def test_channel_subsets_and_positions_on_any_joint() -> None:
    text = """HIERARCHY
ROOT a
{
  OFFSET 5 6 7
  CHANNELS 1 Yrotation
  JOINT b
  {
    OFFSET 1 0 0
    CHANNELS 2 Zposition Xrotation
    End Site
    {
      OFFSET 0 0 1
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.5
90 0.5 0
0 -2 90
"""
    bvh = parse_bvh(text)
    assert bvh.joints[0].channels == ("Yrotation",)
    assert bvh.joints[1].channels == ("Zposition", "Xrotation")
    motion = bvh.to_motion(1.0)
    # No position channel on the root: it sits at its OFFSET.
    assert np.allclose(motion.local_translations[:, 0], [5, 6, 7])
    # b's Zposition replaces OFFSET z; x and y stay from OFFSET.
    assert np.allclose(motion.local_translations[:, 1], [[1, 0, 0.5], [1, 0, -2]])
    pose = forward_kinematics(motion)
    # Frame 0: root turned 90 degrees about Y maps b's (1, 0, 0.5) to (0.5, 0, -1).
    assert np.allclose(pose.positions[0, 1], [5.5, 6, 6])
    # Frame 1: b turned 90 degrees about X maps the end site (0, 0, 1) to (0, -1, 0).
    assert np.allclose(end_site_positions(motion, pose)[1][1], [6, 5, 5])
    again = parse_bvh(format_bvh(bvh))
    assert np.array_equal(again.values, bvh.values)


def test_whitespace_line_endings_and_header_variants() -> None:
    text = two_joints("ZXY", "1 2 3 4 5 6").replace("Frame Time: 0.04", "Frame Time:\t0.04")
    reference = parse_bvh(text)
    variants = [
        text.replace("\n", "\r\n"),
        text.replace("\n", "\r\n", 5),
        text.replace("\n", "\r"),
        text.replace("\t", "    "),
        text.replace("\n", "  \t\n"),
        text.rstrip("\n"),
        text.replace("Frame Time:\t0.04", "FrameTime: 0.04"),
        text.replace("Frame Time:\t0.04", "Frame time:0.04"),
        text.replace("Frames: 1", "Frames:\t1"),
        text.replace("End Site", "End site"),
        "\ufeff" + text,
        text + "\n\n",
    ]
    for variant in variants:
        bvh = parse_bvh(variant)
        assert np.array_equal(bvh.values, reference.values), repr(variant[:60])
        assert bvh.frame_time == 0.04
        assert bvh.joints[1].end_site is not None
    assert np.array_equal(parse_bvh(variants[0].encode()).values, reference.values)


def test_values_round_trip_to_the_printed_precision(tmp_path: Path) -> None:
    rng = np.random.default_rng(7)
    bvh = parse_bvh(two_joints("YXZ", "0 0 0 0 0 0"))
    values = rng.normal(scale=100.0, size=(50, 6))
    values[3, 2] = 1e-7
    values[4, 4] = -0.0
    table = BvhFile(bvh.joints, 1 / 120, values)
    exact = tmp_path / "exact.bvh"
    write_bvh(exact, table)
    assert np.array_equal(read_bvh(exact).values, values)
    assert read_bvh(exact).frame_time == 1 / 120
    for precision in (0, 3, 6):
        path = tmp_path / f"p{precision}.bvh"
        write_bvh(path, table, precision=precision)
        read_back = read_bvh(path).values
        expected = np.vectorize(lambda v, p=precision: float(f"{v:.{p}f}"))(values)
        assert np.array_equal(read_back, expected)
        # A second round trip changes nothing.
        write_bvh(path, read_bvh(path), precision=precision)
        assert np.array_equal(read_bvh(path).values, read_back)
    assert not list(tmp_path.glob(".*.tmp"))


# ---------------------------------------------------------------- Motion -> BVH


def test_motion_to_bvh_keeps_world_poses(data_dir: Path, tmp_path: Path) -> None:
    motion = load_bvh(data_dir / "cmu" / "bvh" / "10_04.bvh").slice_frames(0, 200)
    out = tmp_path / "out.bvh"
    write_bvh(out, bvh_from_motion(motion, "XZY"))
    back = read_bvh(out)
    assert all(j.rotation_order == "XZY" for j in back.joints)
    assert back.joints[0].position_axes == "XYZ"
    assert all(j.position_axes == "" for j in back.joints[1:])
    a = forward_kinematics(motion).positions
    b = forward_kinematics(back.to_motion()).positions
    assert np.abs(a - b).max() < 1e-9
    # Unwrapped Euler angles: no jump between frames larger than the motion's own.
    rot = back.values[:, [k for k, c in enumerate(back.joints[0].channels) if "rot" in c]]
    assert np.abs(np.diff(rot, axis=0)).max() < 90.0


def test_motion_with_rest_rotations_and_moving_joints_to_bvh() -> None:
    rng = np.random.default_rng(3)
    n_f, n_j = 20, 4
    skeleton = Skeleton(
        names=("root", "a", "b", "c"),
        parents=np.array([-1, 0, 1, 1]),
        offsets=rng.normal(size=(n_j, 3)),
        rest_rotations=random_quaternions(n_j, rng),
        end_sites={3: np.array([0.0, 1.0, 0.0])},
    )
    translations = np.broadcast_to(skeleton.offsets, (n_f, n_j, 3)).copy()
    translations[:, 0] += rng.normal(size=(n_f, 3))
    translations[:, 2] += rng.normal(size=(n_f, 3))  # a joint that slides
    motion = Motion(
        skeleton, random_quaternions(n_f * n_j, rng).reshape(n_f, n_j, 4), translations, 0.1
    )
    bvh = bvh_from_motion(motion, {"a": "YZX"})
    assert [j.position_axes for j in bvh.joints] == ["XYZ", "", "XYZ", ""]
    assert [j.rotation_order for j in bvh.joints] == ["ZYX", "YZX", "ZYX", "ZYX"]
    back = parse_bvh(format_bvh(bvh)).to_motion(1.0)
    pa, pb = forward_kinematics(motion), forward_kinematics(back)
    assert np.abs(pa.positions - pb.positions).max() < 1e-9
    assert quaternion_angle(pa.rotations, pb.rotations).max() < 1e-7
    ends_a, ends_b = end_site_positions(motion, pa), end_site_positions(back, pb)
    assert np.abs(ends_a[3] - ends_b[3]).max() < 1e-9
    with pytest.raises(ValueError):
        bvh_from_motion(motion, "XXY")
    with pytest.raises(ValueError):
        bvh_from_motion(motion, {"nope": "XYZ"})


def test_resampling_real_clip_keeps_poses_at_shared_instants(data_dir: Path) -> None:
    bvh = read_bvh(data_dir / "cmu" / "bvh" / "10_04.bvh")
    # The file says 0.0083333 s; use the exact 1/120 s the data was recorded at, so that
    # every 4th source frame falls on a 30 fps frame.
    exact = BvhFile(bvh.joints, 1 / 120, bvh.values).to_motion()
    low = resample(exact, 30.0)
    assert low.n_frames == (exact.n_frames - 1) // 4 + 1
    shared = exact.local_rotations[::4][: low.n_frames]
    assert quaternion_angle(low.local_rotations, shared).max() < 1e-6
    assert np.abs(low.local_translations - exact.local_translations[::4]).max() < 1e-9
    world_low = forward_kinematics(low).positions
    world_src = forward_kinematics(exact).positions[::4]
    assert np.abs(world_low - world_src).max() < 1e-6
    # In between, slerp stays between its neighbours: the halfway 60 fps frame is no
    # farther from either neighbour than they are from each other.
    mid = resample(exact, 240.0)
    q0, q1, qm = exact.local_rotations[:-1], exact.local_rotations[1:], mid.local_rotations[1::2]
    gap = quaternion_angle(q0, q1)
    assert np.all(quaternion_angle(q0, qm[: len(q0)]) <= 0.5 * gap + 1e-9)


@pytest.mark.parametrize("order", ["XYZ", "YZX", "ZXY", "XZY", "YXZ", "ZYX"])
def test_closed_form_euler_matches_the_rotation_module(order: str) -> None:
    from puppetcap.skeleton.rotations import quaternion_from_euler, quaternions_from_euler_fast

    rng = np.random.default_rng(11)
    angles = rng.uniform(-4.0, 4.0, size=(500, 3, 3))
    angles[0, 0] = [np.pi, 0.0, 0.0]
    fast = quaternions_from_euler_fast(angles, order)
    reference = quaternion_from_euler(angles, order)
    assert np.abs(fast - reference).max() < 1e-12
    assert np.all(fast[..., 0] >= 0)


def test_bvh_file_attributes() -> None:
    bvh = parse_bvh(two_joints("ZXY", "1 2 3 4 5 6\n"), "tiny.bvh")
    assert bvh.path == Path("tiny.bvh")
    assert bvh.names == ("root", "child")
    assert bvh.columns(0) == slice(0, 6)
    assert bvh.columns(1) == slice(6, 6)
    assert np.array_equal(bvh.channel_values(0, "Xrotation"), [5.0])
    with pytest.raises(KeyError):
        bvh.channel_values(1, "Xrotation")
    assert bvh.to_motion(1.0).name == "tiny"
    q = bvh.to_motion(1.0).local_rotations[0, 0]
    # Zrotation 4, Xrotation 5, Yrotation 6 degrees, composed leftmost first.
    expected = quaternion_from_axis_angle([0, 0, 1], np.deg2rad(4.0))
    for axis, angle in (([1, 0, 0], 5.0), ([0, 1, 0], 6.0)):
        from puppetcap.skeleton.rotations import quaternion_multiply

        expected = quaternion_multiply(
            expected, quaternion_from_axis_angle(axis, np.deg2rad(angle))
        )
    assert quaternion_angle(q, expected) < 1e-12


# ---------------------------------------------------------------- malformed input

GOOD = two_joints("ZXY", "1 2 3 4 5 6")


def broken(old: str, new: str, count: int = 1) -> str:
    assert old in GOOD
    return GOOD.replace(old, new, count)


MALFORMED = [
    # (text, line, words that must appear in the message)
    (GOOD.replace("HIERARCHY", "HIERARCHIE"), 1, ["'HIERARCHY'", "HIERARCHIE"]),
    (broken("OFFSET 1 0 0", "OFFSET 1 0 x"), 8, ["OFFSET value", "'x'"]),
    (broken("OFFSET 1 0 0", "OFFSET 1 0 1e999"), 8, ["OFFSET value", "1e999"]),
    (broken("CHANNELS 0", "CHANNELS 2 Xrotation"), 10, ["channel name", "End"]),
    (broken("CHANNELS 0", "CHANNELS 9"), 9, ["channel count", "'9'"]),
    (broken("CHANNELS 0", "CHANNELS 1 Wrotation"), 9, ["channel name", "Wrotation"]),
    (broken("CHANNELS 0", "CHANNELS 2 Xrotation Xrotation"), 9, ["at most once", "Xrotation"]),
    (broken("JOINT child", "JOINT root"), 6, ["not used before", "root"]),
    (broken("\t}\n}\nMOTION", "\t}\nMOTION"), 15, ["JOINT, End Site or '}'", "MOTION"]),
    (broken("Frames: 1", "Frames: one"), 17, ["frame count", "one"]),
    (broken("Frames: 1", "Frames: 2"), 19, ["2 frame lines", "found 1"]),
    (broken("Frame Time: 0.04", "Frame Time: 0"), 18, ["positive frame time", "'0'"]),
    (broken("Frame Time: 0.04", "Frame Rate: 25"), 18, ["'Frame Time:'", "Frame Rate"]),
    (broken("1 2 3 4 5 6", "1 2 3 4 5"), 19, ["6 values", "frame line 1", "found 5"]),
    (broken("1 2 3 4 5 6", "1 2 3 4 5 6 7"), 19, ["6 values", "found 7"]),
    (broken("1 2 3 4 5 6", "1 2 3 4 5 abc"), 19, ["a finite number", "'abc'"]),
    (broken("1 2 3 4 5 6", "1 2 3 4 5 nan"), 19, ["a finite number", "'nan'"]),
    (broken("1 2 3 4 5 6", "1 2 3 4 5 6\n7 8 9 10 11 12"), 20, ["end of file after 1", "another"]),
    (GOOD[: GOOD.index("MOTION")], 15, ["'MOTION'", "end of file"]),
    (GOOD[: GOOD.index("\t}\n}")], 13, ["JOINT, End Site or '}'", "end of file"]),
    ("", 1, ["'HIERARCHY'", "end of file"]),
]


@pytest.mark.parametrize(("text", "line", "words"), MALFORMED)
def test_malformed_files_give_one_located_error(
    text: str, line: int, words: list[str], tmp_path: Path
) -> None:
    path = tmp_path / "bad.bvh"
    path.write_text(text)
    with pytest.raises(BvhParseError) as info:
        read_bvh(path)
    error = info.value
    assert isinstance(error, ValueError)
    assert error.path == str(path)
    assert error.line == line, str(error)
    message = str(error)
    assert message.startswith(f"{path}:{line}: expected ")
    assert "\n" not in message
    for word in words:
        assert word in message, message


def test_error_in_a_real_file_names_its_line(data_dir: Path, tmp_path: Path) -> None:
    source = data_dir / "cmu" / "bvh" / "10_04.bvh"
    lines = source.read_text().split("\n")
    bad_line = len(lines) // 2
    tokens = lines[bad_line].split()
    tokens[40] = "12.5.3"
    lines[bad_line] = " ".join(tokens)
    path = tmp_path / "10_04.bvh"
    path.write_text("\n".join(lines))
    with pytest.raises(BvhParseError) as info:
        read_bvh(path)
    assert info.value.line == bad_line + 1
    assert info.value.token == "12.5.3"
    # A frame line cut short at the end (the file was truncated mid-write).
    truncated = tmp_path / "cut.bvh"
    truncated.write_bytes(source.read_bytes()[:-200])
    with pytest.raises(BvhParseError) as info:
        read_bvh(truncated)
    assert info.value.line == len(truncated.read_text().split("\n"))
    assert "96 values" in str(info.value)


def test_write_reorders_columns_of_joints_not_in_depth_first_order(tmp_path: Path) -> None:
    """A hierarchy listed breadth first is written depth first, with each joint's values."""
    rot = ("Zrotation", "Xrotation", "Yrotation")
    joints = (
        BvhJoint("root", -1, np.zeros(3), ("Xposition", "Yposition", "Zposition", *rot)),
        BvhJoint("a", 0, np.array([1.0, 0, 0]), rot),
        BvhJoint("b", 0, np.array([-1.0, 0, 0]), rot),
        BvhJoint("a_child", 1, np.array([1.0, 0, 0]), rot, end_site=np.array([0.5, 0, 0])),
    )
    values = np.arange(2 * 15, dtype=np.float64).reshape(2, 15)
    source = BvhFile(joints, 1 / 30, values)
    write_bvh(tmp_path / "bfs.bvh", source)
    back = read_bvh(tmp_path / "bfs.bvh")
    assert back.names == ("root", "a", "a_child", "b")
    for j, joint in enumerate(joints):
        k = back.names.index(joint.name)
        np.testing.assert_array_equal(back.values[:, back.columns(k)], values[:, source.columns(j)])
