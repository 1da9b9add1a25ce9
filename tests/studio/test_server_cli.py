"""``puppetcap studio`` as a command: light start-up, its database defaults, one-line errors."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from websockets.sync.client import connect

from puppetcap.capture.camera import CameraModel, default_camera, save_camera

HEAVY = ("numba", "scipy", "cv2", "starlette", "uvicorn", "websockets", "puppetcap.studio.server")

_PROBE = """
import contextlib, io, json, sys
from puppetcap.cli import main
with contextlib.redirect_stdout(io.StringIO()) as out:
    try:
        main(json.loads(sys.argv[1]))
    except SystemExit:
        pass
print(json.dumps({"help": out.getvalue(), "heavy": [m for m in json.loads(sys.argv[2])
                  if m in sys.modules]}))
"""


def run(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "puppetcap", *args],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
        env=env,
    )


def test_help_stays_light() -> None:
    for argv in (["studio", "--help"], ["model", "mannequin", "--help"]):
        done = subprocess.run(
            [sys.executable, "-c", _PROBE, json.dumps(argv), json.dumps(HEAVY)],
            capture_output=True,
            text=True,
            check=True,
        )
        shown = json.loads(done.stdout)
        assert f"usage: puppetcap {' '.join(argv[:-1])}" in shown["help"]
        assert shown["heavy"] == [], argv


def test_port_in_use_and_bad_options_are_one_line(tmp_path: Path) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        done = run("studio", "--no-browser", "--port", str(port), "--project", str(tmp_path))
    assert done.returncode == 2
    assert done.stderr.strip().splitlines()[-1] == (
        f"cannot listen on 127.0.0.1:{port}: Address already in use"
    )
    assert "Traceback" not in done.stderr
    for args, expected in (
        (["--model", str(tmp_path / "robot.fbx")], "expected a .glb or .gltf character"),
        (["--db", str(tmp_path / "no.db")], "no.db"),
        (["--rig", "no-such-rig"], "no-such-rig"),
        (["--port", "70000"], "--port"),
    ):
        done = run("studio", "--no-browser", "--project", str(tmp_path), *args)
        assert done.returncode == 2, (args, done.stderr)
        assert expected in done.stderr and "Traceback" not in done.stderr, done.stderr


def wait_status(studio: Any, ready: Any, timeout: float = 300.0) -> dict[str, Any]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        code, status = studio.json("GET", "/api/status")
        if code == 200 and ready(status):
            return dict(status)
        time.sleep(0.3)
    raise AssertionError("status never became ready")


def test_database_is_built_from_the_data_found(
    tmp_path: Path, data_dir: Path, start_studio: Any, monkeypatch: Any
) -> None:
    data = tmp_path / "data"
    (data / "cmu" / "bvh").mkdir(parents=True)
    for trial in ("10_01", "10_04", "35_05"):
        (data / "cmu" / "bvh" / f"{trial}.bvh").symlink_to(
            data_dir / "cmu" / "bvh" / f"{trial}.bvh"
        )
    monkeypatch.setenv("PUPPETCAP_DATA", str(data))
    project = tmp_path / "project"
    studio = start_studio(project)
    status = wait_status(studio, lambda s: s["db"] is not None)
    assert status["db"]["n_motions"] == 3 and status["db_message"] is None
    assert Path(status["db"]["path"]) == project / "motion.db"
    # the next start finds the database it built
    studio.kill()
    again = start_studio(project)
    code, status = again.json("GET", "/api/status")
    assert code == 200 and status["db"]["n_motions"] == 3


def test_no_data_says_how_to_get_a_database(
    tmp_path: Path, start_studio: Any, monkeypatch: Any, kick_jpegs: list[bytes]
) -> None:
    monkeypatch.setenv("PUPPETCAP_DATA", str(tmp_path / "empty"))
    studio = start_studio(tmp_path / "project")
    code, status = studio.json("GET", "/api/status")
    assert code == 200 and status["db"] is None
    message = status["db_message"]
    assert "puppetcap data fetch cmu" in message and "puppetcap db build" in message
    assert "\n" not in message
    code, answer = studio.json("POST", "/api/takes/take-20200101-000000-abcd/search", {})
    assert code == 404, answer
    with connect(studio.ws_url, max_size=None) as ws:
        ws.send(json.dumps({"type": "record_start"}))
        for frame in kick_jpegs[:3]:
            ws.send(frame)
            while json.loads(ws.recv(timeout=300))["type"] != "pose":
                pass
        ws.send(json.dumps({"type": "record_stop"}))
        while (saved := json.loads(ws.recv(timeout=60)))["type"] != "take_saved":
            pass
    code, answer = studio.json("POST", f"/api/takes/{saved['take']['id']}/search", {})
    assert code == 503 and answer["error"] == message


def test_the_project_calibration_is_used(
    tmp_path: Path, start_studio: Any, kick_jpegs: list[bytes]
) -> None:
    project = tmp_path / "project"
    project.mkdir()
    guess = default_camera(1280, 960)
    save_camera(
        CameraModel(guess.camera_matrix, np.zeros(5), 1280, 960, False, 0.3),
        project / "camera.yaml",
    )
    studio = start_studio(project, "--no-build-db")
    code, status = studio.json("GET", "/api/status")
    assert code == 200 and status["camera_calibrated"] is True
    assert status["calibration"] == str(project / "camera.yaml")
    wide = cv2.imencode(".jpg", np.full((480, 800, 3), 128, np.uint8))[1].tobytes()
    with connect(studio.ws_url, max_size=None) as ws:
        ws.send(kick_jpegs[0])  # 640x480: the 1280x960 calibration, rescaled
        assert json.loads(ws.recv(timeout=300))["type"] == "pose"
        ws.send(wide)
        answer = json.loads(ws.recv(timeout=60))
        assert answer["type"] == "error" and "aspect ratio" in answer["message"]
