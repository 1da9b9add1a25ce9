"""The studio server end to end over its real HTTP and WebSocket API (a uvicorn subprocess).

Real JPEGs of real virtual-studio frames go over the live socket; the takes they make are
searched in a real database of CMU motions, played, rendered and exported, and the files
are checked by the Khronos glTF validator and ``puppetcap info``.
"""

from __future__ import annotations

import io
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import imageio.v2 as imageio
import numpy as np
import pytest
from websockets.sync.client import ClientConnection, connect

from khronos import khronos_validate
from puppetcap.formats.gltf import load_gltf, skin_skeleton
from puppetcap.pose.trackfile import read_track

MANNEQUIN_BONES = {"Hips", "Spine", "Chest", "Head", "LeftUpperArm", "RightLowerLeg"}


def stream(ws: ClientConnection, frames: list[bytes], in_flight: int = 2) -> list[dict[str, Any]]:
    """Send frames as the page does (at most ``in_flight`` unanswered); every answer."""
    answers: list[dict[str, Any]] = []
    sent = answered = 0
    while answered < len(frames):
        while sent < len(frames) and sent - answered < in_flight:
            ws.send(json.dumps({"type": "frame_id", "id": sent}))
            ws.send(frames[sent])
            sent += 1
        message = json.loads(ws.recv(timeout=120))
        answers.append(message)
        if message["type"] in ("pose", "error", "dropped"):
            answered += 1
    return answers


def recv_type(ws: ClientConnection, kind: str) -> dict[str, Any]:
    """The next message of type ``kind`` (others are skipped)."""
    while True:
        message = json.loads(ws.recv(timeout=120))
        if message["type"] == kind:
            return message


@pytest.fixture
def studio(tmp_path: Path, start_studio: Any, cmu_db: Path) -> Any:
    server = start_studio(tmp_path / "project", "--db", str(cmu_db))
    server.wait_warm()
    return server


def test_status_and_the_mannequin_model(studio: Any, tmp_path: Path) -> None:
    code, status = studio.json("GET", "/api/status")
    assert code == 200
    assert status["rig"]["name"] == "humanoid-10"
    assert status["rig"]["joints"][:2] == ["pelvis", "chest"]
    assert status["rig"]["segments"][3] == {
        "name": "forearm_l",
        "parent": "upper_arm_l",
        "joint": "hinge",
        "position": [0.06, 0.0, 0.0],
        "direction": [1.0, 0.0, 0.0],
        "length": 0.055,
        "marker_id": 3,
        "marker_ids": [3],
    }
    assert status["db"]["n_motions"] > 20 and status["db_message"] is None
    assert status["model"]["name"] == "mannequin"
    assert set(status["model"]["bones"]) >= MANNEQUIN_BONES
    code, headers, glb = studio.request("GET", "/api/model.glb")
    assert code == 200 and headers["content-type"] == "model/gltf-binary"
    path = tmp_path / "model.glb"
    path.write_bytes(glb)
    report = khronos_validate(path)
    assert report["issues"]["numErrors"] == 0
    rig = skin_skeleton(load_gltf(path))
    assert list(rig.skeleton.names) == status["model"]["bones"]


