"""Bad input and abuse against a real studio server (uvicorn in a subprocess).

Each case gets a 4xx or an error message on the socket, and the server goes on serving the
next client: frames that are not JPEG, empty, 20 MB or 8000x8000; 500 frames in one second;
a socket closed in the middle of a frame; bad control messages; unknown take and result
ids and ``..`` in ids and names; a foreign ``Origin`` on the WebSocket and on ``POST``,
``PATCH`` and ``DELETE``. Takes on disk survive the server being killed with SIGKILL in the
middle of writing one.
"""

from __future__ import annotations

import base64
import contextlib
import json
import os
import socket
import struct
import threading
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import ClientConnection, connect

from puppetcap.capture.camera import camera_to_dict, default_camera
from puppetcap.pipeline import PuppetPipeline, track_file_frame
from puppetcap.pose.trackfile import TrackFrame, read_track
from puppetcap.rig import load_rig
from puppetcap.studio.takes import TakeStore

UNKNOWN_TAKE = "take-20200101-000000-abcd"


def answer_to(ws: ClientConnection, frame: bytes, frame_id: int) -> dict[str, Any]:
    """Send one frame with its id; the pose, error or dropped answer for it."""
    ws.send(json.dumps({"type": "frame_id", "id": frame_id}))
    ws.send(frame)
    while True:
        message = json.loads(ws.recv(timeout=120))
        if message.get("client_frame") == frame_id:
            return message


def control_answer(ws: ClientConnection, text: str) -> dict[str, Any]:
    """Send a text message; the next answer."""
    ws.send(text)
    return json.loads(ws.recv(timeout=60))


