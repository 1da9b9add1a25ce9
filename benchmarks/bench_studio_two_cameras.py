"""The studio's live path with two cameras against one, over the real WebSocket, no browser.

The virtual studio films the CMU 11_01 kick at 640x480 with two cameras (the second 35
degrees round the puppet and 15 up) and writes their true calibration, which a real
``puppetcap studio`` subprocess uses as its project's ``camera.yaml``. A Python client sends
JPEGs (quality 85) as the page does: at most two sends in flight, each one frame (one
camera) or a pair tagged with camera and capture time (two cameras), for ``--seconds``
each, in alternating rounds after a warm-up. Printed per rig (``humanoid-10``,
``humanoid-10x2``): answers per second, the round trip (median, p95) and the server's own
time per answer (median, ``timings_ms.total``), with one camera (the baseline, same run,
same frames) and with two, and their ratio.

Usage: ``python benchmarks/bench_studio_two_cameras.py [--seconds N]`` (default 20; also
run by ``make bench``).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
from websockets.sync.client import ClientConnection, connect

from puppetcap.paths import resolve_data_dir
from puppetcap.video import read_frames

FRAMES = 60
#: Rounds of one camera then two (``--seconds`` split between them), and the warm-up per mode.
ROUNDS = 4
WARM_UP_S = 2.0
RIGS = ("humanoid-10", "humanoid-10x2")


def render(rig: str, out: Path) -> tuple[list[list[bytes]], Path]:
    """Both cameras' JPEGs of the kick and the calibration file."""
    data = resolve_data_dir()
    videos = [out / f"{rig}-0.y4m", out / f"{rig}-1.y4m"]
    calibration = out / f"{rig}-stereo.yaml"
    subprocess.run(
        [sys.executable, "-m", "puppetcap", "simulate", str(data / "cmu/asfamc/11_01.amc"),
         "--rig", rig, "-o", str(videos[0]), "--size", "640x480", "--fps", "30", "--seed", "1",
         "--frames", str(FRAMES), "--second-camera", "35,15", "--second-output", str(videos[1]),
         "--stereo-calib", str(calibration)],
        check=True, capture_output=True,
    )  # fmt: skip
    jpegs = [
        [
            cv2.imencode(".jpg", f, [cv2.IMWRITE_JPEG_QUALITY, 85])[1].tobytes()
            for f in read_frames(v)
        ]
        for v in videos
    ]
    return jpegs, calibration


def start_studio(project: Path, rig: str) -> tuple[subprocess.Popen[str], str]:
    """``puppetcap studio`` on a free port; its process and live socket URL once warm."""
    process = subprocess.Popen(
        [sys.executable, "-m", "puppetcap", "studio", "--no-browser", "--port", "0",
         "--project", str(project), "--rig", rig, "--no-build-db"],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
    )  # fmt: skip
    assert process.stdout is not None
    line = process.stdout.readline()
    url = line.split(": ", 1)[1].strip()
    import urllib.request

    while not json.loads(urllib.request.urlopen(url + "api/status").read())["warm"]:
        time.sleep(0.5)
    return process, url.replace("http://", "ws://") + "ws/live"


def run(ws: ClientConnection, jpegs: list[list[bytes]], cameras: int, seconds: float) -> dict:
    """Stream for ``seconds``: answers, seconds, round trips (ms), server totals (ms)."""
    ws.send(json.dumps({"type": "cameras", "count": cameras}))
    while json.loads(ws.recv(timeout=60))["type"] != "cameras":
        pass
    sent_at: dict[int, float] = {}
    rtts: list[float] = []
    totals: list[float] = []
    next_id = k = 0
    start = time.perf_counter()
    answers = 0
    while time.perf_counter() - start < seconds or sent_at:
        while len(sent_at) < 2 and time.perf_counter() - start < seconds:
            t = 1000.0 * time.time()
            first = next_id
            for camera in range(cameras):
                meta = {"type": "frame_id", "id": next_id, "camera": camera, "t": t}
                ws.send(json.dumps(meta))
                ws.send(jpegs[camera][k % FRAMES])
                next_id += 1
            sent_at[first] = time.perf_counter()
            k += 1
        message = json.loads(ws.recv(timeout=120))
        ident = message.get("client_frame")
        if message["type"] == "pose":
            answers += 1
            rtts.append(1e3 * (time.perf_counter() - sent_at.pop(ident)))
            totals.append(message["timings_ms"]["total"])
        elif message["type"] in ("dropped", "error") and ident in sent_at:
            sent_at.pop(ident)
    return {
        "answers": answers,
        "seconds": time.perf_counter() - start,
        "rtts": rtts,
        "totals": totals,
    }


def merge(rounds: list[dict]) -> dict:
    """Pool the rounds of one mode: answers/s, round trip median and p95, server median."""
    rtts = [r for row in rounds for r in row["rtts"]]
    totals = [t for row in rounds for t in row["totals"]]
    return {
        "fps": sum(r["answers"] for r in rounds) / sum(r["seconds"] for r in rounds),
        "rtt_median": float(np.median(rtts)),
        "rtt_p95": float(np.percentile(rtts, 95)),
        "server_median": float(np.median(totals)),
    }


def main(argv: list[str] | None = None) -> None:
    """Print the figures (see the module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    args = parser.parse_args(argv if argv is not None else [])
    print(f"{'rig':15} {'cameras':>7} {'answers/s':>9} {'rtt median':>10} {'rtt p95':>8} "
          f"{'server ms':>9} {'/ 1 camera':>10}")  # fmt: skip
    with tempfile.TemporaryDirectory() as scratch:
        tmp = Path(scratch)
        for rig in RIGS:
            jpegs, calibration = render(rig, tmp)
            project = tmp / f"project-{rig}"
            project.mkdir()
            (project / "camera.yaml").write_bytes(calibration.read_bytes())
            process, ws_url = start_studio(project, rig)
            rows: dict[int, list[dict]] = {1: [], 2: []}
            try:
                with connect(ws_url, max_size=None) as ws:
                    for cameras in (1, 2):  # warm-up: each mode's first frames, not counted
                        run(ws, jpegs, cameras, WARM_UP_S)
                    # one and two cameras alternate, so a change of the machine's load
                    # falls on both
                    for _ in range(ROUNDS):
                        for cameras in (1, 2):
                            rows[cameras].append(run(ws, jpegs, cameras, args.seconds / ROUNDS))
            finally:
                process.kill()
                process.wait()
            one, two = merge(rows[1]), merge(rows[2])
            for cameras, row in ((1, one), (2, two)):
                ratio = row["server_median"] / one["server_median"]
                print(
                    f"{rig:15} {cameras:>7} {row['fps']:>9.1f} {row['rtt_median']:>10.1f} "
                    f"{row['rtt_p95']:>8.1f} {row['server_median']:>9.2f} {ratio:>10.2f}"
                )
    print("ms: round trip and the server's time per answer (one frame, or a pair)")


if __name__ == "__main__":
    main(sys.argv[1:])
