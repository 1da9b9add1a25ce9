"""``puppetcap info`` / ``convert`` and :mod:`puppetcap.formats.io`, on the shared real files.

End-to-end checks run the installed command line in a subprocess (exit code, one-line
error, no traceback); the others call :func:`puppetcap.cli.main` in-process.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from puppetcap.cli import main
from puppetcap.formats.bvh import read_bvh
from puppetcap.formats.errors import FormatError
from puppetcap.formats.io import asf_beside, find_motion_files, load_motion, save_motion
from puppetcap.skeleton import forward_kinematics


def run_cli(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "puppetcap", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def info_json(capsys: pytest.CaptureFixture[str], *args: str | Path) -> dict:
    capsys.readouterr()
    assert main(["info", *map(str, args), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_info_json_of_a_cmu_clip(data_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = data_dir / "cmu" / "bvh" / "10_04.bvh"
    summary = info_json(capsys, path)
    bvh = read_bvh(path)
    assert summary["joints"] == 31
    assert summary["frames"] == bvh.n_frames
    assert summary["fps"] == pytest.approx(120.0, rel=1e-4)
    assert summary["duration_s"] == pytest.approx(bvh.n_frames * bvh.frame_time)
    assert summary["metres_per_unit"] == pytest.approx(0.0254 / 0.45)
    assert summary["n_channels"] == 96
    assert summary["channels"][0] == {
        "channels": ["Zrotation", "Yrotation", "Xrotation"],
        "joints": 30,
    }
    world = forward_kinematics(bvh.to_motion()).positions
    assert np.all(np.array(summary["bbox_min_units"]) <= world.min(axis=(0, 1)) + 1e-9)
    assert np.all(np.array(summary["bbox_max_units"]) >= world.max(axis=(0, 1)) - 1e-9)
    height_m = summary["size_m"][1]
    assert 1.4 < height_m < 2.2  # a walking adult, head end site to toes


def test_info_table_and_plot(
    data_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = data_dir / "bandai" / "dataset-1" / "data" / "dataset-1_walk_normal_001.bvh"
    plot = tmp_path / "plots" / "walk.png"
    assert main(["info", str(path), "--plot", str(plot)]) == 0
    out = capsys.readouterr().out
    assert "22" in out and "30 fps" in out
    assert "22 joints: position XYZ, rotation ZXY" in out
    data = plot.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    import imageio.v3 as iio

    image = iio.imread(plot)
    assert image.shape[0] > 300 and image.shape[1] > 600
    # The plot has drawn content: many distinct colours, not a blank canvas.
    assert len(np.unique(image.reshape(-1, image.shape[-1]), axis=0)) > 20


def test_info_of_an_amc_with_its_asf_found_beside_it(
    data_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    amc = data_dir / "cmu" / "asfamc" / "01_01.amc"
    assert asf_beside(amc) == amc.with_name("01.asf")
    summary = info_json(capsys, amc)
    explicit = info_json(capsys, amc, "--asf", amc.with_name("01.asf"))
    assert summary["frames"] == explicit["frames"] > 1000
    assert summary["joints"] == 31
    assert "channels" not in summary


def test_convert_resamples_and_keeps_poses(
    data_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    source = data_dir / "cmu" / "bvh" / "10_04.bvh"
    out = tmp_path / "walk30.bvh"
    assert main(["convert", str(source), "-o", str(out), "--fps", "30"]) == 0
    original, low = read_bvh(source), read_bvh(out)
    assert low.fps == pytest.approx(30.0)
    span = (original.n_frames - 1) * original.frame_time
    assert low.n_frames == int(np.floor(span * 30 + 1e-9)) + 1
    assert [j.channels for j in low.joints] == [j.channels for j in original.joints]
    # Frame k at 30 fps is at source index k * 4.00002 (the file's 0.0083333 s frame
    # time): compare world positions with the nearest source frame, within the motion
    # of 1/1000 of a frame plus the 6 printed decimals.
    src_world = forward_kinematics(original.to_motion()).positions
    low_world = forward_kinematics(low.to_motion()).positions
    nearest = np.rint(np.arange(low.n_frames) / 30 / original.frame_time).astype(int)
    assert np.abs(low_world - src_world[nearest]).max() < 0.05


def test_convert_without_fps_keeps_the_file_exactly(data_dir: Path, tmp_path: Path) -> None:
    source = data_dir / "bandai" / "dataset-1" / "data" / "dataset-1_bow_active_001.bvh"
    out = tmp_path / "copy.bvh"
    assert main(["convert", str(source), "-o", str(out)]) == 0
    a, b = read_bvh(source), read_bvh(out)
    assert np.array_equal(a.values, b.values)
    assert [j.channels for j in a.joints] == [j.channels for j in b.joints]


def test_convert_amc_to_bvh_keeps_world_positions(data_dir: Path, tmp_path: Path) -> None:
    amc = data_dir / "cmu" / "asfamc" / "01_01.amc"
    out = tmp_path / "01_01_from_amc.bvh"
    assert main(["convert", str(amc), "-o", str(out), "--rotation-order", "ZXY"]) == 0
    bvh = read_bvh(out)
    assert all(j.rotation_order == "ZXY" for j in bvh.joints)
    motion = load_motion(amc)
    converted = bvh.to_motion(motion.skeleton.metres_per_unit)
    a = forward_kinematics(motion).positions
    b = forward_kinematics(converted).positions
    # 6 decimals of degrees on a chain of 10 bones of at most a few units.
    assert np.abs(a - b).max() < 1e-3


def test_bad_input_gives_one_line_and_exit_2(data_dir: Path, tmp_path: Path) -> None:
    source = data_dir / "cmu" / "bvh" / "10_04.bvh"
    truncated = tmp_path / "cut.bvh"
    truncated.write_bytes(source.read_bytes()[: source.stat().st_size // 2])
    n_lines = len(truncated.read_text().split("\n"))
    result = run_cli("info", truncated)
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert result.stderr.count("\n") == 1
    assert result.stderr.startswith(f"{truncated}:{n_lines}: expected 96 values")

    bad_number = tmp_path / "bad.bvh"
    text = source.read_text().split("\n")
    tokens = text[300].split()
    tokens[7] = "1,5"
    text[300] = " ".join(tokens)
    bad_number.write_text("\n".join(text))
    result = run_cli("convert", bad_number, "-o", tmp_path / "out.bvh")
    assert result.returncode == 2
    assert result.stderr.strip() == f"{bad_number}:301: expected a finite number, found '1,5'"
    assert not (tmp_path / "out.bvh").exists()


def test_cli_user_errors_in_process(
    data_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    source = data_dir / "cmu" / "bvh" / "10_04.bvh"
    cases = [
        ["info", str(tmp_path / "missing.bvh")],
        ["info", str(tmp_path / "motion.txt")],
        ["convert", str(source), "-o", str(tmp_path / "out.fbx")],
        ["convert", str(source), "-o", str(tmp_path / "out.bvh"), "--fps", "0"],
        ["convert", str(source), "-o", str(tmp_path / "out.bvh"), "--precision", "-1"],
        ["info", str(source), "--metres-per-unit", "-1"],
    ]
    (tmp_path / "motion.txt").write_text("hello")
    for argv in cases:
        capsys.readouterr()
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1, err
        assert "expected" in err or "No such file" in err, err
    amc_alone = tmp_path / "05_01.amc"
    amc_alone.write_text(":FULLY-SPECIFIED\n:DEGREES\n")
    capsys.readouterr()
    assert main(["info", str(amc_alone)]) == 2
    assert "05.asf" in capsys.readouterr().err


def test_load_save_and_find_motion_files(data_dir: Path, tmp_path: Path) -> None:
    source = data_dir / "cmu" / "bvh" / "35_05.bvh"
    motion = load_motion(source)
    out = tmp_path / "a" / "b" / "walk.BVH"
    save_motion(out, motion)
    again = load_motion(out)
    assert again.n_frames == motion.n_frames
    assert np.abs(again.local_translations - motion.local_translations).max() < 1e-6
    with pytest.raises(FormatError, match="expected a motion file"):
        load_motion(tmp_path / "x.fbx")
    with pytest.raises(FormatError, match="expected an output file"):
        save_motion(tmp_path / "x.amc", motion)
    with pytest.raises(FileNotFoundError):
        load_motion(tmp_path / "nope.bvh")
    (tmp_path / "a" / "notes.txt").write_text("not motion")
    (tmp_path / "c.amc").write_text("")
    found = find_motion_files([tmp_path, out, data_dir / "cmu" / "asfamc"])
    assert found[:2] == [out, tmp_path / "c.amc"]
    assert [p.name for p in found[2:]] == ["01_01.amc", "11_01.amc"]
    with pytest.raises(FormatError):
        find_motion_files([tmp_path / "a" / "notes.txt"])
    with pytest.raises(FileNotFoundError):
        find_motion_files([tmp_path / "absent"])
