"""The studio's set-up over its real HTTP API (issue 19): the first-run flow kept across a
restart, camera calibration from posted views, every shared character uploaded, mapped and
playing a kick, and the broken models refused with 4xx while the server keeps serving.

Real servers (uvicorn subprocesses), real JPEGs of the virtual studio's ChArUco board at
known intrinsics, the shared rigged characters and a real CMU database.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from broken_models import broken_models
from test_server_protocol import recv_type, stream
from websockets.sync.client import connect

from puppetcap.capture.camera import CameraModel, load_camera
from puppetcap.cli import main
from puppetcap.formats.gltf import load_gltf_skeleton
from puppetcap.rig.model import load_rig
from puppetcap.sim.charuco import render_board_views

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))

TRUE_K = np.array([[610.0, 0.0, 322.0], [0.0, 610.0, 236.0], [0.0, 0.0, 1.0]])
MODELS = ("RobotExpressive", "Xbot", "Michelle")


@pytest.fixture(scope="module")
def board_jpegs() -> list[bytes]:
    """The 14 board views of ``sim.charuco`` at ``TRUE_K`` as JPEGs (quality 90)."""
    camera = CameraModel(TRUE_K, np.array([-0.08, 0.02, 0.0, 0.0, 0.0]), 640, 480)
    out = []
    for image in render_board_views(camera, seed=5):
        ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])
        assert ok
        out.append(data.tobytes())
    return out


def steps(server: Any) -> dict[str, str]:
    code, state = server.json("GET", "/api/setup")
    assert code == 200
    return {s["name"]: s["state"] for s in state["steps"]}


def test_first_run_flow_step_by_step_survives_a_restart(
    tmp_path: Path, start_studio: Any, board_jpegs: list[bytes], data_dir: Path
) -> None:
    project = tmp_path / "project"
    server = start_studio(project, "--no-build-db")
    code, state = server.json("GET", "/api/setup")
    assert code == 200 and state["first_run"] and state["next"] == "markers"
    assert steps(server) == dict.fromkeys(("markers", "camera", "puppet", "character"), "todo")

    # 1. the marker sheet at 36 mm: the PDF, and the project's rig gets those sizes
    code, headers, pdf = server.request("GET", "/api/markers/sheet.pdf?rig=humanoid-10&size_mm=36")
    assert (
        code == 200 and pdf.startswith(b"%PDF") and "attachment" in headers["content-disposition"]
    )
    code, state = server.json("POST", "/api/markers/choose", {"rig": "humanoid-10", "size_mm": 36})
    assert code == 200 and state["next"] == "camera"
    assert max(s.marker_size for s in load_rig(project / "rig.yaml").segments) == pytest.approx(
        0.036
    )

    # 2. the camera: ten views, one dropped, solved and saved
    for jpeg in board_jpegs[:10]:
        code, views = server.json("POST", "/api/calibration/camera/views", jpeg)
        assert code == 200, views
    assert len(views["views"]) == 10 and views["ready"]
    # poses near the edges show part of the board (16-24 of its 24 corners)
    assert all(v["n_corners"] >= 12 and v["error_px"] < 0.5 for v in views["views"])
    code, views = server.json("DELETE", f"/api/calibration/camera/views/{views['views'][0]['id']}")
    assert code == 200 and len(views["views"]) == 9
    code, solved = server.json("POST", "/api/calibration/camera/solve")
    assert code == 200 and solved["verdict"] in ("good", "usable"), solved
    assert solved["rms_px"] < 0.5
    fx, fy = solved["camera"]["focal_length"]
    assert abs(fx - 610.0) / 610.0 < 0.02 and abs(fy - 610.0) / 610.0 < 0.02
    saved = load_camera(project / "camera.yaml")
    assert (
        abs(saved.principal_point[0] - 322.0) < 2.0 and abs(saved.principal_point[1] - 236.0) < 2.0
    )

    # 3. the puppet: skipped; 4. a character: uploaded and used
    code, state = server.json("POST", "/api/setup/puppet", {"state": "skipped"})
    assert code == 200 and state["next"] == "character"
    model = (data_dir / "models" / "RobotExpressive.glb").read_bytes()
    code, info = server.json("POST", "/api/characters?filename=RobotExpressive.glb", model)
    assert code == 200 and info["complete"], info
    code, info = server.json("POST", "/api/characters/RobotExpressive/use")
    assert code == 200 and info["in_use"]
    code, state = server.json("GET", "/api/setup")
    assert state["complete"] and state["next"] is None
    before = steps(server)
    assert before == {"markers": "done", "camera": "done", "puppet": "skipped", "character": "done"}

    # a restart (SIGKILL, then no options at all): everything is still there and in use
    server.kill()
    again = start_studio(project, "--no-build-db")
    assert steps(again) == before
    code, status = again.json("GET", "/api/status")
    assert status["model"]["name"] == "RobotExpressive"
    assert status["camera"]["focal_length"] == solved["camera"]["focal_length"]
    assert Path(status["rig_file"]) == project / "rig.yaml"
    code, rigs = again.json("GET", "/api/rigs")
    assert rigs["marker_size_mm"] == 36.0
    with connect(again.ws_url, max_size=None) as ws:
        ws.send(board_jpegs[0])
        pose = recv_type(ws, "pose")
    assert pose["metric"] is True and "Head" in pose["bones"]


def test_setup_bad_requests_get_4xx(tmp_path: Path, start_studio: Any) -> None:
    server = start_studio(tmp_path / "project", "--no-build-db")
    for method, path, body, words in [
        ("POST", "/api/setup/printer", {"state": "done"}, "set-up step"),
        ("POST", "/api/setup/camera", {"state": "finished"}, "set-up state"),
        ("GET", "/api/markers/sheet.pdf?rig=../../etc/passwd", None, "rig: expected one of"),
        ("GET", "/api/markers/preview.png?size_mm=500", None, "size_mm: expected 15 to 120"),
        ("GET", "/api/markers/preview.png?size_mm=nan", None, "size_mm: expected millimetres"),
        ("GET", "/api/markers/sheet.pdf?paper=a0", None, "paper: expected a4 or letter"),
        ("POST", "/api/calibration/camera/views", b"\x89PNG not a jpeg", "expected JPEG"),
        ("DELETE", "/api/calibration/camera/views/7", None, "no such view"),
        ("GET", "/api/characters/..%2Fsecret", None, "no such"),
        ("GET", "/api/characters/nobody", None, "no such character"),
        ("PUT", "/api/characters/nobody/bone_map", {"hips": "x"}, "no such character"),
    ]:
        code, answer = server.json(method, path, body)
        assert 400 <= code < 500 and words in answer["error"], (path, code, answer)
    # a plain grey frame has no board; a solve with too few views says redo, with the reason
    grey = cv2.imencode(".jpg", np.full((480, 640, 3), 128, np.uint8))[1].tobytes()
    code, answer = server.json("POST", "/api/calibration/camera/views", grey)
    assert code == 400 and "no ChArUco board" in answer["error"]
    code, answer = server.json("POST", "/api/calibration/camera/solve")
    assert code == 200 and answer["verdict"] == "redo" and "too few views" in answer["reason"]
    assert server.alive()


def test_broken_models_are_refused_and_the_server_goes_on(
    tmp_path: Path, start_studio: Any, data_dir: Path
) -> None:
    server = start_studio(tmp_path / "project", "--no-build-db")
    for name, (path, words) in broken_models(tmp_path / "broken", data_dir).items():
        code, answer = server.json("POST", f"/api/characters?filename={name}", path.read_bytes())
        expected = 413 if name == "oversize.glb" else 400
        assert code == expected and name in answer["error"] and words in answer["error"], answer
        assert "Traceback" not in answer["error"]
        assert server.alive()
    code, listed = server.json("GET", "/api/characters")
    assert code == 200 and listed["characters"] == ["mannequin"]


def test_each_shared_character_maps_automatically_and_plays_a_kick(
    tmp_path: Path, start_studio: Any, cmu_db: Path, kick_jpegs: list[bytes], data_dir: Path
) -> None:
    server = start_studio(tmp_path / "project", "--db", str(cmu_db))
    server.wait_warm()
    with connect(server.ws_url, max_size=None) as ws:
        ws.send(json.dumps({"type": "record_start"}))
        recv_type(ws, "recording")
        stream(ws, kick_jpegs)
        ws.send(json.dumps({"type": "record_stop", "name": "kick"}))
        take = recv_type(ws, "take_saved")["take"]
    code, found = server.json("POST", f"/api/takes/{take['id']}/search", {"top": 5})
    assert code == 200
    kick = next(r for r in found["results"] if r["class"] == "kick")

    for name in MODELS:
        path = data_dir / "models" / f"{name}.glb"
        code, info = server.json("POST", f"/api/characters?filename={name}.glb", path.read_bytes())
        assert code == 200, info
        rows = {r["joint"]: r for r in info["mapping"]}
        assert info["complete"] and all(r["bone"] for r in rows.values() if r["required"]), rows
        _, gltf_rig = load_gltf_skeleton(path)
        assert {b["name"] for b in info["bones"]} == set(gltf_rig.skeleton.names)
        code, info = server.json("POST", f"/api/characters/{name}/use")
        assert code == 200 and info["in_use"]
        # the kick plays on it: its own bones, turning over the clip
        code, animation = server.json("GET", f"/api/results/{kick['id']}/animation")
        assert code == 200 and animation["bones"] == list(gltf_rig.skeleton.names)
        rotations = np.asarray(animation["rotations"])
        assert rotations.shape[0] > 10 and np.ptp(rotations, axis=0).max() > 0.2
        # it follows the puppet live
        with connect(server.ws_url, max_size=None) as ws:
            pose = stream(ws, kick_jpegs[:3])[-1]
        assert set(pose["bones"]) == set(gltf_rig.skeleton.names)
        code, headers, glb = server.request("GET", f"/api/results/{kick['id']}/export.glb")
        assert code == 200 and glb[:4] == b"glTF" and name in headers["content-disposition"]
    code, listed = server.json("GET", "/api/characters")
    assert listed["characters"] == ["mannequin", *sorted(MODELS)]


def test_puppet_calibration_over_the_live_socket(tmp_path: Path, start_studio: Any) -> None:
    """The perturbed puppet's video (``studio_browser.puppet_calibration_video``) frame by
    frame: the rest pose, then each limb moved; the pivot solver of ``rig calibrate`` refined
    on the detected corners (``capture.rig_bundle``), every bone within 5 % of the truth."""
    import studio_browser as sb

    video = sb.puppet_calibration_video(tmp_path / "video")
    frames = []
    for k, image in enumerate(sb.read_y4m(video)):
        if k >= round(sb.PUPPET_GAP_S * sb.FPS):  # from the rest pose on
            frames.append(cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes())
    project = tmp_path / "project"
    server = start_studio(project, "--no-build-db")
    rest = round(sb.PUPPET_REST_S * sb.FPS)
    limbs = [n for n in load_rig("humanoid-10").names if n not in ("pelvis", "chest")]
    with connect(server.ws_url, max_size=None) as ws:
        ws.send(json.dumps({"type": "puppet_start"}))
        assert recv_type(ws, "puppet_recording")
        at_rest = [m["puppet"] for m in stream(ws, frames[:rest]) if m["type"] == "pose"]
        # the pose messages count the rest frames; Finish now is too early: refused, and
        # the recording goes on
        assert at_rest[-1]["rest_frames"] >= rest - 2 and not at_rest[-1]["rest_ended"]
        ws.send(json.dumps({"type": "puppet_stop"}))
        early = recv_type(ws, "puppet_recording")
        assert early["still_recording"] and "rest pose" in early["message"], early
        moving = [m["puppet"] for m in stream(ws, frames[rest:]) if m["type"] == "pose"]
        progress = moving[-1]
        print("progress", progress)
        assert progress["ready"] and progress["rest_ended"]
        assert progress["rest_frames"] >= rest - 5  # the rest pose, less the last 0.1 s
        assert all(progress["turned"][n] >= 3 * progress["min_turned_frames"] for n in limbs)
        ws.send(json.dumps({"type": "puppet_stop"}))
        solving: list[float] = []
        solve_started = time.monotonic()
        while True:  # the solve's progress, then the answer
            message = json.loads(ws.recv(timeout=300))
            if message["type"] == "puppet_solving":
                solving.append(message["fraction"])
            elif message["type"] == "puppet_calibrated":
                answer = message
                break
        print(f"solve {time.monotonic() - solve_started:.1f} s, progress {solving}")
    assert answer["ok"], answer
    assert answer["moved_frames"] > 200 and answer["rest_frames"] > 20
    assert len(solving) >= 3 and solving == sorted(solving) and solving[-1] > 0.5
    assert 0 < answer["corner_rms_px"] < 1.0  # the fit explains the corners to a pixel
    assert len(answer["overlay"]["points"]) == 2 * 10 and answer["overlay"]["size"] == [640, 480]
    saved = load_rig(project / "rig.yaml")
    truth = sb.perturbed_puppet()
    nominal = load_rig("humanoid-10")
    errors, nominal_errors = {}, {}
    for name in sb.PUPPET_LENGTH_SCALE:
        true = next(s.length for s in truth.segments if s.name == name)
        got = next(s.length for s in saved.segments if s.name == name)
        before = next(s.length for s in nominal.segments if s.name == name)
        nominal_errors[name] = abs(before - true) / true
        errors[name] = abs(got - true) / true
    assert min(nominal_errors.values()) > 0.08  # the nominal rig is clearly off
    # issue 19: every calibrated bone within 5 % of the real puppet's (the solver fits the
    # whole puppet to the detected corners, seeded by the joint pivots)
    print("bone length errors", {k: round(100 * v, 2) for k, v in errors.items()}, "%")
    assert max(errors.values()) < 0.05, errors
    _, status = server.json("GET", "/api/status")
    assert Path(status["rig_file"]) == project / "rig.yaml"
    assert steps(server)["puppet"] == "done"
    # the recording, kept: `rig calibrate` solves it again offline, split the same way
    offline = tmp_path / "offline.yaml"
    assert (
        main(["rig", "calibrate", str(project / "puppet-calibration.json"), "-o", str(offline)])
        == 0
    )
    again = load_rig(offline)
    for name in sb.PUPPET_LENGTH_SCALE:
        studio_mm = saved.segments[saved.index(name)].length * 1e3
        offline_mm = again.segments[again.index(name)].length * 1e3
        print(f"{name}: studio {studio_mm:.2f} mm, rig calibrate {offline_mm:.2f} mm")
        assert abs(offline_mm - studio_mm) < 0.005 * studio_mm