def test_live_frames_give_poses_bones_and_timings(studio: Any, kick_jpegs: list[bytes]) -> None:
    frames = kick_jpegs[:40]
    with connect(studio.ws_url, max_size=None) as ws:
        answers = stream(ws, frames)
    poses = [a for a in answers if a["type"] == "pose"]
    dropped = [a for a in answers if a["type"] == "dropped"]
    assert len(poses) + len(dropped) == len(frames)
    assert not [a for a in answers if a["type"] == "error"]
    # every frame id is answered exactly once, in order
    ids = [a["client_frame"] for a in answers if a["type"] in ("pose", "dropped")]
    assert sorted(ids) == list(range(len(frames)))
    markers = [len(p["markers"]) for p in poses]
    assert np.median(markers) >= 8, markers
    last = poses[-1]
    assert last["size"] == [640, 480]
    assert [j["name"] for j in last["joints"]][:3] == ["pelvis", "chest", "upper_arm_l"]
    for joint in last["joints"]:
        assert joint["state"] in ("observed", "inferred", "predicted", "unknown")
        if joint["quaternion"] is not None:
            assert abs(np.linalg.norm(joint["quaternion"]) - 1.0) < 1e-3
    assert sum(j["state"] == "observed" for j in last["joints"]) >= 6
    for marker in last["markers"]:
        corners = np.array(marker["corners"])
        assert corners.shape == (4, 2) and (corners >= 0).all() and (corners[:, 0] < 640).all()
    bones = last["bones"]
    assert set(bones) >= MANNEQUIN_BONES
    quats = np.array(list(bones.values()))
    assert np.allclose(np.linalg.norm(quats, axis=1), 1.0, atol=1e-3)
    # the puppet moves: the character's bones are not all at rest
    assert np.abs(quats[:, :3]).max() > 0.1
    assert set(last["timings_ms"]) == {"decode", "track", "pose", "retarget", "total"}
    assert last["timings_ms"]["total"] >= last["timings_ms"]["track"] > 0
    assert [p["frame"] for p in poses] == list(range(1, len(poses) + 1))


