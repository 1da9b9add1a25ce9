"""Frames on their way when Start (or the key) is pressed stay out (real server, socket).

The page sends each frame with its capture time ``t`` and at most two frames are in flight,
so when the user presses Start (a puppet calibration, a continuous take) or the key-pose
key, a frame sent just before may still wait at the server, and one captured just before
may be sent just after the start message. Those frames show the puppet before: here the
perturbed puppet's arms swung out (``studio_browser.puppet_calibration_video``), then the
rest pose. Counted, they made the first frames of the rest pose and started the recording
again (``restarts``) as soon as the real rest pose came; a take got frames from before its
countdown ended; a key pose pressed at rest averaged the swung-out arms in.
"""

from __future__ import annotations

import contextlib
import json
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from test_server_protocol import recv_type
from websockets.sync.client import ClientConnection, connect

from puppetcap.pose.trackfile import read_track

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


def stream_messages(
    ws: ClientConnection, jpegs: list[bytes], first_id: int, first_t_ms: float
) -> list[dict[str, Any]]:
    """Send frames STEP_MS apart from ``first_t_ms``, at most two unanswered; every message
    received until the last frame is answered (none may be an error)."""
    messages: list[dict[str, Any]] = []
    sent = answered = 0
    while answered < len(jpegs):
        while sent < len(jpegs) and sent - answered < 2:
            send_frame(ws, first_id + sent, first_t_ms + sent * STEP_MS, jpegs[sent])
            sent += 1
        message = json.loads(ws.recv(timeout=120))
        assert message["type"] != "error", message
        messages.append(message)
        if message["type"] in ("pose", "dropped") and "client_frame" in message:
            answered += 1
    return messages


def stream_timed(
    ws: ClientConnection, jpegs: list[bytes], first_id: int, first_t_ms: float
) -> list[dict[str, Any]]:
    """Send frames as :func:`stream_messages` does; the poses."""
    return [m for m in stream_messages(ws, jpegs, first_id, first_t_ms) if m["type"] == "pose"]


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


def key_poses(ws: ClientConnection, after: list[bytes], first_id: int, first_t_ms: float) -> int:
    """Stream ``after`` (timed from ``first_t_ms``); the key-pose count it ended with.

    Under load the server drops frames (the latest wins), and a key pose waits for its
    frames: the last frame is sent again, up to 20 times, until the key pose is added.
    """
    frames = list(after)
    messages = stream_messages(ws, frames, first_id, first_t_ms)
    while (
        not any(m["type"] == "keyframe_added" for m in messages) and len(frames) < len(after) + 20
    ):
        with contextlib.suppress(TimeoutError):  # the last frame's key pose follows its pose
            messages.append(json.loads(ws.recv(timeout=2)))
            assert messages[-1]["type"] != "error", messages[-1]
            continue
        frames.append(after[-1])
        k = len(frames) - 1
        messages += stream_messages(ws, [after[-1]], first_id + k, first_t_ms + k * STEP_MS)
    counts = [m["count"] for m in messages if m["type"] == "keyframe_added"]
    return counts[-1] if counts else -1


def test_a_key_pose_leaves_out_frames_captured_before_the_key(
    tmp_path: Path, start_studio: Any, puppet_jpegs: dict[str, list[bytes]]
) -> None:
    """Key poses at rest: one pressed with frames of the swung-out arms on their way, one
    without (the reference, its message without ``t``: frames sent after it count), and one
    of the swung-out arms (how far apart the two poses are)."""
    server = start_studio(tmp_path / "project", "--no-build-db")
    rest, swung = puppet_jpegs["rest"], puppet_jpegs["swung"]
    with connect(server.ws_url, max_size=None) as ws:
        stream_timed(ws, rest[:4], 1000, START_MS - 40 * STEP_MS)  # the tracker at rest
        before = start_with_frames_on_their_way(ws, {"type": "keyframe"}, "keyframe_pending", swung)
        assert all(a["type"] in ("pose", "dropped") for a in before.values()), before
        # the swung-out frames were answered, the key pose needs the rest frames after them
        assert key_poses(ws, rest[4:12], 10, START_MS + STEP_MS) == 1
        ws.send(json.dumps({"type": "keyframe"}))
        recv_type(ws, "keyframe_pending")
        assert key_poses(ws, rest[12:17], 20, START_MS + 20 * STEP_MS) == 2
        # a key's time that is not a number: one clear line, and the socket goes on
        ws.send(json.dumps({"type": "keyframe", "t": "now"}))
        refused = recv_type(ws, "error")
        assert refused["control"] == "keyframe", refused
        assert refused["message"].startswith("keyframe t: expected"), refused
        ws.send(json.dumps({"type": "keyframe", "t": START_MS + 30 * STEP_MS}))
        recv_type(ws, "keyframe_pending")
        assert key_poses(ws, swung, 30, START_MS + 31 * STEP_MS) == 3
        ws.send(json.dumps({"type": "keyframes_done", "name": "keys"}))
        saved = recv_type(ws, "take_saved")["take"]
    assert saved["n_frames"] == 3, saved
    track = read_track(server.project / "takes" / f"{saved['id']}.json")
    pressed, reference, swung_key = (np.asarray(f.angles, dtype=np.float64) for f in track.frames)

    def degrees_apart(a: np.ndarray, b: np.ndarray) -> float:
        """The largest joint-angle difference, degrees (angles a turn apart are equal)."""
        return float(np.degrees(np.nanmax(np.abs(np.angle(np.exp(1j * (a - b)))))))

    off, apart = degrees_apart(pressed, reference), degrees_apart(swung_key, reference)
    print(f"key pressed with swung-out frames on their way vs at rest: {off:.2f} deg")
    print(f"swung-out vs at rest: {apart:.2f} deg")
    assert apart > 15.0, apart  # the swung-out arms make a different pose
    # no swung-out frame averaged in: one of five would move it about a fifth of the way
    # (at least the last one sent after the key's answer is processed while it gathers)
    assert off < 0.1 * apart, (off, apart)
