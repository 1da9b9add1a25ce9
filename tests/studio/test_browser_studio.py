"""The studio end to end in a real browser (issue 13, "What it must show" 1).

Debian's headless Chromium (``/usr/bin/chromium``, installed by ``make install``), driven by
Playwright for Python, opens the page of a real ``puppetcap studio`` server. Its fake camera
plays the virtual studio's Y4M of the puppet performing CMU 11_01, a soccer kick that is
not in the database (``cmu_db``: the shared CMU BVH files). Through the page's
``data-testid`` hooks, as a user would:

- continuous: the page sees the markers and the joints' states; a 4 s take recorded with R
  (3-2-1 countdown) is found with a kick in the top 3; the kick plays on the mannequin
  (the 3D canvas is read back: not blank, and moving); with "follow my timing" on, the
  exported GLB passes the Khronos validator and the BVH reads back with ``puppetcap info``;
  the take survives a page reload;
- key poses: the same with five key poses taken with the space key (a video holding each
  pose still), and the take renamed and deleted from its list.

Screenshots are kept in ``out/test-studio-browser/`` (git-ignored). No timing is asserted:
every wait is generous, for a loaded 2-core machine (the speed figures are in
``benchmarks/bench_studio_live.py``).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest
from playwright.sync_api import Playwright
from playwright.sync_api import TimeoutError as PlaywrightTimeoutError

from khronos import khronos_validate

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts"))
import studio_browser as sb  # noqa: E402  (the shared driver in scripts/)

SHOTS = ROOT / "out" / "test-studio-browser"
JOINTS = (
    "pelvis", "chest", "upper_arm_l", "forearm_l", "upper_arm_r", "forearm_r",
    "thigh_l", "shin_l", "thigh_r", "shin_r",
)  # fmt: skip

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("studio-browser")


@pytest.fixture(scope="module")
def studio_server(cmu_db: Path, workdir: Path) -> Iterator[sb.StudioServer]:
    with sb.StudioServer(cmu_db, workdir / "project", workdir / "server.log") as server:
        yield server


def orange_pixels(png: bytes) -> int:
    """Pixels of the foot-contact colours (#ffb347, #ff8c5a) in a screenshot."""
    image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR).astype(int)
    b, g, r = image[..., 0], image[..., 1], image[..., 2]
    return int(((r > 220) & (g > 110) & (g < 200) & (b < 120)).sum())


def see_markers(studio: sb.StudioPage) -> None:
    """The page shows the markers and the joints seen (at some moment of the looped kick)."""
    studio.wait_live(min_markers=6)
    studio.page.wait_for_function(
        "() => Number(document.querySelector('[data-testid=marker-count]').textContent) >= 6"
        " && document.querySelectorAll('[data-testid^=joint-state-][data-state=observed]')"
        ".length >= 5",
        timeout=sb.STEP_TIMEOUT_S * 1000,
        polling=100,
    )
    states = [studio.testid(f"joint-state-{j}").get_attribute("data-state") for j in JOINTS]
    assert all(s in ("observed", "inferred", "predicted", "unknown") for s in states), states
    assert studio.page.get_by_test_id("camera-video").evaluate("v => v.videoWidth") == 640


