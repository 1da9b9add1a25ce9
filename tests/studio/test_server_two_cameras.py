"""Two cameras and the multi-face rig in the studio, over the real WebSocket (issue 16).

The virtual studio films the CMU 11_01 kick with two cameras (``simulate --second-camera``)
and writes their true calibration (``--stereo-calib``), which the project uses as its
``camera.yaml``. Frames of both cameras go over the live socket tagged with their camera and
capture time, as the page sends them; the server pairs them and fuses both cameras' markers.

- A marker painted out of camera 0's frames: with one camera its joint is not seen; with
  both it is seen (camera 1's marker), and the answer lists each camera's markers.
- Bad input: a frame for a camera that is not configured, a frame without its capture time,
  frames that cannot be paired, a count of three cameras, two cameras without a two-camera
  calibration: each gets one clear error line, and the server goes on serving.
- ``--rig humanoid-10x2``: live (every marker of a segment carries its segment), capture and
  find against the database of its single-face twin.
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from websockets.sync.client import ClientConnection, connect

from conftest import StereoClip, StudioProcess, launch_studio
from puppetcap.capture.camera import CameraModel, load_camera, load_stereo, save_camera
from puppetcap.capture.errors import CaptureError
from puppetcap.pose.trackfile import read_track
from puppetcap.rig.model import load_rig
from puppetcap.sim.charuco import render_board_views
from puppetcap.studio.errors import StudioError
from puppetcap.studio.pairing import FramePairer, WaitingFrame
from puppetcap.studio.state import Studio, StudioConfig

#: Frames sent per pass (0.8 s of the kick).
N_FRAMES = 24
#: Capture-time step of the frames, milliseconds (30 fps).
STEP_MS = 1000.0 / 30.0


def answers_until(ws: ClientConnection, n_answers: int) -> list[dict[str, Any]]:
    """Read messages until ``n_answers`` pose answers came (errors and drops listed too)."""
    out: list[dict[str, Any]] = []
    while sum(m["type"] == "pose" for m in out) < n_answers:
        out.append(json.loads(ws.recv(timeout=120)))
    return out


def stream_pairs(ws: ClientConnection, pairs: list[tuple[bytes, ...]]) -> list[dict[str, Any]]:
    """Send one frame per camera and step as the page does (ids, cameras, times); every answer.

    At most two sends are in flight; each send is answered by a ``pose`` (or its frames by
    ``dropped``/``error``).
    """
    answers: list[dict[str, Any]] = []
    sent = done = 0
    next_id = 0
    while done < len(pairs):
        while sent < len(pairs) and sent - done < 2:
            for camera, data in enumerate(pairs[sent]):
                t = round(1000.0 + sent * STEP_MS + 0.7 * camera, 1)
                ws.send(json.dumps({"type": "frame_id", "id": next_id, "camera": camera, "t": t}))
                ws.send(data)
                next_id += 1
            sent += 1
        message = json.loads(ws.recv(timeout=120))
        answers.append(message)
        if message["type"] == "pose" or (
            message["type"] in ("dropped", "error") and message.get("camera", 0) == 0
        ):
            done += 1
    return answers


def set_cameras(ws: ClientConnection, count: int) -> dict[str, Any]:
    """Ask for ``count`` cameras; the answer (``cameras`` or ``error``)."""
    ws.send(json.dumps({"type": "cameras", "count": count}))
    while True:
        message = json.loads(ws.recv(timeout=120))
        if message["type"] in ("cameras", "error"):
            return dict(message)


def state_of(pose: dict[str, Any], joint: str) -> str:
    """The state of ``joint`` in a pose answer."""
    return str(next(j["state"] for j in pose["joints"] if j["name"] == joint))


def paint_out(jpeg: bytes, corners: np.ndarray) -> bytes:
    """The frame with the marker inside ``corners`` (pixels) covered by a wood-coloured patch."""
    image = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    centre = corners.mean(axis=0)
    grown = np.rint(centre + 1.35 * (corners - centre)).astype(np.int32)
    cv2.fillConvexPoly(image, grown, (70, 120, 170))
    ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert ok
    return bytes(data.tobytes())


@pytest.fixture(scope="module")
def stereo_studio(
    stereo_clip: Callable[[str], StereoClip], tmp_path_factory: pytest.TempPathFactory
) -> Iterator[tuple[StudioProcess, StereoClip]]:
    """A warmed-up studio whose project calibration is the clip's two cameras (no database)."""
    clip = stereo_clip("humanoid-10")
    project = tmp_path_factory.mktemp("stereo-project")
    (project / "camera.yaml").write_bytes(clip.calibration.read_bytes())
    studio = launch_studio(project, "--no-build-db", "--camera", "0,1")
    try:
        studio.wait_warm()
        yield studio, clip
    finally:
        studio.kill()


