"""The studio live in a browser: fps, frame-to-pose round trip, Find, server memory.

Headless Debian Chromium (Playwright for Python) runs the studio page; its fake camera plays
the virtual studio's Y4M of the puppet performing CMU 11_01 (a soccer kick) at 640x480,
30 fps, in a loop. The page grabs each camera frame, encodes it as JPEG and sends it over
the live WebSocket to a real ``puppetcap studio`` server (at most two frames in flight),
which answers each with the markers, joints and the mannequin's bone rotations. The
database is the shared data's CMU BVH and Bandai Namco dataset-1 clips (what ``make demo``
builds), built once into ``out/bench-studio/db``.

Figures (the issue's targets in brackets):

- end-to-end fps: pose answers per second the page received over the run [>= 25];
- round trip, frame sent by the page -> its pose received, median and p95 [<= 40, <= 80 ms];
- Find: a 4 s continuous take recorded in the page (R, countdown, R), then the time from the
  click on Find to the results listed in the page, median of three takes [<= 1.5 s];
- memory: the server's resident memory after warm-up and at the end of the live run, and
  its growth [<= 50 MB over 5 minutes];
- baseline measured in the same run: the bare tracker (``MarkerTracker.process``) on the
  same video's frames (JPEG quality 80, as the page sends, decoded first) in this process,
  ms per frame; beside it the server's own per-frame times from the answers.

Duration of the live run: ``--duration S`` or ``$PUPPETCAP_BENCH_STUDIO_S`` (default 300 s,
what ``make bench`` runs). Usage: ``python benchmarks/bench_studio_live.py [--duration S]``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import urllib.request
from pathlib import Path

import cv2
import numpy as np
from playwright.sync_api import sync_playwright

from puppetcap.capture.camera import default_camera
from puppetcap.capture.tracking import MarkerTracker
from puppetcap.paths import resolve_data_dir
from puppetcap.rig import load_rig

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))
import studio_browser as sb  # noqa: E402  (the shared browser driver)

WORK = ROOT / "out" / "bench-studio"
DEFAULT_S = 300.0
FIND_TAKES = 3
TAKE_S = 4.0


def wait_warm(url: str, timeout_s: float = sb.FIRST_POSE_TIMEOUT_S) -> None:
    """Until the server reports its kernels compiled (``warm`` in /api/status)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with urllib.request.urlopen(url.rstrip("/") + "/api/status", timeout=30) as answer:
            if json.loads(answer.read()).get("warm", True):
                return
        time.sleep(0.5)
    raise TimeoutError("the studio server did not warm up")


def bare_tracker_ms(video: Path, repeats: int = 2) -> float:
    """Median ``MarkerTracker.process`` time per frame on the video's frames, ms."""
    rig = load_rig("humanoid-10")
    images = []
    for frame in sb.read_y4m(video):
        jpeg = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, 80])[1]
        images.append(cv2.imdecode(jpeg, cv2.IMREAD_COLOR))
    times = []
    for _ in range(repeats):
        tracker = MarkerTracker(rig, default_camera(*sb.SIZE), smooth=True)
        for image in images:
            start = time.perf_counter()
            tracker.process(image)
            times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times))


