"""Fixtures of the studio tests: real frames, a real database, a real server process.

- ``kick_jpegs``: JPEGs (quality 90) of the virtual studio filming the CMU 11_01 soccer kick
  (ASF/AMC) at 640x480, 30 fps, the first :data:`KICK_FRAMES` frames (4 s);
- ``stereo_clip``: ``stereo_clip(rig)`` -> the same kick filmed by two cameras (``simulate
  --second-camera``, the second 35 degrees round the puppet and 15 up), 640x480, 30 fps,
  :data:`STEREO_FRAMES` frames, with the true two-camera calibration (``--stereo-calib``);
- ``cmu_db``: ``db build`` of the shared CMU BVH files (11_01 is not among them, so a search
  with the kick must find other subjects' kicks);
- ``start_studio``: starts ``puppetcap studio --no-browser --port 0`` in a subprocess (a
  real uvicorn server) and waits for its URL line; every server is killed at the end.
"""

from __future__ import annotations

import http.client
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import cv2
import pytest
from playwright.sync_api import Playwright, sync_playwright

from puppetcap.cli import main
from puppetcap.motiondb.build import build_database
from puppetcap.video import read_frames

#: Frames of the kick take (4 s at 30 fps).
KICK_FRAMES = 120
#: Frames of the two-camera kick (5 s at 30 fps: a 4 s take fits in its loop).
STEREO_FRAMES = 150
#: Where the second camera of the two-camera kick is: azimuth, elevation (degrees).
SECOND_CAMERA = "35,15"


@dataclass(frozen=True)
class StereoClip:
    """The kick filmed by two cameras: both videos (Y4M) and their calibration (YAML)."""

    rig: str
    videos: tuple[Path, Path]
    calibration: Path

    def jpegs(self, camera: int, n: int, quality: int = 90) -> list[bytes]:
        """The first ``n`` frames of camera ``camera`` as JPEG bytes."""
        out = []
        for frame in read_frames(self.videos[camera]):
            ok, data = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, quality])
            assert ok
            out.append(data.tobytes())
            if len(out) == n:
                break
        return out


@pytest.fixture(scope="session")
def stereo_clip(
    data_dir: Path, tmp_path_factory: pytest.TempPathFactory
) -> Callable[[str], StereoClip]:
    """``stereo_clip(rig)``: the CMU 11_01 kick filmed by two cameras (rendered once per rig)."""
    made: dict[str, StereoClip] = {}

    def make(rig: str) -> StereoClip:
        if rig not in made:
            out = tmp_path_factory.mktemp(f"stereo-{rig}")
            videos = (out / "camera0.y4m", out / "camera1.y4m")
            calibration = out / "stereo.yaml"
            code = main(
                [
                    "simulate", str(data_dir / "cmu" / "asfamc" / "11_01.amc"), "--rig", rig,
                    "-o", str(videos[0]), "--size", "640x480", "--fps", "30", "--seed", "1",
                    "--frames", str(STEREO_FRAMES), "--second-camera", SECOND_CAMERA,
                    "--second-output", str(videos[1]), "--stereo-calib", str(calibration),
                ]
            )  # fmt: skip
            assert code == 0
            made[rig] = StereoClip(rig, videos, calibration)
        return made[rig]

    return make


@pytest.fixture(scope="session")
def kick_video(data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The virtual studio's Y4M of the CMU 11_01 kick (I420, 640x480)."""
    out = tmp_path_factory.mktemp("studio-video") / "kick.y4m"
    amc = data_dir / "cmu" / "asfamc" / "11_01.amc"
    args = ["simulate", str(amc), "--rig", "humanoid-10", "-o", str(out)]
    code = main([*args, "--size", "640x480", "--fps", "30", "--seed", "1"])
    assert code == 0
    return out


@pytest.fixture(scope="session")
def kick_jpegs(kick_video: Path) -> list[bytes]:
    """The first KICK_FRAMES frames of the kick video as JPEG bytes."""
    out = []
    for frame in read_frames(kick_video):
        ok, data = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, 90])
        assert ok
        out.append(data.tobytes())
        if len(out) == KICK_FRAMES:
            break
    assert len(out) == KICK_FRAMES
    return out