def test_a_marker_hidden_from_camera_0_is_seen_through_camera_1(
    stereo_studio: tuple[StudioProcess, StereoClip],
) -> None:
    studio, clip = stereo_studio
    code, status = studio.json("GET", "/api/status")
    assert code == 200
    cameras = status["cameras"]
    assert cameras["available"] == 2 and cameras["requested"] == [0, 1]
    assert cameras["message"] is None and cameras["in_use"] == 0
    assert 0.1 < cameras["second"]["baseline_m"] < 2.0
    first, second = clip.jpegs(0, N_FRAMES), clip.jpegs(1, N_FRAMES)

    with connect(studio.ws_url, max_size=None) as ws:
        assert set_cameras(ws, 2) == {"type": "cameras", "count": 2}
        assert studio.json("GET", "/api/status")[1]["cameras"]["in_use"] == 2
        plain = [
            a
            for a in stream_pairs(ws, list(zip(first, second, strict=True)))
            if a["type"] == "pose"
        ]
    assert len(plain) >= N_FRAMES // 2
    for pose in plain:
        assert pose["cameras"] == 2 and [v["camera"] for v in pose["views"]] == [0, 1]
        assert pose["markers"] == pose["views"][0]["markers"]
        assert len(pose["client_frames"]) == 2 and abs(pose["pair_dt_ms"]) <= 40
    # the segment (not the root) camera 1 sees most often while camera 0 sees it too
    seen = {
        seg: sum(
            any(m["segment"] == seg for m in p["views"][1]["markers"])
            and any(m["segment"] == seg for m in p["views"][0]["markers"])
            for p in plain
        )
        for seg in status["rig"]["joints"][1:]
    }
    joint = max(seen, key=lambda s: seen[s])
    assert seen[joint] >= 0.8 * len(plain), seen
    # paint that marker out of camera 0's frames (where camera 0's first pass found it)
    by_frame = {
        p["client_frames"][0] // 2: next(
            m for m in p["views"][0]["markers"] if m["segment"] == joint
        )
        for p in plain
        if any(m["segment"] == joint for m in p["views"][0]["markers"])
    }
    usable = sorted(by_frame)
    hidden = [paint_out(first[k], np.array(by_frame[k]["corners"])) for k in usable]

    with connect(studio.ws_url, max_size=None) as ws:
        alone = [a for a in stream_pairs(ws, [(h,) for h in hidden]) if a["type"] == "pose"]
    with connect(studio.ws_url, max_size=None) as ws:
        assert set_cameras(ws, 2)["count"] == 2
        pairs = [(h, second[k]) for h, k in zip(hidden, usable, strict=True)]
        both = [a for a in stream_pairs(ws, pairs) if a["type"] == "pose"]

    # camera 0 alone: the marker is gone, the joint is never seen (inferred or predicted)
    assert all(all(m["segment"] != joint for m in p["markers"]) for p in alone)
    assert [state_of(p, joint) for p in alone].count("observed") == 0
    assert {state_of(p, joint) for p in alone} <= {"inferred", "predicted", "unknown"}
    # both cameras: camera 1's marker makes it seen
    from_camera_1 = [
        p for p in both if any(m["segment"] == joint for m in p["views"][1]["markers"])
    ]
    assert len(from_camera_1) >= 0.7 * len(both), (len(from_camera_1), len(both))
    assert all(all(m["segment"] != joint for m in p["views"][0]["markers"]) for p in both)
    observed = [state_of(p, joint) == "observed" for p in from_camera_1]
    assert sum(observed) >= 0.9 * len(observed), [state_of(p, joint) for p in from_camera_1]
    assert studio.json("GET", "/api/status")[1]["cameras"]["in_use"] == 0


