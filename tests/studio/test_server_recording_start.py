"""Frames on their way when Start is pressed stay out of the recording (real server, socket).

The page sends each frame with its capture time ``t`` and at most two frames are in flight,
so when the user presses Start (a puppet calibration, a continuous take) a frame sent just
before may still wait at the server, and one captured just before may be sent just after
the start message. Those frames show the puppet before the recording: here the perturbed
puppet's arms swung out (``studio_browser.puppet_calibration_video``), then the rest pose.
Counted, they made the first frames of the rest pose and started the recording again
(``restarts``) as soon as the real rest pose came; a take got frames from before its
countdown ended.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import cv2
import pytest
from test_server_protocol import recv_type
from websockets.sync.client import ClientConnection, connect

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))

import studio_browser as sb

#: When Start is pressed, on the page's clock (milliseconds); frames come every STEP_MS.
START_MS = 1_000_000.0
STEP_MS = 33.3


@pytest.fixture(scope="module")
def puppet_jpegs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, list[bytes]]:
    """JPEGs of the puppet video: ``rest`` (the rest pose) and ``swung`` (arms swung out)."""
    video = sb.puppet_calibration_video(tmp_path_factory.mktemp("puppet-video"))
    images = list(sb.read_y4m(video))
    gap, rest = round(sb.PUPPET_GAP_S * sb.FPS), round(sb.PUPPET_REST_S * sb.FPS)

    def jpegs(first: int, last: int) -> list[bytes]:
        return [
            cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes()
            for image in images[gap + first : gap + last]
        ]

    # the first move (both upper arms) is at its widest about a quarter of the way in
    quarter = round(sb.PUPPET_MOVE_S * sb.FPS) // 4
    return {
        "rest": jpegs(0, rest),
        "swung": jpegs(rest + quarter - 5, rest + quarter),
        "moving": jpegs(rest, rest + 2 * quarter),
    }


def send_frame(ws: ClientConnection, frame_id: int, t_ms: float, jpeg: bytes) -> None:
    """Send one frame as the page does: its id and capture time, then the JPEG."""
    ws.send(json.dumps({"type": "frame_id", "id": frame_id, "t": round(t_ms, 1)}))
    ws.send(jpeg)


def answers_of(ws: ClientConnection, ids: set[int]) -> dict[int, dict[str, Any]]:
    """Read until every frame of ``ids`` is answered (pose, dropped or error)."""
    out: dict[int, dict[str, Any]] = {}
    while not ids <= out.keys():
        message = json.loads(ws.recv(timeout=120))
        if message["type"] in ("pose", "dropped", "error") and "client_frame" in message:
            out[message["client_frame"]] = message
    return out


def stream_timed(
    ws: ClientConnection, jpegs: list[bytes], first_id: int, first_t_ms: float
) -> list[dict[str, Any]]:
    """Send frames STEP_MS apart from ``first_t_ms``, at most two unanswered; the poses."""
    poses: list[dict[str, Any]] = []
    sent = answered = 0
    while answered < len(jpegs):
        while sent < len(jpegs) and sent - answered < 2:
            send_frame(ws, first_id + sent, first_t_ms + sent * STEP_MS, jpegs[sent])
            sent += 1
        message = json.loads(ws.recv(timeout=120))
        if message["type"] in ("pose", "dropped", "error") and "client_frame" in message:
            answered += 1
            assert message["type"] != "error", message
            if message["type"] == "pose":
                poses.append(message)
    return poses


def start_with_frames_on_their_way(
    ws: ClientConnection, start: dict[str, Any], answer: str, swung: list[bytes]
) -> dict[int, dict[str, Any]]:
    """Start (``start`` at START_MS) with five frames captured before it on their way.

    Two are sent just before the start message (they may wait at the server until after
    it); three are sent once the start is answered (captured before Start, encoded and
    sent after it), so at least the last of them is processed while recording. Their
    answers (pose or dropped) by frame id.
    """
    times = [START_MS - (len(swung) - k) * STEP_MS for k in range(len(swung))]
    for k in range(2):
        send_frame(ws, k, times[k], swung[k])
    ws.send(json.dumps({**start, "t": START_MS}))
    out: dict[int, dict[str, Any]] = {}
    while True:  # the start's answer, and the answers to the first frames meanwhile
        message = json.loads(ws.recv(timeout=120))
        if message["type"] == answer:
            break
        if "client_frame" in message:
            out[message["client_frame"]] = message
    for k in range(2, len(swung)):
        send_frame(ws, k, times[k], swung[k])
    out.update(answers_of(ws, set(range(len(swung))) - out.keys()))
    return out


def test_puppet_calibration_leaves_out_frames_captured_before_start(
    tmp_path: Path, start_studio: Any, puppet_jpegs: dict[str, list[bytes]]
) -> None:
    server = start_studio(tmp_path / "project", "--no-build-db")
    rest = puppet_jpegs["rest"]
    with connect(server.ws_url, max_size=None) as ws:
        before = start_with_frames_on_their_way(
            ws, {"type": "puppet_start"}, "puppet_recording", puppet_jpegs["swung"]
        )
        # the swung-out frames are answered but not recorded
        assert all(a["type"] in ("pose", "dropped") for a in before.values()), before
        early = [a["puppet"] for a in before.values() if "puppet" in a]
        print({k: (a["type"], a.get("puppet", {}).get("rest_frames")) for k, a in before.items()})
        assert early, "no frame was answered while recording"
        assert all(p["rest_frames"] == 0 and p["restarts"] == 0 for p in early), early
        at_rest = stream_timed(ws, rest, 5, START_MS + STEP_MS)
        progress = at_rest[-1]["puppet"]
        print("at rest", progress)
        # every rest frame counts, from the first: the rest pose was not started again
        assert progress["restarts"] == 0, progress
        assert not progress["rest_ended"] and progress["rest_frames"] == len(at_rest), progress
        moving = stream_timed(
            ws, puppet_jpegs["moving"], 5 + len(rest), START_MS + (1 + len(rest)) * STEP_MS
        )
        progress = moving[-1]["puppet"]
        print("moving", progress)
        assert progress["rest_ended"] and progress["restarts"] == 0, progress
        # the rest pose ends where the arms start to swing, less its last 0.1 s (by the
        # server's clock: more frames on a quick machine)
        assert progress["rest_frames"] >= len(at_rest) // 2, progress
        assert progress["moved_frames"] >= len(moving) - 10, progress


def test_a_take_leaves_out_frames_captured_before_start(
    tmp_path: Path, start_studio: Any, puppet_jpegs: dict[str, list[bytes]]
) -> None:
    server = start_studio(tmp_path / "project", "--no-build-db")
    with connect(server.ws_url, max_size=None) as ws:
        before = start_with_frames_on_their_way(
            ws, {"type": "record_start"}, "recording", puppet_jpegs["swung"]
        )
        assert all(a["type"] in ("pose", "dropped") for a in before.values()), before
        poses = stream_timed(ws, puppet_jpegs["rest"][:12], 5, START_MS + STEP_MS)
        ws.send(json.dumps({"type": "record_stop", "name": "after-start"}))
        saved = recv_type(ws, "take_saved")["take"]
        print("poses after start", len(poses), "take frames", saved["n_frames"])
        assert saved["n_frames"] == len(poses) > 0
        # a start time that is not a number: one clear line, and the socket goes on
        ws.send(json.dumps({"type": "puppet_start", "t": "soon"}))
        refused = recv_type(ws, "error")
        assert refused["control"] == "puppet_start", refused
        assert refused["message"].startswith("puppet_start t: expected"), refused
        assert stream_timed(ws, puppet_jpegs["rest"][:2], 100, START_MS)[-1]["type"] == "pose"