def run(duration_s: float) -> dict[str, float]:
    data = resolve_data_dir()
    WORK.mkdir(parents=True, exist_ok=True)
    db = sb.build_database(data, WORK / "db")
    video = sb.kick_video(data, WORK)
    project = WORK / f"project-{os.getpid()}"
    figures: dict[str, float] = {}
    with (
        sb.StudioServer(db, project, WORK / "server.log") as server,
        sync_playwright() as pw,
    ):
        wait_warm(server.url)
        browser = sb.launch_chromium(pw, video)
        studio = sb.StudioPage(browser, server.url)
        studio.wait_live()
        time.sleep(5.0)
        rss_start = server.rss_mb()
        started = time.monotonic()

        find_ms, search_ms = [], []
        for _ in range(FIND_TAKES):
            studio.record_take(TAKE_S)
            studio.find()
            last = studio.probe("s.lastFind")
            find_ms.append(float(last["clickToShownMs"]))
            search_ms.append(float(last["serverMs"]))
        studio.page.keyboard.press("Escape")
        rss_after_find = server.rss_mb()

        n_rtt = int(studio.probe("s.latencies.length"))
        n_timing = int(studio.probe("s.serverTimings.length"))
        answered0, t0 = int(studio.probe("s.answered()")), time.monotonic()
        rss_peak = rss_start
        while time.monotonic() - started < duration_s:
            time.sleep(min(10.0, max(0.1, duration_s - (time.monotonic() - started))))
            rss_peak = max(rss_peak, server.rss_mb())
        answered1, t1 = int(studio.probe("s.answered()")), time.monotonic()
        rss_end = server.rss_mb()
        rtts = np.asarray(studio.probe(f"s.latencies.slice({n_rtt})"), float)
        timings = studio.probe(f"s.serverTimings.slice({n_timing})")
        encode = np.asarray(studio.probe("s.encodeMs"), float)
        studio.close()
        browser.close()

    figures["fps"] = (answered1 - answered0) / (t1 - t0)
    figures["rtt_median_ms"] = float(np.median(rtts))
    figures["rtt_p95_ms"] = float(np.percentile(rtts, 95))
    figures["find_ms"] = float(np.median(find_ms))
    figures["search_ms"] = float(np.median(search_ms))
    figures["rss_start_mb"] = rss_start
    figures["rss_end_mb"] = rss_end
    figures["rss_peak_mb"] = rss_peak
    figures["rss_after_find_mb"] = rss_after_find
    figures["live_frames"] = float(answered1 - answered0)
    figures["load_avg"] = os.getloadavg()[0]
    figures["run_s"] = time.monotonic() - started
    for stage in ("decode", "track", "pose", "retarget", "total"):
        values = [t[stage] for t in timings if stage in t]
        figures[f"server_{stage}_ms"] = float(np.median(values)) if values else float("nan")
    figures["encode_ms"] = float(np.median(encode)) if encode.size else float("nan")
    figures["bare_tracker_ms"] = bare_tracker_ms(video)
    return figures


def report(f: dict[str, float]) -> None:
    growth = f["rss_end_mb"] - f["rss_start_mb"]
    rows = [
        ("end-to-end fps (640x480)", f"{f['fps']:.1f}", ">= 25", f["fps"] >= 25),
        ("round trip median", f"{f['rtt_median_ms']:.1f} ms", "<= 40 ms", f["rtt_median_ms"] <= 40),
        ("round trip p95", f"{f['rtt_p95_ms']:.1f} ms", "<= 80 ms", f["rtt_p95_ms"] <= 80),
        ("find -> results shown (4 s take)", f"{f['find_ms']:.0f} ms", "<= 1500 ms",
         f["find_ms"] <= 1500),
        ("server RSS growth", f"{growth:+.1f} MB ({f['rss_start_mb']:.0f} -> "
         f"{f['rss_end_mb']:.0f}, peak {f['rss_peak_mb']:.0f})", "<= 50 MB", growth <= 50),
    ]  # fmt: skip
    print(
        f"live run {f['run_s']:.0f} s; headless Chromium, fake camera 640x480 at 30 fps; "
        f"{os.cpu_count()} cores, load average {f['load_avg']:.1f} at the end"
    )
    print(f"{'figure':<34} {'measured':<34} {'target':<10} ok")
    for name, value, target, ok in rows:
        print(f"{name:<34} {value:<34} {target:<10} {'yes' if ok else 'NO'}")
    print(
        f"server per frame (median): decode {f['server_decode_ms']:.1f}, track "
        f"{f['server_track_ms']:.1f}, pose {f['server_pose_ms']:.1f}, retarget "
        f"{f['server_retarget_ms']:.1f}, total {f['server_total_ms']:.1f} ms; search "
        f"{f['search_ms']:.0f} ms; page JPEG encode {f['encode_ms']:.1f} ms"
    )
    print(
        f"memory: {f['rss_after_find_mb'] - f['rss_start_mb']:+.1f} MB over the three takes and "
        f"Finds (search, thumbnails), {f['rss_end_mb'] - f['rss_after_find_mb']:+.1f} MB over "
        f"the {f['live_frames']:.0f} live frames after them"
    )
    print(
        f"baseline, same run: bare tracker {f['bare_tracker_ms']:.2f} ms/frame; round trip / "
        f"bare tracker = {f['rtt_median_ms'] / f['bare_tracker_ms']:.1f}x"
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    default = float(os.environ.get("PUPPETCAP_BENCH_STUDIO_S", DEFAULT_S))
    parser.add_argument("--duration", type=float, default=default, help="live run, seconds")
    args = parser.parse_args(argv if argv is not None else [])
    report(run(args.duration))


if __name__ == "__main__":
    main(sys.argv[1:])
