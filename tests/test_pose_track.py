"""Track files: round trip, validation messages naming the field."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from puppetcap.pose import JointState
from puppetcap.pose.errors import TrackError
from puppetcap.pose.trackfile import MarkerObservation, Track, TrackFrame, read_track, write_track
from puppetcap.rig.kinematics import transform
from puppetcap.skeleton.rotations import matrix_from_quaternion, random_quaternions


def _track() -> Track:
    rng = np.random.default_rng(0)
    rot = matrix_from_quaternion(random_quaternions(6, rng))
    frames = []
    for f in range(3):
        markers = tuple(
            MarkerObservation(i, transform(rot[2 * f + i], rng.normal(size=3)), 0.25 * i)
            for i in range(2)
        )
        angles = rng.normal(size=(10, 3))
        angles[4] = np.nan
        states = np.array([0, 1, 2, 0, 3, 0, 0, 0, 0, 0])
        frames.append(TrackFrame(f / 30, markers, angles, states))
    return Track(
        "humanoid-10", 30.0, tuple(frames), {"matrix": [[600, 0, 320], [0, 600, 240], [0, 0, 1]]}
    )


def test_round_trip(tmp_path: Path) -> None:
    track = _track()
    path = tmp_path / "out" / "track.json"
    write_track(path, track)
    again = read_track(path)
    assert again.rig == "humanoid-10" and again.fps == 30.0 and again.n_frames == 3
    assert again.camera == track.camera
    for a, b in zip(track.frames, again.frames, strict=True):
        assert np.isclose(a.t, b.t)
        for ma, mb in zip(a.markers, b.markers, strict=True):
            assert ma.marker_id == mb.marker_id
            assert np.allclose(ma.camera_from_marker, mb.camera_from_marker, atol=1e-8)
            assert ma.reprojection_error == pytest.approx(mb.reprojection_error)
        assert np.allclose(a.angles, b.angles, equal_nan=True, atol=1e-7)
        assert list(b.states) == list(a.states)
        assert JointState(int(b.states[4])) is JointState.UNKNOWN
        assert set(b.camera_from_marker()) == {0, 1}
    assert not list(tmp_path.glob("out/.*tmp"))  # atomic write left no temp file


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d.__setitem__("format", "other"), "format: expected 'puppetcap-track'"),
        (lambda d: d.__setitem__("fps", 0), "fps: expected a positive number, found 0"),
        (
            lambda d: d["frames"][1]["markers"][0].__setitem__("rotation", [[1, 0, 0], [0, 1, 0]]),
            "frames[1].markers[0].rotation: expected 3x3",
        ),
        (
            lambda d: d["frames"][2]["markers"][1].__setitem__(
                "rotation", [[2, 0, 0], [0, 1, 0], [0, 0, 1]]
            ),
            "frames[2].markers[1].rotation: expected a rotation matrix",
        ),
        (
            lambda d: d["frames"][0]["markers"][1].__setitem__("translation", [0, "a", 0]),
            "frames[0].markers[1].translation[1]: expected a finite number, found 'a'",
        ),
        (lambda d: d["frames"][0]["markers"][1].__setitem__("id", -1), "frames[0].markers[1].id"),
        (lambda d: d["frames"][0].__setitem__("states", ["seen"]), "frames[0].states: expected"),
        (lambda d: d["frames"][1].pop("t"), "frames[1].t: expected a finite number, found None"),
        (
            lambda d: d["frames"][2]["angles_deg"].pop(),
            "frames[2].angles_deg: expected 10 rows, as the frames before, found 9",
        ),
        (
            lambda d: d["frames"][1]["states"].append("observed"),
            "frames[1].states: expected 10 rows, as the frames before, found 11",
        ),
        (
            lambda d: d["frames"][2].__setitem__("t", d["frames"][1]["t"]),
            "frames[2].t: expected a time after frames[1] (0.033333 s), found 0.033333",
        ),
        (
            lambda d: [
                f.__setitem__("frame", n) or f.pop("t")
                for f, n in zip(d["frames"], (0, 5, 4), strict=True)
            ],
            "frames[2].frame: expected a time after frames[1] (0.166667 s), found 4",
        ),
    ],
)
def test_bad_fields_are_named(tmp_path: Path, edit, message: str) -> None:
    path = tmp_path / "t.json"
    write_track(path, _track())
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))
    with pytest.raises(TrackError) as info:
        read_track(path)
    assert str(info.value).startswith(f"{path}: {message}"), str(info.value)


def test_not_json(tmp_path: Path) -> None:
    path = tmp_path / "t.json"
    path.write_text('{"format": \n  "puppetcap-track",,}')
    with pytest.raises(TrackError, match=r"t\.json:2: not valid JSON"):
        read_track(path)


def test_reads_the_layout_puppetcap_track_writes(tmp_path: Path) -> None:
    data = {
        "format": "puppetcap-track", "version": 1, "rig": "humanoid-10", "fps": 30.0,
        "segments": ["pelvis"], "angle_units": "radians",
        "frames": [
            {"frame": 3, "keyframe": False,
             "markers": [{"id": 7, "segment": "shin_l", "corners": [[0, 0]] * 4,
                          "rotation": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
                          "translation": [0.1, 0.2, 0.5], "reprojection_error": 0.2,
                          "ambiguous": False}],
             "joint_angles": [[0.1, 0.2, 0.3], None],
             "states": ["observed", "unknown"]},
        ],
    }  # fmt: skip
    path = tmp_path / "tracked.json"
    path.write_text(json.dumps(data))
    track = read_track(path)
    frame = track.frames[0]
    assert frame.t == pytest.approx(0.1)
    assert np.allclose(frame.angles[0], [0.1, 0.2, 0.3]) and np.all(np.isnan(frame.angles[1]))
    assert np.allclose(frame.camera_from_marker()[7][:3, 3], [0.1, 0.2, 0.5])