def test_two_camera_bad_input_is_answered_and_the_server_goes_on(
    stereo_studio: tuple[StudioProcess, StereoClip],
) -> None:
    studio, clip = stereo_studio
    first, second = clip.jpegs(0, 2), clip.jpegs(1, 2)
    with connect(studio.ws_url, max_size=None) as ws:
        # one camera (the default): a frame for camera 1 is refused
        ws.send(json.dumps({"type": "frame_id", "id": 7, "camera": 1, "t": 0}))
        ws.send(second[0])
        error = json.loads(ws.recv(timeout=60))
        assert error["type"] == "error" and error["client_frame"] == 7
        assert "camera 1" in error["message"] and "camera 0 only" in error["message"]
        bad = set_cameras(ws, 3)
        assert bad["type"] == "error" and "expected count 1 or 2" in bad["message"]
        assert bad["control"] == "cameras"
        assert set_cameras(ws, 2)["count"] == 2
        # a camera that is not configured, and a frame without its capture time
        for meta, expected in (
            ({"camera": 2, "t": 10.0}, "cameras 0 to 1"),
            ({"camera": 0, "t": "soon"}, "capture time in milliseconds"),
            ({"camera": 1}, "capture time t"),
        ):
            ws.send(json.dumps({"type": "frame_id", "id": 8, **meta}))
            ws.send(first[0])
            error = json.loads(ws.recv(timeout=60))
            assert error["type"] == "error" and expected in error["message"], error
            assert error["client_frame"] == 8
        # unpaired: camera 1 is half a second ahead of camera 0's frame
        ws.send(json.dumps({"type": "frame_id", "id": 10, "camera": 0, "t": 0.0}))
        ws.send(first[0])
        ws.send(json.dumps({"type": "frame_id", "id": 11, "camera": 1, "t": 500.0}))
        ws.send(second[0])
        error = json.loads(ws.recv(timeout=60))
        assert error["type"] == "error" and error.get("unpaired") is True
        assert (
            error["client_frame"] == 10 and "no frame of camera 1 within 40 ms" in error["message"]
        )
        # ... and camera 1's frame finds no partner within a second
        started = time.monotonic()
        error = json.loads(ws.recv(timeout=60))
        assert error["type"] == "error" and error["client_frame"] == 11
        assert "no frame of camera 0 came within 1 s" in error["message"]
        assert 0.5 < time.monotonic() - started < 5.0
        # good pairs after all that: a key pose from both cameras, saved as a take
        ws.send(json.dumps({"type": "keyframe"}))
        answers = stream_pairs(ws, [(first[1], second[1])] * 12)
        pose = next(a for a in answers if a["type"] == "pose")
        assert pose["cameras"] == 2 and len(pose["views"][1]["markers"]) > 0
        assert any(a["type"] == "keyframe_added" and a["count"] == 1 for a in answers), answers
        ws.send(json.dumps({"type": "keyframes_done", "name": "two cameras"}))
        while (saved := json.loads(ws.recv(timeout=60)))["type"] != "take_saved":
            pass
    track = read_track(studio.project / "takes" / f"{saved['take']['id']}.json")
    assert track.n_frames == 1 and len(track.camera["more_cameras"]) == 1
    camera0_from_camera1 = np.array(track.camera["more_cameras"][0]["camera0_from_camera"])
    assert 0.1 < np.linalg.norm(camera0_from_camera1[:3, 3]) < 2.0
    assert studio.alive()
    assert studio.json("GET", "/api/status")[0] == 200