def find_and_use_kick(
    studio: sb.StudioPage, server: sb.StudioServer, tmp: Path, label: str
) -> None:
    """Find the selected take: a kick in the top 3; play it, export it, check both files."""
    results = studio.find()
    studio.screenshot(f"{label}-2-find")
    assert len(results) >= 3, results
    top3 = [r["class"] for r in results[:3]]
    assert "kick" in top3, results
    assert all(r["motion_id"] for r in results)

    studio.pick(top3.index("kick"))
    assert studio.testid("view-mode").inner_text() == "RESULT"
    # Sampled at 0.4 s steps (one fixed wait can land a whole loop later, on the same frame).
    frames_seen = {int(studio.testid("timeline").input_value())}
    deadline = time.monotonic() + 30.0
    while len(frames_seen) < 3 and time.monotonic() < deadline:
        time.sleep(0.4)
        frames_seen.add(int(studio.testid("timeline").input_value()))
    _, moved, drawn = sb.view_motion(studio.view_png, 0.05)
    studio.screenshot(f"{label}-3-use")
    # The 3D canvas is not blank: the light mannequin covers part of the dark scene ...
    assert drawn > 0.01, f"the 3D view shows no character ({drawn:.4f} of it drawn)"
    # ... and the motion plays (looped): the timeline moves and so does the picture.
    assert len(frames_seen) >= 3, frames_seen
    assert moved > 0.05, moved
    contacts = studio.testid("contacts").screenshot(timeout=60_000)
    assert orange_pixels(contacts) > 0, "no foot contacts shown"

    studio.set_follow_timing(True)
    glb = studio.export("glb", tmp / f"{label}.glb")
    bvh = studio.export("bvh", tmp / f"{label}.bvh")
    report = khronos_validate(glb)
    assert report["issues"]["numErrors"] == 0, report["issues"]
    info = subprocess.run(
        [sys.executable, "-m", "puppetcap", "info", str(bvh), "--json"],
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert info.returncode == 0, info.stderr
    assert json.loads(info.stdout)["frames"] >= 5
    assert not studio.errors, studio.errors


def test_continuous_take_finds_and_plays_a_kick(
    playwright: Playwright,
    studio_server: sb.StudioServer,
    kick_video: Path,
    tmp_path: Path,
) -> None:
    browser = sb.launch_chromium(playwright, kick_video)
    try:
        studio = sb.StudioPage(browser, studio_server.url, SHOTS)
        see_markers(studio)
        studio.screenshot("continuous-1-live")

        take = studio.record_take(4.0)
        assert take["mode"] == "continuous"
        saved = studio_server.api(f"/api/takes/{take['id']}")["take"]
        assert 1.0 <= saved["duration_s"] <= 8.0, saved
        assert saved["n_frames"] >= 2, saved

        find_and_use_kick(studio, studio_server, tmp_path, "continuous")

        ids = studio.page.eval_on_selector_all(
            "[data-testid=take-item]", "items => items.map((i) => i.dataset.takeId)"
        )
        studio.page.reload()
        studio.page.wait_for_function("() => window.__studio && window.__studio.status !== null")
        studio.page.wait_for_function(
            f"() => document.querySelectorAll('[data-testid=take-item]').length === {len(ids)}",
            timeout=60_000,
        )
        studio.close()
    finally:
        browser.close()


def test_five_key_poses_with_space_find_and_play_a_kick(
    playwright: Playwright,
    studio_server: sb.StudioServer,
    data_dir: Path,
    workdir: Path,
    tmp_path: Path,
) -> None:
    video = sb.keypose_video(data_dir, workdir, 5)
    browser = sb.launch_chromium(playwright, video)
    try:
        studio = sb.StudioPage(browser, studio_server.url, SHOTS)
        see_markers(studio)
        take = studio.take_key_poses(5)
        studio.screenshot("keyposes-1-take")
        assert take["mode"] == "keyframe"
        saved = studio_server.api(f"/api/takes/{take['id']}")
        assert saved["take"]["n_frames"] == 5
        assert len(saved["frames"]) == 5

        find_and_use_kick(studio, studio_server, tmp_path, "keyposes")

        # The take's list: rename it (double-click, type, Enter), then delete it (two clicks).
        item = studio.page.locator(f"[data-testid=take-item][data-take-id='{take['id']}']")
        item.locator(".take-name").dblclick()
        field = studio.testid("take-rename-input")
        field.fill("five kick poses")
        field.press("Enter")
        studio.page.wait_for_function(
            "() => [...document.querySelectorAll('[data-testid=take-item] .take-name')]"
            ".some((n) => n.textContent === 'five kick poses')",
            timeout=60_000,
        )
        assert studio_server.api(f"/api/takes/{take['id']}")["take"]["name"] == "five kick poses"
        before = studio.take_count()
        delete = item.get_by_test_id("take-delete")
        gone = f"() => document.querySelector(\"[data-take-id='{take['id']}']\") === null"
        # The first click arms it ("delete?"), a second one within 5 s deletes. On a loaded
        # machine the page's main thread can stall past the window, so arm again if needed.
        armed = f"() => document.querySelector(\"[data-take-id='{take['id']}'] .armed\") !== null"
        for _attempt in range(3):
            if not studio.page.evaluate(armed):
                delete.click()
                studio.page.wait_for_function(armed, timeout=30_000)
            delete.click()
            try:
                studio.page.wait_for_function(gone, timeout=30_000)
                break
            except PlaywrightTimeoutError:
                continue
        studio.page.wait_for_function(gone, timeout=30_000)
        assert studio.take_count() == before - 1
        assert take["id"] not in [t["id"] for t in studio_server.api("/api/takes")["takes"]]
        assert not studio.errors, studio.errors
        studio.close()
    finally:
        browser.close()
