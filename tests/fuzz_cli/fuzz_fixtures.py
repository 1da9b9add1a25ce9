"""Fixtures of the CLI fuzz harness, made from the real shared files (small, fast to use).

Everything goes into one folder ``fx``: short clips cut from the shared CMU and Bandai
files, a motion database built from them, a track file observed (synthetically, with the
pose stage's virtual camera) from a shared clip, a few-frame Y4M video from the virtual
studio, a camera calibration, a rig file, a labels CSV, a bone map, and the shared photo
and glTF model. Each is written once per run, in-process, by the real code.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np


def cut_bvh(source: Path, target: Path, n_frames: int) -> None:
    """The first ``n_frames`` frames of a BVH file, text kept as it is."""
    lines = source.read_bytes().split(b"\n")
    motion = next(i for i, line in enumerate(lines) if line.strip().upper() == b"MOTION")
    header = lines[: motion + 1]
    frames_line = f"Frames: {n_frames}".encode()
    body = [ln for ln in lines[motion + 3 :] if ln.strip()][:n_frames]
    target.write_bytes(b"\n".join([*header, frames_line, lines[motion + 2], *body]) + b"\n")


def cut_amc(source: Path, target: Path, n_frames: int) -> None:
    """The first ``n_frames`` frames of an AMC file."""
    out: list[str] = []
    count = 0
    for line in source.read_text(encoding="latin-1").splitlines():
        if line.strip().isdigit():
            count += 1
            if count > n_frames:
                break
        out.append(line)
    target.write_text("\n".join(out) + "\n", encoding="latin-1")


def write_synthetic_track(motion_path: Path, target: Path, n_frames: int = 20) -> None:
    """A track file of ``n_frames`` frames at 30 fps: the rig posed like a shared clip,
    held in front of the pose stage's virtual camera, every marker observed."""
    from puppetcap.evaluation.synthetic import puppet_in_front
    from puppetcap.formats.io import load_motion
    from puppetcap.pose.trackfile import MarkerObservation, Track, TrackFrame, write_track
    from puppetcap.rig.mapping import rig_pose_from_motion
    from puppetcap.rig.model import load_rig

    rig = load_rig("humanoid-10")
    motion = load_motion(motion_path).slice_frames(1)
    pose = rig_pose_from_motion(rig, motion)
    step = max(1, round(motion.fps / 30.0))
    picked = np.arange(0, min(pose.n_frames, n_frames * step), step)
    camera_from_marker = puppet_in_front(pose.world_from_segment[picked]) @ rig.segment_from_marker
    frames = tuple(
        TrackFrame(
            k / 30.0,
            tuple(
                MarkerObservation(rig.marker_ids[s], camera_from_marker[k, s], 0.3)
                for s in range(rig.n_segments)
            ),
        )
        for k in range(len(picked))
    )
    write_track(target, Track(rig.name, 30.0, frames))


def make_fixtures(data: Path, fx: Path) -> dict[str, Path]:
    """Write the fixtures into ``fx``; returns them by name."""
    from puppetcap.capture.camera import default_camera, save_camera
    from puppetcap.cli import main
    from puppetcap.rig.model import load_rig, save_rig

    fx.mkdir(parents=True, exist_ok=True)
    f: dict[str, Path] = {}
    f["bvh"] = fx / "walk.bvh"
    cut_bvh(data / "cmu/bvh/10_04.bvh", f["bvh"], 130)
    f["bvh2"] = fx / "kick.bvh"
    cut_bvh(data / "cmu/bvh/10_05.bvh", f["bvh2"], 130)
    f["bandai"] = fx / "bandai-walk.bvh"
    cut_bvh(data / "bandai/dataset-1/data/dataset-1_walk_normal_001.bvh", f["bandai"], 40)
    f["asf"] = fx / "11.asf"
    shutil.copyfile(data / "cmu/asfamc/11.asf", f["asf"])
    f["amc"] = fx / "11_01.amc"
    cut_amc(data / "cmu/asfamc/11_01.amc", f["amc"], 90)
    f["db"] = fx / "db"
    code = main(
        ["db", "build", str(f["bvh"]), str(f["bvh2"]), str(f["bandai"]), "-o", str(f["db"])]
    )
    if code != 0:
        raise RuntimeError("the fixture database could not be built")
    f["track"] = fx / "track.json"
    write_synthetic_track(data / "cmu/bvh/10_04.bvh", f["track"])
    f["camera"] = fx / "camera.yaml"
    save_camera(default_camera(640, 480), f["camera"])
    f["rig"] = fx / "rig.yaml"
    save_rig(load_rig("humanoid-10"), f["rig"])
    f["labels"] = fx / "labels.csv"
    f["labels"].write_text("trial,description,class\nwalk,a short walk,walk\n", encoding="utf-8")
    f["map"] = fx / "map.yaml"
    f["map"].write_text("source: {}\ntarget: {}\n", encoding="utf-8")
    f["image"] = fx / "markers.png"
    shutil.copyfile(data / "photos/aruco-phone/test_image_1.png", f["image"])
    f["model"] = data / "models/RobotExpressive.glb"
    f["video"] = fx / "clip.y4m"
    code = main(
        ["simulate", str(f["bvh"]), "-o", str(f["video"]), "--frames", "4", "--size", "160x120"]
    )
    if code != 0:
        raise RuntimeError("the fixture video could not be rendered")
    f["index"] = data / "cmu/cmu-mocap-index-text.txt"
    # warm the compiled kernels' cache once here, so no case spends its time compiling
    warm = fx / "warm"
    warm.mkdir(exist_ok=True)
    for argv in (
        ["track", str(f["video"]), "--rig", "humanoid-10", "-o", str(warm / "t.json")],
        ["search", str(f["track"]), "--db", str(f["db"]), "--mode", "continuous"],
        ["search", str(f["bvh"]), "--db", str(f["db"])],
        ["detect", str(f["image"]), "--dict", "4x4_50"],
        ["render", str(f["bvh"]), "-o", str(warm / "r.png"), "--size", "64x48"],
    ):
        if main(argv) != 0:
            raise RuntimeError(f"warming up failed: puppetcap {' '.join(argv)}")
    return f
