"""The studio server's per-frame path: JPEG frames over the live WebSocket, no browser.

A real ``puppetcap studio`` subprocess (uvicorn) is fed JPEGs (quality 85) of the virtual
studio filming the CMU 11_01 kick at 640x480 by a Python client that keeps at most two
frames in flight, as the page does. Printed: frames per second end to end, the
frame-to-pose round trip (median, p95), the server's own per-stage times (median), and,
measured in the same run on the same frames, the bare tracker (``PuppetPipeline.process``
on decoded images in this process) as the baseline. Resident memory of the server is
sampled over the run (``--seconds``, default 60; the issue's check is 300).

Usage: ``python benchmarks/bench_studio_server.py [--seconds N]`` (also run by ``make
bench`` with the default).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import websockets

from puppetcap.capture.camera import default_camera
from puppetcap.paths import resolve_data_dir
from puppetcap.pipeline import PuppetPipeline
from puppetcap.rig import load_rig
from puppetcap.video import read_frames

FRAMES = 120


def kick_jpegs(tmp: Path) -> list[bytes]:
    """JPEGs of the virtual studio's 11_01 kick."""
    video = tmp / "kick.y4m"
    amc = resolve_data_dir() / "cmu" / "asfamc" / "11_01.amc"
    subprocess.run(
        [sys.executable, "-m", "puppetcap", "simulate", str(amc), "-o", str(video)]
        + ["--size", "640x480", "--fps", "30", "--seed", "1", "--frames", str(FRAMES)],
        check=True,
        capture_output=True,
    )
    return [
        cv2.imencode(".jpg", f, [cv2.IMWRITE_JPEG_QUALITY, 85])[1].tobytes()
        for f in read_frames(video)
    ]


def bare_tracker_ms(jpegs: list[bytes], repeats: int = 3) -> float:
    """Median time per frame of ``PuppetPipeline.process`` (continuous settings), ms."""
    rig = load_rig("humanoid-10")
    images = [cv2.imdecode(np.frombuffer(j, np.uint8), cv2.IMREAD_COLOR) for j in jpegs]
    times = []
    for _ in range(repeats):
        tracker = PuppetPipeline(rig, default_camera(640, 480), smooth=True)
        for image in images:
            start = time.perf_counter()
            tracker.process(image)
            times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times))


def rss_mb(pid: int) -> float:
    """Resident memory of a process, MB."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


async def stream(url: str, jpegs: list[bytes], seconds: float, pid: int) -> dict:
    """Send frames (two in flight) for ``seconds``; round trips, server timings, memory."""
    sent: dict[int, float] = {}
    rtts: list[float] = []
    server: dict[str, list[float]] = {}
    memory: list[tuple[float, float]] = []
    answered = dropped = 0
    async with websockets.connect(url, max_size=None) as ws:
        start = time.perf_counter()
        k = 0
        in_flight = 0
        next_sample = start
        while time.perf_counter() - start < seconds or in_flight:
            while in_flight < 2 and time.perf_counter() - start < seconds:
                await ws.send(json.dumps({"type": "frame_id", "id": k}))
                sent[k] = time.perf_counter()
                await ws.send(jpegs[k % len(jpegs)])
                k += 1
                in_flight += 1
            message = json.loads(await ws.recv())
            if message["type"] not in ("pose", "dropped", "error"):
                continue
            in_flight -= 1
            if message["type"] == "dropped":
                dropped += 1
                continue
            answered += 1
            rtts.append(time.perf_counter() - sent.pop(message["client_frame"]))
            for stage, ms in message.get("timings_ms", {}).items():
                server.setdefault(stage, []).append(ms)
            if time.perf_counter() >= next_sample:
                memory.append((time.perf_counter() - start, rss_mb(pid)))
                next_sample += 5.0
        elapsed = time.perf_counter() - start
    return {
        "fps": answered / elapsed,
        "rtts": rtts,
        "server": server,
        "dropped": dropped,
        "memory": memory,
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seconds", type=float, default=60.0)
    args = parser.parse_args(argv if argv is not None else [])
    with tempfile.TemporaryDirectory(prefix="bench-studio-server-") as tmp_name:
        tmp = Path(tmp_name)
        jpegs = kick_jpegs(tmp)
        command = [sys.executable, "-m", "puppetcap", "studio", "--no-browser", "--port", "0"]
        process = subprocess.Popen(
            [*command, "--project", str(tmp / "project"), "--no-build-db"],
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )
        try:
            assert process.stdout is not None
            line = process.stdout.readline()
            port = int(line.rsplit(":", 1)[1].strip().strip("/"))
            status_url = f"http://127.0.0.1:{port}/api/status"
            import urllib.request

            while not json.load(urllib.request.urlopen(status_url))["warm"]:
                time.sleep(0.5)
            url = f"ws://127.0.0.1:{port}/ws/live"
            asyncio.run(stream(url, jpegs, 5.0, process.pid))  # settle
            result = asyncio.run(stream(url, jpegs, args.seconds, process.pid))
        finally:
            process.kill()
            process.wait()
        bare = bare_tracker_ms(jpegs)
    rtts = 1e3 * np.array(result["rtts"])
    server = {k: float(np.median(v)) for k, v in result["server"].items()}
    memory = result["memory"]
    grown = memory[-1][1] - memory[0][1] if len(memory) > 1 else float("nan")
    print(
        f"live socket, 640x480 JPEG (~{np.mean([len(j) for j in jpegs]) / 1e3:.0f} kB), "
        f"two frames in flight, {args.seconds:.0f} s: {result['fps']:.1f} frames/s answered, "
        f"{result['dropped']} dropped"
    )
    print(
        f"frame-to-pose round trip: median {np.median(rtts):.1f} ms, "
        f"p95 {np.percentile(rtts, 95):.1f} ms (targets 40 / 80 ms)"
    )
    print("server per frame (median, ms): " + ", ".join(f"{k} {v:.2f}" for k, v in server.items()))
    print(
        f"bare tracker (PuppetPipeline.process, same frames, this process): {bare:.2f} ms/frame; "
        f"server total / bare tracker = {server['total'] / bare:.2f}"
    )
    print(
        f"server resident memory: {memory[0][1]:.0f} MB -> {memory[-1][1]:.0f} MB "
        f"(+{grown:.1f} MB over {memory[-1][0]:.0f} s; target +50 MB over 300 s)"
    )


if __name__ == "__main__":
    main(sys.argv[1:])
