"""Drive the puppetcap studio in headless Chromium, its camera fed by the virtual studio.

Chromium (Debian's ``/usr/bin/chromium``, driven by Playwright for Python) gets a fake
camera that plays a Y4M file in a loop (``--use-file-for-fake-video-capture``); the page
sends its frames to a real ``puppetcap studio`` server, as it would a webcam's. Shared by
``make demo`` (``main``: a whole session, with screenshots), the browser tests
(``tests/studio/test_browser_studio.py``) and the speed benchmark
(``benchmarks/bench_studio_live.py``).

Videos: the puppet performing CMU 11_01 (a soccer kick, ASF/AMC, not in the database the
demo and the tests build from ``cmu/bvh`` and Bandai Namco), 640x480 at 30 fps; and five
key poses of the same kick, each held still for :data:`HOLD_S` seconds after a
:data:`GAP_S` second gap without the puppet, so a driver can tell where the loop starts.

Usage: ``python scripts/studio_browser.py --db DB --out DIR`` (``--help`` for the rest).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import queue
import shutil
import subprocess
import sys
import threading
import time
import urllib.request
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from rich.console import Console

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = "/usr/bin/chromium"
PUPPETCAP = [sys.executable, "-m", "puppetcap"]
KICK = "cmu/asfamc/11_01.amc"
FPS = 30
SIZE = (640, 480)
#: Seconds each key pose is held in the key-pose video, and the gap before the first.
HOLD_S = 2.5
GAP_S = 1.0
#: Generous waits: a loaded 2-core machine may compile the tracker's kernels on the first frame.
FIRST_POSE_TIMEOUT_S = 600.0
STEP_TIMEOUT_S = 120.0

console = Console(stderr=True, highlight=False)


# ---- videos and database --------------------------------------------------------------------


def run_cli(*args: str, timeout: float = 900.0) -> subprocess.CompletedProcess[str]:
    """Run ``puppetcap ARGS...``; raise with its stderr if it fails."""
    done = subprocess.run(
        [*PUPPETCAP, *args], capture_output=True, text=True, timeout=timeout, check=False
    )
    if done.returncode != 0:
        raise RuntimeError(f"puppetcap {' '.join(args)} failed: {done.stderr.strip()[-2000:]}")
    return done


def write_y4m(path: Path, frames: Iterable[np.ndarray], fps: int = FPS) -> Path:
    """Write BGR frames as an I420 Y4M (what Chromium's fake camera reads), atomically."""
    tmp = path.with_name(path.name + ".part")
    with tmp.open("wb") as out:
        header_written = False
        for frame in frames:
            height, width = frame.shape[:2]
            if not header_written:
                out.write(f"YUV4MPEG2 W{width} H{height} F{fps}:1 Ip A1:1 C420jpeg\n".encode())
                header_written = True
            out.write(b"FRAME\n")
            out.write(cv2.cvtColor(frame, cv2.COLOR_BGR2YUV_I420).tobytes())
    os.replace(tmp, path)
    return path


def read_y4m(path: Path) -> Iterator[np.ndarray]:
    """Yield the BGR frames of an I420 Y4M (:func:`write_y4m`, ``puppetcap simulate``)."""
    with path.open("rb") as stream:
        header = stream.readline().decode("ascii").split()
        tags = {t[0]: t[1:] for t in header[1:]}
        width, height = int(tags["W"]), int(tags["H"])
        size = width * height * 3 // 2
        while stream.readline().startswith(b"FRAME"):
            data = stream.read(size)
            if len(data) < size:
                return
            yuv = np.frombuffer(data, np.uint8).reshape(height * 3 // 2, width)
            yield cv2.cvtColor(yuv, cv2.COLOR_YUV2BGR_I420)


def kick_video(data: Path, workdir: Path) -> Path:
    """Render the puppet performing the CMU 11_01 kick, 640x480, 30 fps (about 5 s)."""
    path = workdir / "kick-11_01.y4m"
    if not path.exists():
        workdir.mkdir(parents=True, exist_ok=True)
        run_cli(
            "simulate", str(data / KICK), "--rig", "humanoid-10", "-o", str(path),
            "--size", f"{SIZE[0]}x{SIZE[1]}", "--fps", str(FPS), "--seed", "1",
        )  # fmt: skip
    return path


def keypose_video(data: Path, workdir: Path, n: int = 5) -> Path:
    """Five key poses of the 11_01 kick, each held :data:`HOLD_S` s, after an empty gap."""
    path = workdir / f"kick-11_01-{n}-keyposes.y4m"
    if path.exists():
        return path
    stills = workdir / f"kick-11_01-{n}-keyposes"
    run_cli(
        "simulate", str(data / KICK), "--rig", "humanoid-10", "-o", str(stills),
        "--size", f"{SIZE[0]}x{SIZE[1]}", "--seed", "1", "--keyframes", str(n),
    )  # fmt: skip
    poses = [cv2.imread(str(p)) for p in sorted(stills.glob("*.png"))]
    if len(poses) != n or any(p is None for p in poses):
        raise RuntimeError(f"{stills}: expected {n} rendered key poses")
    # The gap shows the studio's empty background (a corner of the first still, no markers).
    empty = np.empty_like(poses[0])
    empty[:] = np.median(poses[0][:8, :8].reshape(-1, 3), axis=0)

    def frames() -> Iterator[np.ndarray]:
        for _ in range(round(GAP_S * FPS)):
            yield empty
        for pose in poses:
            for _ in range(round(HOLD_S * FPS)):
                yield pose

    write_y4m(path, frames())
    shutil.rmtree(stills, ignore_errors=True)
    return path


#: The virtual camera of the ChArUco video: focal length, principal point (pixels), distortion.
CHARUCO_FOCAL_PX = 600.0
CHARUCO_CENTRE_PX = (318.0, 243.0)
CHARUCO_DISTORTION = (-0.1, 0.03, 0.0, 0.0, 0.0)


def charuco_camera() -> Any:
    """Return the camera that films the ChArUco video (640x480, :data:`CHARUCO_FOCAL_PX`, ...)."""
    from puppetcap.capture.camera import CameraModel

    matrix = np.array(
        [
            [CHARUCO_FOCAL_PX, 0.0, CHARUCO_CENTRE_PX[0]],
            [0.0, CHARUCO_FOCAL_PX, CHARUCO_CENTRE_PX[1]],
            [0.0, 0.0, 1.0],
        ]
    )
    return CameraModel(matrix, np.array(CHARUCO_DISTORTION), SIZE[0], SIZE[1])


def charuco_video(workdir: Path) -> Path:
    """Render the ChArUco board moved through 14 poses (held 0.8 s each), 640x480, 30 fps."""
    from puppetcap.sim.charuco import moving_board_poses, render_board_views

    path = workdir / "charuco-board.y4m"
    if not path.exists():
        workdir.mkdir(parents=True, exist_ok=True)
        poses = moving_board_poses()
        write_y4m(path, render_board_views(charuco_camera(), poses, seed=3))
    return path


#: Bone-length changes of the puppet in the calibration video (the bones whose length
#: ``rig calibrate`` measures: a child joint continues them), relative.
PUPPET_LENGTH_SCALE = {"upper_arm_l": 1.12, "upper_arm_r": 0.9, "thigh_l": 0.88, "thigh_r": 1.1}
#: Seconds of the calibration video: empty, rest pose, then each move in turn.
PUPPET_GAP_S, PUPPET_REST_S, PUPPET_MOVE_S = 1.0, 3.0, 2.5


def perturbed_puppet() -> Any:
    """Return humanoid-10 with the bone lengths of :data:`PUPPET_LENGTH_SCALE` (a real puppet)."""
    from dataclasses import replace

    from puppetcap.rig.model import load_rig

    rig = load_rig("humanoid-10")
    segments = list(rig.segments)
    for s, seg in enumerate(rig.segments):
        scale = PUPPET_LENGTH_SCALE.get(seg.name)
        if scale is None:
            continue
        segments[s] = replace(seg, length=seg.length * scale)
        for c in rig.children(s):
            segments[c] = replace(segments[c], position=rig.segments[c].position * scale)
    return rig.with_segments(tuple(segments), name="humanoid-10")


def puppet_calibration_video(workdir: Path) -> Path:
    """Film the perturbed puppet: a gap, the rest pose held, then each limb moved in turn.

    Moves (both sides together, smooth, markers kept facing the camera): the shoulders
    swing up/down and forward/back, the elbows bend, the hips swing forward/back and
    sideways, the knees bend; :data:`PUPPET_MOVE_S` seconds each.
    """
    from puppetcap.rig.kinematics import forward_kinematics
    from puppetcap.sim.studio import Studio as VirtualStudio
    from puppetcap.sim.studio import StudioSettings
    from puppetcap.skeleton.rotations import matrix_from_axis_angle

    path = workdir / "puppet-calibration.y4m"
    if path.exists():
        return path
    workdir.mkdir(parents=True, exist_ok=True)
    rig = perturbed_puppet()
    names = list(rig.names)
    n_rest, n_move = round(PUPPET_REST_S * FPS), round(PUPPET_MOVE_S * FPS)
    # (axis, amplitude in radians, wave): "out" goes 0 -> 1 -> 0, "swing" 0 -> 1 -> -1 -> 0;
    # in-plane turns first (the markers keep facing the camera), then towards it
    moves: list[dict[str, list[tuple[tuple[float, float, float], float, str]]]] = [
        {
            "upper_arm_l": [((0, 0, 1), 0.6, "out"), ((0, 1, 0), 0.5, "swing")],
            "upper_arm_r": [((0, 0, 1), -0.6, "out"), ((0, 1, 0), -0.5, "swing")],
        },
        {"forearm_l": [((0, -1, 0), 0.6, "swing")], "forearm_r": [((0, 1, 0), 0.6, "swing")]},
        {
            "thigh_l": [((0, 0, 1), 0.5, "swing"), ((1, 0, 0), -0.35, "out")],
            "thigh_r": [((0, 0, 1), -0.5, "swing"), ((1, 0, 0), -0.35, "out")],
        },
        {"shin_l": [((1, 0, 0), 0.9, "swing")], "shin_r": [((1, 0, 0), 0.9, "swing")]},
    ]
    n = n_rest + n_move * len(moves)
    joints = np.broadcast_to(np.eye(3), (n, rig.n_segments, 3, 3)).copy()
    phase = np.linspace(0.0, 2.0 * np.pi, n_move, endpoint=False)
    for m, move in enumerate(moves):
        for name, axes in move.items():
            s = names.index(name)
            for f in range(n_move):
                rotation = np.eye(3)
                for axis, amplitude, wave in axes:
                    w = np.sin(phase[f] / 2) ** 2 if wave == "out" else np.sin(phase[f])
                    rotation = rotation @ matrix_from_axis_angle(
                        np.asarray(axis, float), amplitude * w
                    )
                joints[n_rest + m * n_move + f, s] = rotation
    root = np.broadcast_to(rig.segments[0].position, (n, 3))
    world = forward_kinematics(rig, joints, root)
    stage = VirtualStudio.from_world_poses(
        rig, world, float(FPS), StudioSettings(width=SIZE[0], height=SIZE[1], seed=4)
    )
    frames = [frame for frame, *_ in stage.frames()]
    empty = np.empty_like(frames[0])
    empty[:] = np.median(frames[0][:8, :8].reshape(-1, 3), axis=0)
    write_y4m(path, [empty] * round(PUPPET_GAP_S * FPS) + frames)
    return path


def build_database(data: Path, out: Path) -> Path:
    """Build the demo's motion database: the shared CMU BVH and Bandai Namco dataset-1."""
    if not out.exists():
        run_cli(
            "db", "build", str(data / "cmu" / "bvh"), str(data / "bandai" / "dataset-1" / "data"),
            "-o", str(out), "--rig", "humanoid-10", "--fps", str(FPS),
        )  # fmt: skip
    return out


# ---- the server -------------------------------------------------------------------------------


class StudioServer:
    """``puppetcap studio --no-browser --port 0`` in a subprocess; ``url`` once it listens."""

    def __init__(self, db: Path, project: Path, log: Path, *extra: str) -> None:
        self.log_path = log
        project.mkdir(parents=True, exist_ok=True)
        log.parent.mkdir(parents=True, exist_ok=True)
        self._log = log.open("w")
        self.process = subprocess.Popen(
            [*PUPPETCAP, "studio", "--no-browser", "--port", "0", "--project", str(project),
             "--db", str(db), *extra],
            stdout=subprocess.PIPE, stderr=self._log, text=True,
        )  # fmt: skip
        lines: queue.Queue[str] = queue.Queue()
        stdout = self.process.stdout
        if stdout is None:
            raise RuntimeError("no stdout from the studio server")

        def pump() -> None:
            for line in stdout:
                lines.put(line)
                self._log.write(line)
                self._log.flush()

        threading.Thread(target=pump, daemon=True).start()
        deadline = time.monotonic() + STEP_TIMEOUT_S * 2
        self.url = ""
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"studio server exited: {log.read_text()[-2000:]}")
            try:
                line = lines.get(timeout=0.5)
            except queue.Empty:
                continue
            if line.startswith("puppetcap studio: "):
                self.url = line.split(": ", 1)[1].strip()
                break
        if not self.url:
            self.stop()
            raise RuntimeError(f"studio server did not start: {log.read_text()[-2000:]}")

    @property
    def pid(self) -> int:
        """The server's process id."""
        return self.process.pid

    def rss_mb(self) -> float:
        """Resident memory of the server process, MB (from /proc)."""
        for line in Path(f"/proc/{self.pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
        return math.nan

    def alive(self) -> bool:
        """Whether the server still runs."""
        return self.process.poll() is None

    def api(self, path: str, timeout_s: float = 60.0) -> Any:
        """GET ``path`` (``/api/...``) from the server; its JSON answer."""
        with urllib.request.urlopen(self.url.rstrip("/") + path, timeout=timeout_s) as answer:
            return json.loads(answer.read())

    def stop(self) -> None:
        """Terminate the server (kill it if it does not stop within 20 s)."""
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout=20)
        self._log.close()

    def __enter__(self) -> StudioServer:
        """Use the running server."""
        return self

    def __exit__(self, *exc: object) -> None:
        """Stop the server."""
        self.stop()


# ---- the browser ------------------------------------------------------------------------------


def launch_chromium(playwright: Any, video: Path, headless: bool = True) -> Any:
    """Debian's Chromium with the Y4M as its camera (looped) and software WebGL."""
    if not Path(CHROMIUM).exists():
        raise RuntimeError(f"{CHROMIUM} is missing: run make install (apt-get install chromium)")
    return playwright.chromium.launch(
        executable_path=CHROMIUM,
        headless=headless,
        args=[
            "--use-fake-ui-for-media-stream",
            "--use-fake-device-for-media-stream",
            f"--use-file-for-fake-video-capture={video.resolve()}",
            "--enable-unsafe-swiftshader",
            "--ignore-gpu-blocklist",
            "--autoplay-policy=no-user-gesture-required",
        ],
    )


def drawn_fraction(png: bytes) -> float:
    """Share of a 3D-view screenshot's pixels the scene alone never gives: the character's.

    The studio's scene is dark and grey (background, floor, grid and fog: every channel
    below 90 of 255, channels within 15 of each other). A character's shaded body is
    light or coloured: a pixel counts when its brightest channel is above 110 or its
    channels differ by over 32 (Michelle's dark skin and hair are coloured, not light).
    A view without the character, or a blank canvas, gives 0.
    """
    image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    if image is None:
        raise ValueError("screenshot is not a PNG")
    brightest = image.max(axis=2)
    spread = brightest.astype(np.int16) - image.min(axis=2)
    return float(((brightest > 110) | (spread > 32)).mean())


def image_difference(png_a: bytes, png_b: bytes) -> float:
    """Mean absolute difference of two screenshots of the same size, 0-255."""
    a = cv2.imdecode(np.frombuffer(png_a, np.uint8), cv2.IMREAD_GRAYSCALE)
    b = cv2.imdecode(np.frombuffer(png_b, np.uint8), cv2.IMREAD_GRAYSCALE)
    return float(np.abs(a.astype(np.int16) - b.astype(np.int16)).mean())


def view_motion(
    grab: Callable[[], bytes], threshold: float, timeout_s: float = 20.0
) -> tuple[bytes, float, float]:
    """Screenshot a view (``grab``) until it differs from the first by over ``threshold``.

    A loaded machine can leave the page's drawing a second or more behind, so two
    screenshots a fixed time apart may show the same frame of a playing motion. A single
    frame can also show the character turned edge-on or half out of view, so the share
    of the view it covers is the largest over every screenshot taken.

    Returns
    -------
    png : bytes
        The last screenshot.
    difference : float
        The largest mean absolute difference from the first screenshot, 0-255.
    drawn : float
        The largest ``drawn_fraction`` over the screenshots, 0-1.
    """
    first = grab()
    deadline = time.monotonic() + timeout_s
    largest, png, drawn = 0.0, first, drawn_fraction(first)
    while largest <= threshold and time.monotonic() < deadline:
        time.sleep(0.4)
        png = grab()
        largest = max(largest, image_difference(first, png))
        drawn = max(drawn, drawn_fraction(png))
    return png, largest, drawn


def rotation_change_deg(pose_a: dict[str, Any], pose_b: dict[str, Any]) -> float:
    """Largest rotation between two pose messages' joint quaternions, degrees."""
    qa = {j["name"]: j["quaternion"] for j in pose_a["joints"] if j.get("quaternion")}
    worst = 0.0
    for joint in pose_b["joints"]:
        q = joint.get("quaternion")
        if not q or joint["name"] not in qa:
            continue
        dot = abs(float(np.dot(np.asarray(q, float), np.asarray(qa[joint["name"]], float))))
        worst = max(worst, math.degrees(2.0 * math.acos(min(1.0, dot))))
    return worst


class StudioPage:
    """The studio page in a browser, driven through its ``data-testid`` hooks.

    A new project opens the set-up dialog at the first start; it is closed unless
    ``keep_setup`` (the set-up tests drive it). ``two_cameras``: the browser's fake camera
    plays two cameras side by side (:func:`side_by_side_video`), and the page sees them as
    two cameras (:data:`TWO_CAMERAS_JS`).
    """

    def __init__(
        self,
        browser: Any,
        url: str,
        shots: Path | None = None,
        keep_setup: bool = False,
        two_cameras: bool = False,
    ) -> None:
        self.context = browser.new_context(
            viewport={"width": 1600, "height": 900}, accept_downloads=True
        )
        if two_cameras:  # the fake camera's side-by-side video as two cameras
            self.context.add_init_script(TWO_CAMERAS_JS)
        self.page = self.context.new_page()
        self.errors: list[str] = []
        self.page.on("pageerror", lambda error: self.errors.append(str(error)))
        self.shots = shots
        if shots is not None:
            shots.mkdir(parents=True, exist_ok=True)
        self.page.goto(url)
        self.page.wait_for_function("() => window.__studio && window.__studio.status !== null")
        if not keep_setup:
            self.close_setup()

    def close_setup(self) -> None:
        """Close the set-up dialog if it is open (a new project opens it at the first start)."""
        if self.testid("setup").is_visible():
            self.testid("setup-close").click()
            self.page.wait_for_function(
                "() => document.querySelector('[data-testid=setup]').hidden", timeout=10_000
            )

    def testid(self, name: str) -> Any:
        """The page's element with ``data-testid=name`` (a Playwright locator)."""
        return self.page.get_by_test_id(name)

    def probe(self, expression: str) -> Any:
        """Evaluate ``expression`` with ``s`` bound to the page's ``window.__studio``."""
        return self.page.evaluate(f"() => {{ const s = window.__studio; return {expression}; }}")

    def wait(self, expression: str, timeout_s: float = STEP_TIMEOUT_S) -> None:
        """Wait until ``expression`` (``s`` = ``window.__studio``) is true in the page."""
        self.page.wait_for_function(
            f"() => {{ const s = window.__studio; return !!({expression}); }}",
            timeout=timeout_s * 1000,
            polling=100,
        )

    def screenshot(self, name: str) -> Path | None:
        """Save a screenshot of the page as ``NAME.png`` in the shots folder (if any)."""
        if self.shots is None:
            return None
        path = self.shots / f"{name}.png"
        self.page.screenshot(path=str(path))
        return path

    def view_png(self) -> bytes:
        """Screenshot the 3D view's canvas (PNG bytes)."""
        png: bytes = self.testid("view3d").screenshot(timeout=60_000)
        return png

    def wait_live(self, min_markers: int = 6, timeout_s: float = FIRST_POSE_TIMEOUT_S) -> None:
        """Until the server has answered frames and sees at least ``min_markers`` markers."""
        self.wait(f"s.answered() > 3 && s.markerCount >= {min_markers}", timeout_s)

    def take_count(self) -> int:
        """How many takes the page lists."""
        return int(self.testid("take-item").count())

    def record_take(self, seconds: float) -> dict[str, Any]:
        """Record a continuous take: R, the 3-2-1 countdown, ``seconds`` recording, R again."""
        before = self.take_count()
        self.page.keyboard.press("r")
        self.page.wait_for_function(
            "() => document.querySelector('[data-testid=record-continuous]')"
            ".dataset.recording === 'true'",
            timeout=STEP_TIMEOUT_S * 1000,
        )
        time.sleep(seconds)
        self.page.keyboard.press("r")
        self.page.wait_for_function(
            f"() => document.querySelectorAll('[data-testid=take-item]').length > {before}",
            timeout=STEP_TIMEOUT_S * 1000,
        )
        return self.selected_take()

    def selected_take(self) -> dict[str, Any]:
        """Describe the selected take in the list: its id, mode and name."""
        item = self.page.locator("[data-testid=take-item].selected")
        return {
            "id": item.get_attribute("data-take-id"),
            "mode": item.get_attribute("data-mode"),
            "name": item.locator(".take-name").inner_text(),
        }

    def _new_pose(self, after_frame: int, timeout_s: float = 30.0) -> dict[str, Any]:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            pose = self.probe("s.lastPose()")
            if pose is not None and pose["frame"] > after_frame:
                return dict(pose)
            time.sleep(0.05)
        raise TimeoutError("no new pose from the server")

    def _stable_pose(self, still_frames: int = 1, tol_deg: float = 1.5) -> dict[str, Any]:
        """Wait until the puppet holds still (``still_frames`` answers within ``tol_deg``)."""
        pose = self._new_pose(-1)
        still = 0
        deadline = time.monotonic() + STEP_TIMEOUT_S
        while time.monotonic() < deadline:
            nxt = self._new_pose(pose["frame"])
            enough = len(nxt["markers"]) >= 6
            still = still + 1 if enough and rotation_change_deg(pose, nxt) < tol_deg else 0
            pose = nxt
            if still >= still_frames:
                return pose
        raise TimeoutError("the puppet never held still")

    def take_key_poses(self, n: int = 5) -> dict[str, Any]:
        """Key poses from the key-pose video: one Space per held pose, in the video's order.

        The loop starts with a gap without the puppet (0 markers); after it, each pose is
        held still: the driver presses Space when the pose is steady and waits for the
        next pose (a change of more than 10 degrees) before the next Space, as a user
        would. Then Enter saves the key poses as a take.
        """
        before = self.take_count()
        deadline = time.monotonic() + STEP_TIMEOUT_S
        while self.probe("s.markerCount") != 0:  # the gap: the loop's start
            if time.monotonic() > deadline:
                raise TimeoutError("the key-pose video's empty gap never came")
            time.sleep(0.05)
        for i in range(n):
            pose = self._stable_pose()
            self.page.keyboard.press("Space")
            self.wait(f"s.keyframes() >= {i + 1}", STEP_TIMEOUT_S)
            if i + 1 < n:
                limit = time.monotonic() + STEP_TIMEOUT_S
                while rotation_change_deg(pose, self._new_pose(pose["frame"])) < 10.0:
                    if time.monotonic() > limit:
                        raise TimeoutError("the next key pose never came")
        self.page.keyboard.press("Enter")
        self.page.wait_for_function(
            f"() => document.querySelectorAll('[data-testid=take-item]').length > {before}",
            timeout=STEP_TIMEOUT_S * 1000,
        )
        return self.selected_take()

    def find(self) -> list[dict[str, str]]:
        """Search the selected take; the results shown (class and motion id, in rank order)."""
        self.page.evaluate("() => { window.__studio.lastFind = null; }")
        self.testid("find-motion").click()
        self.wait("s.lastFind !== null", STEP_TIMEOUT_S)
        items = self.testid("result-item")
        return [
            {
                "class": str(items.nth(i).get_attribute("data-class")),
                "motion_id": str(items.nth(i).get_attribute("data-motion-id")),
            }
            for i in range(items.count())
        ]

    def pick(self, index: int) -> None:
        """Pick result ``index`` with the keyboard (arrows, Enter) and wait until it plays."""
        results = self.page.get_by_test_id("result-list")
        results.focus()
        active = int(self.page.evaluate(
            "() => [...document.querySelectorAll('[data-testid=result-item]')]"
            ".findIndex((e) => e.classList.contains('active'))"
        ))  # fmt: skip
        key = "ArrowDown" if index >= active else "ArrowUp"
        for _ in range(abs(index - active)):
            self.page.keyboard.press(key)
        self.page.keyboard.press("Enter")
        self.wait("s.mode() === 'result'", STEP_TIMEOUT_S)
        self.page.wait_for_function(
            "() => document.querySelector('[data-testid=play]').dataset.playing === 'true'",
            timeout=30_000,
        )

    def set_follow_timing(self, on: bool) -> None:
        """Set "follow my timing" and wait until the result is reloaded with it."""
        box = self.testid("follow-timing")
        if box.is_checked() != on:
            box.click()
            suffix = "1" if on else "0"
            self.page.wait_for_function(
                "() => document.querySelector('[data-testid=export-glb]')"
                f".href.endsWith('follow_timing={suffix}')",
                timeout=30_000,
            )
            self.wait("s.mode() === 'result'", STEP_TIMEOUT_S)

    def export(self, kind: str, dest: Path) -> Path:
        """Click Export GLB / BVH and save the download to ``dest``."""
        with self.page.expect_download(timeout=STEP_TIMEOUT_S * 1000) as info:
            self.testid(f"export-{kind}").click()
        info.value.save_as(str(dest))
        return dest

    def close(self) -> None:
        """Close the page's browser context."""
        self.context.close()


# ---- two cameras ------------------------------------------------------------------------------
# Chromium's file-backed fake camera (--use-file-for-fake-video-capture) exposes one device
# whatever --use-fake-device-for-media-stream=device-count=N says (checked with Chromium 156:
# device-count=2 gives two devices only without a file, and those show test patterns, not the
# puppet). So the two cameras' videos are played side by side in one Y4M (1280x480) by that one
# fake device, and the page is given two cameras that are its halves: an init script lists two
# video inputs and answers getUserMedia for either with the real fake device's track cropped
# to its half (MediaStreamTrackProcessor -> VideoFrame visibleRect -> MediaStreamTrackGenerator).
# Both halves come from the same captured frame, as from two synchronised webcams; everything
# after getUserMedia (the page's chooser, videos, frame worker, socket, server) is the real path.

TWO_CAMERAS_JS = """
(() => {
  const media = navigator.mediaDevices;
  const realGetUserMedia = media.getUserMedia.bind(media);
  const realEnumerate = media.enumerateDevices.bind(media);
  const ids = ["puppet-camera-0", "puppet-camera-1"];
  const devices = ids.map((deviceId, i) => ({
    deviceId, groupId: "virtual-studio", kind: "videoinput",
    label: `virtual studio camera ${i}`, toJSON() { return this; },
  }));
  media.enumerateDevices = async () =>
    [...(await realEnumerate()).filter((d) => d.kind !== "videoinput"), ...devices];
  media.getUserMedia = async (constraints) => {
    const video = constraints && constraints.video;
    if (!video) return realGetUserMedia(constraints);
    const wanted = video.deviceId && (video.deviceId.exact || video.deviceId);
    const camera = Math.max(0, ids.indexOf(wanted));
    const source = (await realGetUserMedia({ video: { width: 1280, height: 480 } }))
      .getVideoTracks()[0];
    const reader = new MediaStreamTrackProcessor({ track: source }).readable.getReader();
    const generator = new MediaStreamTrackGenerator({ kind: "video" });
    const writer = generator.writable.getWriter();
    (async () => {
      for (;;) {
        const { value, done } = await reader.read();
        if (done) break;
        const half = value.displayWidth / 2;
        const frame = new VideoFrame(value, {
          visibleRect: { x: camera * half, y: 0, width: half, height: value.displayHeight },
          displayWidth: half, displayHeight: value.displayHeight,
        });
        value.close();
        try { await writer.write(frame); } catch { frame.close(); break; }
      }
      source.stop();
    })();
    const settings = generator.getSettings.bind(generator);
    generator.getSettings = () => ({ ...settings(), deviceId: ids[camera] });
    const stop = generator.stop.bind(generator);
    generator.stop = () => { stop(); source.stop(); };
    return new MediaStream([generator]);
  };
})();
"""


def side_by_side_video(left: Path, right: Path, out: Path) -> Path:
    """Write two cameras' Y4Ms (same size, same instants) as one, side by side, atomically."""
    if not out.exists():
        frames = (np.hstack([a, b]) for a, b in zip(read_y4m(left), read_y4m(right), strict=False))
        write_y4m(out, frames)
    return out


# ---- make demo --------------------------------------------------------------------------------


def demo(db: Path, out: Path, data: Path) -> list[Path]:
    """Run a studio session on the kick video: live, a 4 s take, Find, play, exports."""
    from playwright.sync_api import sync_playwright

    shots: list[Path | None] = []
    out.mkdir(parents=True, exist_ok=True)
    video = kick_video(data, out)
    with (
        StudioServer(db, out / "project", out / "server.log") as server,
        sync_playwright() as pw,
    ):
        browser = launch_chromium(pw, video)
        studio = StudioPage(browser, server.url, out)
        console.print(f"studio at {server.url}; waiting for the first poses (the tracker warms up)")
        studio.wait_live()
        time.sleep(2.0)
        shots.append(studio.screenshot("studio-1-live"))
        take = studio.record_take(4.0)
        console.print(f"recorded take {take['name']!r}")
        results = studio.find()
        shots.append(studio.screenshot("studio-2-find"))
        console.print("found: " + ", ".join(f"{r['class']} {r['motion_id']}" for r in results))
        kick = next((i for i, r in enumerate(results) if r["class"] == "kick"), 0)
        studio.pick(kick)
        time.sleep(1.5)
        shots.append(studio.screenshot("studio-3-use"))
        studio.set_follow_timing(True)
        glb = studio.export("glb", out / "studio-kick.glb")
        bvh = studio.export("bvh", out / "studio-kick.bvh")
        console.print(f"exported {glb.name} and {bvh.name}")
        studio.close()
        browser.close()
    return [s for s in shots if s is not None]


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python scripts/studio_browser.py`` (``make demo``)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--db", type=Path, required=True, help="motion database")
    parser.add_argument("--out", type=Path, required=True, help="folder for screenshots etc.")
    parser.add_argument("--data", type=Path, default=None, help="data folder (default: found)")
    args = parser.parse_args(argv)
    from puppetcap.paths import resolve_data_dir

    data = args.data if args.data is not None else resolve_data_dir()
    for shot in demo(args.db.resolve(), args.out.resolve(), data):
        console.print(f"screenshot {shot}")
    return 0


if __name__ == "__main__":
    with contextlib.suppress(KeyboardInterrupt):
        sys.exit(main())