def rss_mb(pid: int) -> float:
    """Resident memory of a process, MB."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise AssertionError("no VmRSS")


def still_serving(studio: Any, frame: bytes) -> None:
    """A new client gets a pose for a good frame and the status answers."""
    assert studio.alive()
    code, _ = studio.json("GET", "/api/status")
    assert code == 200
    with connect(studio.ws_url, max_size=None) as ws:
        assert answer_to(ws, frame, 1)["type"] == "pose"


@pytest.fixture(scope="module")
def good(kick_jpegs: list[bytes]) -> bytes:
    """A real JPEG of the virtual studio."""
    return kick_jpegs[0]


def test_bad_frames_get_an_error_and_the_socket_stays_usable(
    module_studio: Any, good: bytes, kick_video: Path
) -> None:
    png = cv2.imencode(".png", cv2.imdecode(np.frombuffer(good, np.uint8), cv2.IMREAD_COLOR))[1]
    huge = cv2.imencode(".jpg", np.zeros((8000, 8000), np.uint8), [cv2.IMWRITE_JPEG_QUALITY, 50])
    cases = {
        "not jpeg": (png.tobytes(), "expected JPEG bytes"),
        "text bytes": (b"hello, this is not an image", "expected JPEG bytes"),
        "empty": (b"", "empty (0 bytes)"),
        "20 MB": (good[:2] + os.urandom(20 * 1024 * 1024), "over the limit"),
        "8000x8000": (huge[1].tobytes(), "8000x8000"),
        "cut in its headers": (good[:100], "frame header"),
        "cut after its headers": (good[:400], "does not decode"),
        "no frame header": (b"\xff\xd8\xff\xd9", "frame header"),
    }
    with connect(module_studio.ws_url, max_size=None) as ws:
        for k, (name, (data, expected)) in enumerate(cases.items()):
            answer = answer_to(ws, data, k)
            assert answer["type"] == "error", name
            assert expected in answer["message"], (name, answer["message"])
            assert "\n" not in answer["message"]
            # the same socket still works
            assert answer_to(ws, good, 100 + k)["type"] == "pose", name
    still_serving(module_studio, good)


def test_bad_control_messages_get_an_error(module_studio: Any, good: bytes) -> None:
    with connect(module_studio.ws_url, max_size=None) as ws:
        for text, expected in (
            ("{not json", "not valid JSON"),
            ("[1, 2]", 'expected {"type"'),
            ('{"type": "launch"}', "unknown type 'launch'"),
            ('{"type": "record_stop", "name": 7}', "name: expected a string"),
            ('{"type": "keyframes_done", "name": "' + "x" * 200 + '"}', "1 to 80 characters"),
            ('{"type": "record_stop"}', "nothing recorded"),
            (json.dumps({"type": "x", "pad": "y" * 5000}), "over 4096 characters"),
        ):
            answer = control_answer(ws, text)
            assert answer["type"] == "error" and expected in answer["message"], (text, answer)
        assert answer_to(ws, good, 1)["type"] == "pose"


def test_500_frames_in_one_second_are_dropped_not_queued(
    module_studio: Any, kick_jpegs: list[bytes]
) -> None:
    before = rss_mb(module_studio.process.pid)
    n = 500
    answers: list[dict[str, Any]] = []
    with connect(module_studio.ws_url, max_size=None) as ws:

        def flood() -> None:
            start = time.monotonic()
            for k in range(n):
                ws.send(json.dumps({"type": "frame_id", "id": k}))
                ws.send(kick_jpegs[k % len(kick_jpegs)])
                time.sleep(max(0.0, start + (k + 1) / n - time.monotonic()))

        sender = threading.Thread(target=flood)
        sender.start()
        settled: set[int] = set()
        while len(settled) < n:
            message = json.loads(ws.recv(timeout=120))
            if message["type"] in ("pose", "dropped"):
                answers.append(message)
                settled.add(message["client_frame"])
        sender.join()
    poses = [a for a in answers if a["type"] == "pose"]
    dropped = [a for a in answers if a["type"] == "dropped"]
    assert len(poses) + len(dropped) == n and settled == set(range(n))
    assert dropped, "500 frames a second cannot all be processed on 2 cores"
    # the newest frame always wins: the last frame sent is processed, not dropped
    assert poses[-1]["client_frame"] == n - 1
    assert poses[-1]["dropped"] == len(dropped)
    grown = rss_mb(module_studio.process.pid) - before
    assert grown < 150, f"resident memory grew by {grown:.0f} MB"
    still_serving(module_studio, kick_jpegs[0])


def raw_websocket(port: int) -> socket.socket:
    """A TCP socket that completed the WebSocket handshake of /ws/live."""
    sock = socket.create_connection(("127.0.0.1", port), timeout=30)
    key = base64.b64encode(os.urandom(16)).decode()
    sock.sendall(
        (
            f"GET /ws/live HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
            f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
            "Sec-WebSocket-Version: 13\r\n\r\n"
        ).encode()
    )
    reply = b""
    while b"\r\n\r\n" not in reply:
        chunk = sock.recv(4096)
        assert chunk, "handshake: connection closed"
        reply += chunk
    assert reply.startswith(b"HTTP/1.1 101"), reply[:100]
    return sock


def test_socket_closed_mid_frame(module_studio: Any, good: bytes) -> None:
    # a binary frame announced as 200 kB, cut after 10 kB
    sock = raw_websocket(module_studio.port)
    mask = os.urandom(4)
    sock.sendall(struct.pack("!BBQ", 0x82, 0x80 | 127, 200_000) + mask + good[:10_000])
    sock.close()
    # a whole frame, then gone before the answer
    sock = raw_websocket(module_studio.port)
    payload = bytes(b ^ mask[i % 4] for i, b in enumerate(good))
    sock.sendall(struct.pack("!BBQ", 0x82, 0x80 | 127, len(good)) + mask + payload)
    sock.close()
    # a client that vanishes with frames in flight
    with contextlib.suppress(OSError, ConnectionClosed), connect(module_studio.ws_url) as ws:
        ws.send(good)
        ws.send(good)
        ws.socket.shutdown(socket.SHUT_RDWR)
        ws.socket.close()
    time.sleep(1.0)
    still_serving(module_studio, good)


def test_unknown_ids_and_dot_dot_get_404(module_studio: Any, good: bytes) -> None:
    studio = module_studio
    for method, path, body in (
        ("GET", f"/api/takes/{UNKNOWN_TAKE}", None),
        ("PATCH", f"/api/takes/{UNKNOWN_TAKE}", {"name": "x"}),
        ("DELETE", f"/api/takes/{UNKNOWN_TAKE}", None),
        ("POST", f"/api/takes/{UNKNOWN_TAKE}/search", {}),
        ("GET", "/api/takes/..", None),
        ("GET", "/api/takes/..%2F..%2Fetc%2Fpasswd", None),
        ("GET", "/api/takes/%2e%2e", None),
        ("DELETE", "/api/takes/../../takes", None),
        ("GET", f"/api/results/{UNKNOWN_TAKE}.m1.0-10/animation", None),
        ("GET", f"/api/results/{UNKNOWN_TAKE}.m1.0-10/thumbnail.gif", None),
        ("GET", "/api/results/../../etc/export.glb", None),
        ("GET", "/api/results/..%2Fcache/export.bvh", None),
        ("GET", "/api/results/not-a-result/animation", None),
        ("GET", "/api/no-such-route", None),
    ):
        code, answer = studio.json(method, path, body)
        assert code == 404, (method, path, code, answer)
        assert isinstance(answer["error"], str) and answer["error"], path
    # a real take, then result ids that do not fit it or the database
    with connect(studio.ws_url, max_size=None) as ws:
        ws.send(json.dumps({"type": "record_start"}))
        for k in range(3):
            answer_to(ws, good, k)
        ws.send(json.dumps({"type": "record_stop", "name": "../../outside"}))
        while (message := json.loads(ws.recv(timeout=60)))["type"] != "take_saved":
            pass
    take = message["take"]
    assert take["name"] == "../../outside"  # a name is text, never a file name
    files = sorted(p.name for p in (studio.project / "takes").iterdir())
    assert f"{take['id']}.json" in files and all(f.startswith("take-") for f in files)
    assert not (studio.project.parent / "outside").exists()
    for rid in (f"{take['id']}.m999999.0-10", f"{take['id']}.m1.5-2", f"{take['id']}.m1.0-99999"):
        code, answer = studio.json("GET", f"/api/results/{rid}/animation")
        assert code == 404, (rid, answer)
    code, found = studio.json("POST", f"/api/takes/{take['id']}/search", {})
    assert code == 200
    rid = found["results"][0]["id"]
    for path, expected in (
        (f"/api/results/{rid}/animation?follow_timing=2", "follow_timing"),
        (f"/api/results/{rid}/export.exe", "expected .glb or .bvh"),
    ):
        code, answer = studio.json("GET", path)
        assert code == 400 and expected in answer["error"], (path, answer)
    for body, expected in (
        ({"name": ""}, "1 to 80 characters"),
        ({"name": "a\nb"}, "control characters"),
        ({"name": ["x"]}, "expected a string"),
        ({"title": "x"}, '{"name"'),
        (b"{broken", "not valid JSON"),
        (b'{"name": "' + b"x" * 1_000_000 + b'"}', "request body over 65536 bytes"),
    ):
        code, answer = studio.json("PATCH", f"/api/takes/{take['id']}", body)
        assert code == 400 and expected in answer["error"], (body, answer)
    for body in ({"top": 0}, {"top": "5"}, {"top": 1000}):
        code, answer = studio.json("POST", f"/api/takes/{take['id']}/search", body)
        assert code == 400 and "top" in answer["error"]
    code, _ = studio.json("GET", f"/api/takes/{take['id']}")
    assert code == 200
    still_serving(studio, good)


def test_foreign_origin_is_refused(module_studio: Any, good: bytes) -> None:
    studio = module_studio
    evil = "http://evil.example"
    with pytest.raises(InvalidStatus) as refused:
        connect(studio.ws_url, origin=evil)
    assert refused.value.response.status_code == 403
    with connect(studio.ws_url, origin=studio.origin, max_size=None) as ws:
        assert answer_to(ws, good, 1)["type"] == "pose"
    with connect(studio.ws_url, max_size=None) as ws:  # no Origin: not a browser
        ws.send(json.dumps({"type": "record_start"}))
        answer_to(ws, good, 1)
        ws.send(json.dumps({"type": "record_stop"}))
        while (message := json.loads(ws.recv(timeout=60)))["type"] != "take_saved":
            pass
    take_id = message["take"]["id"]
    headers = {"Origin": evil, "Content-Type": "application/json"}
    for method, path, body in (
        ("POST", f"/api/takes/{take_id}/search", {}),
        ("PATCH", f"/api/takes/{take_id}", {"name": "hijacked"}),
        ("DELETE", f"/api/takes/{take_id}", None),
    ):
        code, answer = studio.json(method, path, body, headers=headers)
        assert code == 403 and "evil.example" in answer["error"], (method, answer)
    code, info = studio.json("GET", f"/api/takes/{take_id}")
    assert code == 200 and info["take"]["name"] != "hijacked"
    own = {"Origin": studio.origin}
    code, renamed = studio.json("PATCH", f"/api/takes/{take_id}", {"name": "mine"}, headers=own)
    assert code == 200 and renamed["name"] == "mine"
    still_serving(studio, good)


def big_take(project: Path, kick_jpegs: list[bytes], n_frames: int) -> str:
    """Write a long continuous take (real tracked frames, repeated) into a project."""
    rig = load_rig("humanoid-10")
    camera = default_camera(640, 480)
    tracker = PuppetPipeline(rig, camera, smooth=True)
    tracked = [
        track_file_frame(tracker.process(cv2.imdecode(np.frombuffer(j, np.uint8), 1)), 0.0)
        for j in kick_jpegs[:30]
    ]
    frames = [
        TrackFrame(k / 30.0, f.markers, f.angles, f.states)
        for k, f in zip(range(n_frames), tracked * (n_frames // len(tracked) + 1), strict=False)
    ]
    info = TakeStore(project, rig.name).save("continuous", frames, 30.0, camera_to_dict(camera))
    return info.id


def test_takes_survive_sigkill_mid_write(
    tmp_path: Path, start_studio: Any, cmu_db: Path, kick_jpegs: list[bytes]
) -> None:
    project = tmp_path / "project"
    take_id = big_take(project, kick_jpegs, 2000)
    folder = project / "takes"
    take_file = folder / f"{take_id}.json"
    assert take_file.stat().st_size > 3_000_000
    names: set[str] = {read_track_name(take_file)}
    killed_mid_write = 0
    for attempt in range(2):
        studio = start_studio(project, "--db", str(cmu_db))
        stop = threading.Event()

        def rename(server: Any = studio, k: int = attempt, stop: Any = stop) -> None:
            for n in range(1000):
                if stop.is_set():
                    return
                name = f"name {k}.{n}"
                names.add(name)
                try:
                    server.json("PATCH", f"/api/takes/{take_id}", {"name": name}, timeout=60)
                except OSError:
                    return

        writer = threading.Thread(target=rename)
        writer.start()
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not list(folder.glob(".*.tmp")):
            time.sleep(0.001)
        leftovers = list(folder.glob(".*.tmp"))
        studio.kill()  # SIGKILL while the rename is being written
        stop.set()
        writer.join()
        killed_mid_write += bool(leftovers)
        # the take file is whole: the old or the new version, never a mix
        track = read_track(take_file)
        assert track.n_frames == 2000
        assert read_track_name(take_file) in names
    assert killed_mid_write >= 1, "the server was never killed mid-write"
    studio = start_studio(project, "--db", str(cmu_db))
    code, listed = studio.json("GET", "/api/takes")
    assert code == 200 and [t["id"] for t in listed["takes"]] == [take_id]
    assert not list(folder.glob(".*.tmp")), "temporary files are cleaned up on start"


def read_track_name(path: Path) -> str:
    """The studio name stored in a take file."""
    return str(json.loads(path.read_text(encoding="utf-8"))["studio"]["name"])