@pytest.fixture(scope="session")
def cmu_db(data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A motion database of the shared CMU BVH files."""
    out = tmp_path_factory.mktemp("studio-db") / "cmu.db"
    build_database([data_dir / "cmu" / "bvh"], out)
    return out


@dataclass
class StudioProcess:
    """A running ``puppetcap studio`` subprocess."""

    process: subprocess.Popen[str]
    url: str
    project: Path

    @property
    def port(self) -> int:
        """The port it listens on."""
        port = urlsplit(self.url).port
        assert port is not None
        return port

    @property
    def ws_url(self) -> str:
        """The live socket's URL."""
        return f"ws://127.0.0.1:{self.port}/ws/live"

    @property
    def origin(self) -> str:
        """The server's own origin."""
        return f"http://127.0.0.1:{self.port}"

    def request(
        self,
        method: str,
        path: str,
        body: Any = None,
        headers: dict[str, str] | None = None,
        timeout: float = 300.0,
    ) -> tuple[int, dict[str, str], bytes]:
        """One HTTP request; returns (status, headers, body)."""
        connection = http.client.HTTPConnection("127.0.0.1", self.port, timeout=timeout)
        data = (
            json.dumps(body).encode() if body is not None and not isinstance(body, bytes) else body
        )
        try:
            connection.request(method, path, body=data, headers=headers or {})
            response = connection.getresponse()
            return response.status, dict(response.getheaders()), response.read()
        finally:
            connection.close()

    def json(self, method: str, path: str, body: Any = None, **kwargs: Any) -> tuple[int, Any]:
        """One request whose answer is JSON (or empty); returns (status, parsed body)."""
        status, _, data = self.request(method, path, body, **kwargs)
        return status, json.loads(data) if data else None

    def kill(self) -> None:
        """SIGKILL the server and wait for it."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGKILL)
        self.process.wait(timeout=30)

    def alive(self) -> bool:
        """Whether the process still runs."""
        return self.process.poll() is None

    def wait_warm(self, timeout: float = 600.0) -> None:
        """Wait until the server has compiled its kernels (``"warm"`` in the status)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            status, body = self.json("GET", "/api/status")
            if status == 200 and body["warm"]:
                return
            time.sleep(0.5)
        raise AssertionError("the studio did not warm up")


def launch_studio(project: Path, *extra: str, timeout: float = 300.0) -> StudioProcess:
    """Start ``puppetcap studio --no-browser --port 0 --project PROJECT EXTRA...``."""
    command = [sys.executable, "-m", "puppetcap", "studio", "--no-browser", "--port", "0"]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    process = subprocess.Popen(
        [*command, "--project", str(project), *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        env=env,
    )
    deadline = time.monotonic() + timeout
    assert process.stdout is not None
    line = ""
    while time.monotonic() < deadline:
        line = process.stdout.readline()
        if line.startswith("puppetcap studio: ") or not line:
            break
    if not line.startswith("puppetcap studio: "):
        process.kill()
        raise AssertionError(f"studio did not start: {line!r}")
    return StudioProcess(process, line.split(": ", 1)[1].strip(), project)


@pytest.fixture
def start_studio() -> Iterator[Callable[..., StudioProcess]]:
    """``start_studio(project, *extra_args)`` -> a running studio; all killed afterwards."""
    started: list[StudioProcess] = []

    def start(project: Path, *extra: str) -> StudioProcess:
        studio = launch_studio(project, *extra)
        started.append(studio)
        return studio

    yield start
    for studio in started:
        studio.kill()


@pytest.fixture(scope="module")
def module_studio(
    cmu_db: Path, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[StudioProcess]:
    """One warmed-up studio (CMU database, a fresh project) shared by a test module."""
    studio = launch_studio(tmp_path_factory.mktemp("studio-project"), "--db", str(cmu_db))
    try:
        studio.wait_warm()
        yield studio
    finally:
        studio.kill()


@pytest.fixture(scope="module")
def playwright() -> Iterator[Playwright]:
    """Playwright for one test module's real Chromium (``studio_browser.launch_chromium``)."""
    with sync_playwright() as pw:
        yield pw
