"""The 30 cm wooden mannequin's rig: humanoid-10's structure, and tracked as well as it.

The comparison films both rigs in the virtual studio in one ``eval tracking`` run (same
clips, frames, seed and hidden markers; real rendering, real OpenCV detection) and holds
the mannequin to humanoid-10's scores within these tolerances:

- detection rate (visible markers detected) at least humanoid-10's less 0.02;
- found rate (markers not covered on purpose detected, self-occlusion counting) at least
  humanoid-10's less 0.08: the mannequin's human proportions (shoulders 66 mm apart) let a
  hanging arm pass behind the chest more often;
- joint angle error median at most humanoid-10's plus 0.5 degrees, 95th percentile at most
  humanoid-10's plus 2.5 degrees; no false detections.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from puppetcap.capture.detect import MarkerDetector
from puppetcap.cli import main
from puppetcap.evaluation.readability import marker_image_stats
from puppetcap.formats.io import load_motion
from puppetcap.rig import joint_angles_from_motion, load_rig
from puppetcap.sim.studio import StudioSettings

MANNEQUIN = "wooden-mannequin-30cm"


def test_mannequin_rig_has_humanoid_10_joints_and_fits_its_limbs(data_dir: Path) -> None:
    rig, reference = load_rig(MANNEQUIN), load_rig("humanoid-10")
    assert rig.names == reference.names and rig.marker_ids == reference.marker_ids
    assert rig.marker_dictionary == reference.marker_dictionary
    for seg, ref in zip(rig.segments, reference.segments, strict=True):
        assert (seg.parent, seg.dof) == (ref.parent, ref.dof)
        assert np.allclose(seg.axis, ref.axis) and np.allclose(seg.direction, ref.direction)
        # small limbs get 15-25 mm markers; the card (20 % margin each side) fits the bone
        assert 0.015 <= seg.marker_size <= 0.025
        along = abs(float(seg.segment_from_marker[:3, 3] @ seg.direction))
        if seg.dof != 6:
            assert 0.5 * 1.4 * seg.marker_size <= along <= seg.length - 0.5 * 1.4 * seg.marker_size
    # standing height: soles (the shins' ends) to the neck, a 30 cm figure less its head
    rest = {s.name: s for s in rig.segments}
    hip = rest["pelvis"].position[1] + rest["thigh_l"].position[1]
    soles = hip - rest["thigh_l"].length - rest["shin_l"].length
    neck = rest["pelvis"].position[1] + rest["chest"].position[1] + rest["chest"].length
    assert abs(soles - 0.010) < 1e-9 and abs(neck - 0.255) < 1e-9
    # the motion database poses it like humanoid-10 (retrieval and retargeting unchanged)
    motion = load_motion(data_dir / "cmu/bvh/10_01.bvh").slice_frames(0, 30)
    angles = joint_angles_from_motion(rig, motion)
    assert np.allclose(angles[:, 1:], joint_angles_from_motion(reference, motion)[:, 1:])


def test_mannequin_is_tracked_as_well_as_humanoid_10(data_dir: Path, capsys) -> None:
    clips = [str(data_dir / c) for c in ("cmu/bvh/10_01.bvh", "cmu/bvh/79_91.bvh")]
    args = ["eval", "tracking", *clips, "--rig", f"humanoid-10,{MANNEQUIN}"]
    assert main([*args, "--frames", "6", "--hidden", "0,2", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    by_rig = {(r["rig"], r["hidden"]): r for r in rows}
    assert sorted(by_rig) == [
        ("humanoid-10", 0),
        ("humanoid-10", 2),
        (MANNEQUIN, 0),
        (MANNEQUIN, 2),
    ]
    for hidden in (0, 2):
        ours, ref = by_rig[(MANNEQUIN, hidden)], by_rig[("humanoid-10", hidden)]
        assert ours["frames"] == ref["frames"] == 12
        assert ours["false_detections"] == 0
        assert ours["detection_rate"] >= ref["detection_rate"] - 0.02
        assert ours["found_rate"] >= ref["found_rate"] - 0.08
        assert ours["median_deg"] <= ref["median_deg"] + 0.5
        assert ours["p95_deg"] <= ref["p95_deg"] + 2.5


def test_rig_preview_shows_every_marker_where_the_rig_puts_it(tmp_path: Path) -> None:
    out = tmp_path / "preview.png"
    assert main(["rig", "preview", MANNEQUIN, "-o", str(out), "--no-labels"]) == 0
    image = cv2.imread(str(out))
    assert image.shape == (600, 800, 3)
    rig = load_rig(MANNEQUIN)
    found = MarkerDetector(rig.marker_dictionary).detect(image)
    assert sorted(d.marker_id for d in found) == sorted(rig.marker_ids)
    by_id = {d.marker_id: d for d in found}
    # in the T-pose facing the camera every marker reads upright, the puppet's left on the
    # image's right: left limbs right of the chest, legs below the pelvis, 18 mm < 25 mm
    chest, pelvis = by_id[1], by_id[0]
    for left, right in ((2, 4), (3, 5), (6, 8), (7, 9)):
        assert by_id[left].centre[0] > chest.centre[0] > by_id[right].centre[0]
    assert by_id[7].centre[1] > by_id[6].centre[1] > pelvis.centre[1] > chest.centre[1]
    assert by_id[3].side_px < chest.side_px
    for det in found:
        top_edge = det.corners[1] - det.corners[0]  # OpenCV's first corner: top left
        assert abs(np.degrees(np.arctan2(top_edge[1], top_edge[0]))) < 5
    labelled = tmp_path / "labelled.png"
    assert main(["rig", "preview", MANNEQUIN, "-o", str(labelled)]) == 0
    assert np.abs(cv2.imread(str(labelled)).astype(int) - image).sum() > 0


def test_marker_pixels_and_blur_follow_distance_and_exposure(data_dir: Path) -> None:
    rig = load_rig(MANNEQUIN)
    clip = [data_dir / "cmu/bvh/10_01.bvh"]
    stats = {}
    for distance, shutter in ((0.4, 0.5), (0.8, 0.5), (0.4, 0.25)):
        settings = StudioSettings(camera_distance=distance, shutter=shutter)
        stats[distance, shutter] = marker_image_stats(rig, clip, settings, 20, (140,))
    f = StudioSettings().camera_model().focal_length[0]
    near, far, short = stats[0.4, 0.5], stats[0.8, 0.5], stats[0.4, 0.25]
    # the pinhole's f * side / depth for the 18 mm markers, foreshortened a little
    assert 0.75 < near[1] / (f * 0.018 / near[0]) <= 1.02
    assert abs(near[1] / far[1] - far[0] / near[0]) < 0.15
    # a marker's travel in the exposure: half as long at half the exposure or twice the distance
    assert near[2] > 0.5 and abs(short[2] / near[2] - 0.5) < 0.1
    assert abs(far[2] / near[2] - near[0] / far[0]) < 0.15