def test_two_cameras_without_a_two_camera_calibration(
    tmp_path: Path, stereo_clip: Callable[[str], StereoClip]
) -> None:
    # a one-camera calibration: the studio says in one line how to get a second camera
    project = tmp_path / "project"
    project.mkdir()
    clip = stereo_clip("humanoid-10")
    save_camera(load_camera(clip.calibration), project / "camera.yaml")
    studio = Studio(StudioConfig(project=project, build_db=False, cameras=(0, 1)))
    cameras = studio.cameras_status()
    assert cameras["available"] == 1 and cameras["requested"] == [0, 1]
    message = cameras["message"]
    assert "\n" not in message and message.startswith("camera.yaml has no second camera")
    assert "puppetcap calibrate-camera --images DIR0 DIR1" in message
    session = studio.new_session()
    with pytest.raises(StudioError, match="calibrate-camera --images DIR0 DIR1"):
        studio.control(session, {"type": "cameras", "count": 2})
    assert session.n_cameras == 1
    # no calibration at all: the same advice
    bare = Studio(StudioConfig(project=tmp_path / "bare", build_db=False))
    message = bare.cameras_status()["message"]
    assert message.startswith("no camera calibration") and "--images DIR0 DIR1" in message


def test_calibrating_camera_0_in_the_set_up_keeps_the_second_camera(
    tmp_path: Path, stereo_clip: Callable[[str], StereoClip]
) -> None:
    # a project with a two-camera calibration; the set-up's camera step re-calibrates camera 0
    project = tmp_path / "project"
    project.mkdir()
    clip = stereo_clip("humanoid-10")
    shutil.copy(clip.calibration, project / "camera.yaml")
    _, second_before, pose_before = load_stereo(project / "camera.yaml")
    studio = Studio(StudioConfig(project=project, build_db=False, cameras=(0, 1)))
    assert studio.cameras_status()["available"] == 2
    true_k = np.array([[605.0, 0.0, 321.0], [0.0, 605.0, 238.0], [0.0, 0.0, 1.0]])
    board_camera = CameraModel(true_k, np.zeros(5), 640, 480)
    for image in render_board_views(board_camera, seed=2):
        ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])
        assert ok
        studio.camera_calibration.add(data.tobytes())
    answer = studio.save_camera_calibration()
    assert answer["verdict"] in ("good", "usable") and answer["kept_second_camera"] is True
    first, second, pose = load_stereo(project / "camera.yaml")
    # camera 0 is the new calibration; camera 1 and the pair's pose are as they were
    assert first.focal_length[0] == pytest.approx(605.0, rel=0.02)
    np.testing.assert_allclose(second.camera_matrix, second_before.camera_matrix)
    np.testing.assert_allclose(pose, pose_before, atol=1e-9)
    assert studio.cameras_status()["available"] == 2
    # a project without a second camera gets a one-camera file, and says so
    single = tmp_path / "single"
    single.mkdir()
    alone = Studio(StudioConfig(project=single, build_db=False))
    for image in render_board_views(board_camera, seed=2):
        ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])
        alone.camera_calibration.add(data.tobytes())
    assert alone.save_camera_calibration()["kept_second_camera"] is False
    with pytest.raises(CaptureError, match="no second camera"):
        load_stereo(single / "camera.yaml")