def test_continuous_take_search_play_and_export(
    studio: Any, kick_jpegs: list[bytes], tmp_path: Path
) -> None:
    with connect(studio.ws_url, max_size=None) as ws:
        ws.send(json.dumps({"type": "record_start"}))
        assert recv_type(ws, "recording")["recording"] is True
        answers = stream(ws, kick_jpegs)
        assert all(a["recording"] for a in answers if a["type"] == "pose")
        ws.send(json.dumps({"type": "record_stop", "name": "my kick"}))
        saved = recv_type(ws, "take_saved")["take"]
    assert saved["name"] == "my kick" and saved["mode"] == "continuous"
    n_poses = sum(a["type"] == "pose" for a in answers)
    assert saved["n_frames"] == n_poses
    take_id = saved["id"]
    # the take is a track file that the search command reads too
    track = read_track(studio.project / "takes" / f"{take_id}.json")
    assert track.n_frames == n_poses and track.rig == "humanoid-10"
    code, listed = studio.json("GET", "/api/takes")
    assert code == 200 and [t["id"] for t in listed["takes"]] == [take_id]
    code, renamed = studio.json("PATCH", f"/api/takes/{take_id}", {"name": "kick, take 2"})
    assert code == 200 and renamed["name"] == "kick, take 2"
    code, replay = studio.json("GET", f"/api/takes/{take_id}")
    assert code == 200 and len(replay["frames"]) == n_poses
    assert set(replay["frames"][10]["bones"]) >= MANNEQUIN_BONES

    code, found = studio.json("POST", f"/api/takes/{take_id}/search", {"top": 5})
    assert code == 200, found
    assert found["mode"] == "continuous" and len(found["results"]) == 5
    top3 = [r["class"] for r in found["results"][:3]]
    assert "kick" in top3, found["results"]
    best = next(r for r in found["results"] if r["class"] == "kick")
    rid = best["id"]

    code, headers, gif = studio.request("GET", f"/api/results/{rid}/thumbnail.gif")
    assert code == 200 and headers["content-type"] == "image/gif"
    thumbs = imageio.mimread(io.BytesIO(gif))
    assert len(thumbs) > 3 and thumbs[0].shape[:2] == (160, 160)
    assert np.std(np.asarray(thumbs[0], float)) > 5  # not a blank image

    code, anim = studio.json("GET", f"/api/results/{rid}/animation?follow_timing=0")
    assert code == 200
    start, end = best["frames"]
    assert abs(anim["n_frames"] - (end - start + 1)) <= 1 and anim["fps"] == 30.0
    assert len(anim["rotations"]) == anim["n_frames"]
    assert len(anim["rotations"][0]) == len(anim["bones"])
    assert len(anim["root_positions"]) == anim["n_frames"]
    contacts = anim["contacts"]
    assert len(contacts["left_foot"]) == anim["n_frames"]
    assert any(contacts["left_foot"]) or any(contacts["right_foot"])
    assert len(anim["ghost"]["rotations"]) == n_poses
    code, timed = studio.json("GET", f"/api/results/{rid}/animation?follow_timing=1")
    assert code == 200 and timed["follow_timing"] is True
    # re-timed to the take: as long as the take
    take_span = replay["frames"][-1]["t"] - replay["frames"][0]["t"]
    assert abs(timed["n_frames"] / timed["fps"] - take_span) < 0.2

    code, headers, glb = studio.request("GET", f"/api/results/{rid}/export.glb?follow_timing=1")
    assert code == 200 and "attachment" in headers["content-disposition"]
    exported = tmp_path / "export.glb"
    exported.write_bytes(glb)
    report = khronos_validate(exported)
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"][:3]
    assert len(list((studio.project / "exports").glob("*.glb"))) == 1
    code, headers, bvh = studio.request("GET", f"/api/results/{rid}/export.bvh")
    assert code == 200
    bvh_path = tmp_path / "export.bvh"
    bvh_path.write_bytes(bvh)
    info = subprocess.run(
        [sys.executable, "-m", "puppetcap", "info", str(bvh_path), "--json"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert info.returncode == 0, info.stderr
    assert json.loads(info.stdout)["frames"] == anim["n_frames"]


def test_key_poses_make_a_keyframe_take(studio: Any, kick_jpegs: list[bytes]) -> None:
    with connect(studio.ws_url, max_size=None) as ws:
        counts = []
        for k in range(3):
            ws.send(json.dumps({"type": "keyframe"}))
            assert recv_type(ws, "keyframe_pending")["frames"] == 5
            answers = stream(ws, kick_jpegs[30 * k : 30 * k + 6], in_flight=1)
            counts += [a["count"] for a in answers if a["type"] == "keyframe_added"]
        ws.send(json.dumps({"type": "keyframes_done"}))
        saved = recv_type(ws, "take_saved")["take"]
    assert counts == [1, 2, 3]
    assert saved["mode"] == "keyframe" and saved["n_frames"] == 3
    code, found = studio.json("POST", f"/api/takes/{saved['id']}/search", {})
    assert code == 200 and found["mode"] == "keyframe" and len(found["results"]) == 5


def test_takes_survive_a_restart_and_can_be_deleted(
    tmp_path: Path, start_studio: Any, cmu_db: Path, kick_jpegs: list[bytes]
) -> None:
    project = tmp_path / "project"
    first = start_studio(project, "--db", str(cmu_db))
    with connect(first.ws_url, max_size=None) as ws:
        ws.send(json.dumps({"type": "record_start"}))
        kept = sum(a["type"] == "pose" for a in stream(ws, kick_jpegs[:10]))
        ws.send(json.dumps({"type": "record_stop", "name": "kept"}))
        saved = recv_type(ws, "take_saved")["take"]
    # a page that goes away mid-take (a reload) keeps what it recorded
    with connect(first.ws_url, max_size=None) as ws:
        ws.send(json.dumps({"type": "record_start"}))
        cut = sum(a["type"] == "pose" for a in stream(ws, kick_jpegs[10:17]))
    deadline = time.monotonic() + 30
    while len(first.json("GET", "/api/takes")[1]["takes"]) < 2 and time.monotonic() < deadline:
        time.sleep(0.2)
    code, listed = first.json("GET", "/api/takes")
    assert [t["n_frames"] for t in listed["takes"]] == [cut, kept]
    first.kill()
    second = start_studio(project, "--db", str(cmu_db))
    code, after = second.json("GET", "/api/takes")
    assert code == 200 and after == listed and saved in after["takes"]
    for take in after["takes"]:
        code, _ = second.json("DELETE", f"/api/takes/{take['id']}")
        assert code == 204
    code, listed = second.json("GET", "/api/takes")
    assert listed["takes"] == []
    code, body = second.json("GET", f"/api/takes/{saved['id']}")
    assert code == 404 and "take" in body["error"]