def test_frame_pairing_by_capture_time() -> None:
    def frame(camera: int, t: float, ident: int, arrived: float = 0.0) -> WaitingFrame:
        return WaitingFrame(b"", ident, camera, t, arrived)

    pairer = FramePairer(2, tolerance_ms=40.0, max_wait_s=1.0)
    assert pairer.add(frame(0, 0.0, 1)) == []
    assert pairer.take(0.0) == (None, [])  # waits for camera 1
    assert pairer.add(frame(0, 33.0, 2)) == []
    assert pairer.add(frame(1, 35.0, 3)) == []
    pair, refused = pairer.take(0.0)
    # the newest pair; camera 0's older frame is superseded
    assert pair is not None and [f.client_frame for f in pair] == [2, 3]
    assert [(r.frame.client_frame, r.kind) for r in refused] == [(1, "dropped")]
    assert len(pairer) == 0
    # latest wins: a third waiting frame of one camera drops its oldest
    for k in range(3):
        dropped = pairer.add(frame(0, 100.0 + 33 * k, 10 + k))
    assert [r.frame.client_frame for r in dropped] == [10]
    # nearest in time, not the first within tolerance
    pairer.add(frame(1, 160.0, 20))
    pair, refused = pairer.take(0.0)
    assert pair is not None and [f.client_frame for f in pair] == [12, 20]
    assert [r.frame.client_frame for r in refused] == [11]
    # unpaired: the other camera is past the frame's time; or it waited too long
    pairer.add(frame(1, 400.0, 30, arrived=5.0))
    pairer.add(frame(0, 300.0, 31, arrived=5.0))
    pair, refused = pairer.take(5.0)
    assert pair is None and [(r.frame.client_frame, r.kind) for r in refused] == [(31, "unpaired")]
    assert pairer.take(5.5) == (None, [])
    pair, refused = pairer.take(6.5)
    assert [(r.frame.client_frame, r.kind) for r in refused] == [(30, "unpaired")]
    # one camera: the newest frame, the older one dropped
    single = FramePairer(1)
    single.add(frame(0, 0.0, 1))
    assert [r.frame.client_frame for r in single.add(frame(0, 5.0, 2))] == [1]
    pair, refused = single.take(0.0)
    assert pair is not None and pair[0].client_frame == 2 and refused == []


@pytest.mark.parametrize("rig_name", ["humanoid-10x2", "humanoid-10x4"])
def test_the_multi_face_rig_live_capture_and_find(
    stereo_clip: Callable[[str], StereoClip],
    tmp_path: Path,
    start_studio: Any,
    cmu_db: Path,
    rig_name: str,
) -> None:
    clip = stereo_clip(rig_name)
    rig = load_rig(rig_name)
    studio = start_studio(tmp_path / "project", "--rig", rig_name, "--db", str(cmu_db))
    studio.wait_warm()
    code, status = studio.json("GET", "/api/status")
    assert status["rig"]["name"] == rig_name and status["db"] is not None
    frames = clip.jpegs(0, 120)
    with connect(studio.ws_url, max_size=None) as ws:
        ws.send(json.dumps({"type": "record_start"}))
        answers = stream_pairs(ws, [(f,) for f in frames])
        ws.send(json.dumps({"type": "record_stop", "name": "x2 kick"}))
        while (saved := json.loads(ws.recv(timeout=120)))["type"] != "take_saved":
            pass
    poses = [a for a in answers if a["type"] == "pose"]
    ids = {m["id"] for p in poses for m in p["markers"]}
    assert ids & set(range(10, 20)), ids  # the second faces' markers are seen
    if rig.n_markers > 20:
        assert ids & set(range(20, rig.n_markers)), ids  # and the band's other faces
    for p in poses:  # every marker names its own segment (the overlay colours it by it)
        for m in p["markers"]:
            assert m["segment"] == rig.segments[rig.segment_of_marker(m["id"])].name
    two_markers = [
        p
        for p in poses
        if len({m["id"] for m in p["markers"]}) > len({m["segment"] for m in p["markers"]})
    ]
    assert len(two_markers) >= len(poses) // 2  # segments seen through two markers at once
    assert saved["take"]["n_frames"] == len(poses)
    code, found = studio.json("POST", f"/api/takes/{saved['take']['id']}/search", {"top": 5})
    assert code == 200, found
    assert "kick" in [r["class"] for r in found["results"][:3]], found["results"]
