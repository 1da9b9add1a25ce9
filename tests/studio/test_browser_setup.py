"""The studio's set-up in a real browser (issue 19): first-run dialog, marker sheet, camera
calibration, your own character, bad models.

Debian's headless Chromium (Playwright) opens a real ``puppetcap studio`` on a new project,
so the set-up dialog opens by itself at its first step. Its fake camera plays:

- the virtual studio's ChArUco board (``sim.charuco``) held in 14 poses and moved between
  them, filmed by a camera of known intrinsics (:func:`studio_browser.charuco_camera`): the
  page downloads the marker sheet (true-scale PDF), captures views of the board with the
  coverage and each view's error shown, drops one, solves, and the solved focal length and
  principal point are within 2 % and 2 px of the truth; the live pose is then metric;
- the CMU 11_01 kick: a shared character (Xbot) is uploaded, mapped automatically, one
  bone corrected by picking it, used; a 4 s take finds a kick that plays on it; a broken
  model of each kind gets its message in the page and the server keeps serving.

Screenshots of every step are kept in ``out/test-studio-browser/`` (git-ignored).
"""

from __future__ import annotations

import json
import random
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from playwright.sync_api import Playwright

from puppetcap.rig.model import load_rig
from puppetcap.studio.calibration import GOOD_COVERAGE

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts"))
import studio_browser as sb  # noqa: E402  (the shared driver in scripts/)
from broken_models import broken_models  # noqa: E402

SHOTS = ROOT / "out" / "test-studio-browser"

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("studio-setup")


@pytest.fixture
def server(cmu_db: Path, tmp_path: Path) -> Iterator[sb.StudioServer]:
    """A studio on a new project of its own (each test starts with a first run)."""
    with sb.StudioServer(cmu_db, tmp_path / "project", tmp_path / "server.log") as running:
        yield running


def view_png(studio: sb.StudioPage) -> bytes:
    """The 3D view's pixels (a page screenshot clipped to it: no wait for a still layout)."""
    box = studio.testid("view3d").bounding_box()
    assert box is not None
    png: bytes = studio.page.screenshot(clip=box)
    return png


def step_state(studio: sb.StudioPage, step: str) -> str:
    return str(studio.testid(f"setup-step-{step}").get_attribute("data-state"))


def test_first_run_marker_sheet_and_camera_calibration(
    server: sb.StudioServer, playwright: Playwright, workdir: Path
) -> None:
    video = sb.charuco_video(workdir)
    browser = sb.launch_chromium(playwright, video)
    try:
        studio = sb.StudioPage(browser, server.url, SHOTS, keep_setup=True)
        # a new project: the set-up opens by itself, every step to do, at the marker sheet
        assert studio.testid("setup").is_visible()
        assert [step_state(studio, s) for s in ("markers", "camera", "puppet", "character")] == [
            "todo"
        ] * 4
        assert studio.page.locator(".setup-page[data-page=markers]").is_visible()
        assert studio.testid("puppet-guide").get_attribute("href") == "/api/docs/puppet.md"

        # 1. marker sheet: 40 mm, preview, the puppet's markers in 3D, the true-scale PDF
        studio.testid("marker-size").fill("40")
        studio.page.wait_for_function(
            "() => document.querySelector('[data-testid=download-markers]').href"
            ".includes('size_mm=40')",
            timeout=30_000,
        )
        studio.page.wait_for_function(
            "() => { const i = document.querySelector('[data-testid=marker-preview]');"
            " return i.complete && i.naturalWidth > 100; }",
            timeout=60_000,
        )
        time.sleep(1.0)
        studio.screenshot("setup-1-markers")
        with studio.page.expect_download(timeout=120_000) as download:
            studio.testid("download-markers").click()
        pdf = workdir / "markers.pdf"
        download.value.save_as(str(pdf))
        data = pdf.read_bytes()
        assert data.startswith(b"%PDF")
        assert b"/MediaBox [ 0 0 595.27559" in data  # A4 (210 mm) at 72 pt per inch: 1:1
        studio.page.wait_for_function(
            "() => document.querySelector('[data-testid=setup-step-markers]')"
            ".dataset.state === 'done'",
            timeout=30_000,
        )
        rig = server.api("/api/rigs")
        assert rig["marker_size_mm"] == 40.0  # the project's rig now has 40 mm markers

        # 2. camera calibration: capture views of the moving board, drop one, solve
        studio.testid("setup-step-camera").click()
        studio.testid("calibrate-camera").click()
        studio.page.wait_for_function(
            "() => document.querySelector('#setup-video').videoWidth === 640", timeout=60_000
        )
        # as the page asks: capture views until the picture is covered (at least 12 views);
        # the board moves to its next pose every second, and a little jitter keeps a slow
        # machine's captures from locking onto every other pose
        jitter = random.Random(19)
        n_views = 0
        while n_views < 12 or (
            studio.probe("s.setup.calibration().coverage.fraction") < GOOD_COVERAGE + 0.15
            and n_views < 28
        ):
            started = time.monotonic()
            studio.testid("capture-view").click()
            n_views += 1
            studio.page.wait_for_function(
                f"() => document.querySelectorAll('[data-testid=view-item]').length >= {n_views}",
                timeout=120_000,
            )
            time.sleep(max(0.0, 1.0 + jitter.uniform(0.0, 0.4) - (time.monotonic() - started)))
        state = studio.probe("s.setup.calibration()")
        assert len(state["views"]) == n_views
        assert all(v["n_corners"] >= 8 for v in state["views"])
        assert all(v["error_px"] is not None and v["error_px"] < 1.0 for v in state["views"])
        # the board's poses reach the image's edges and corners: a "good" lens model
        assert state["coverage"]["fraction"] >= GOOD_COVERAGE + 0.1
        studio.screenshot("setup-2-camera-views")
        first = state["views"][0]["id"]
        studio.page.locator(f"[data-testid=drop-view][data-view-id='{first}']").click()
        studio.page.wait_for_function(
            f"() => document.querySelectorAll('[data-testid=view-item]').length === {n_views - 1}",
            timeout=60_000,
        )
        studio.testid("solve-camera").click()
        studio.page.wait_for_function(
            "() => window.__studio.setup.solve !== null", timeout=sb.STEP_TIMEOUT_S * 1000
        )
        solve = studio.probe("s.setup.solve")
        assert solve["verdict"] == "good", solve
        fx, fy = solve["camera"]["focal_length"]
        cx, cy = solve["camera"]["principal_point"]
        for f in (fx, fy):
            assert abs(f - sb.CHARUCO_FOCAL_PX) / sb.CHARUCO_FOCAL_PX < 0.02, solve
        assert abs(cx - sb.CHARUCO_CENTRE_PX[0]) < 2.0, solve
        assert abs(cy - sb.CHARUCO_CENTRE_PX[1]) < 2.0, solve
        assert studio.testid("camera-result").get_attribute("data-verdict") == solve["verdict"]
        # the page marks the step done once it has fetched the set-up state again (after
        # the solve's answer, which the probe holds already)
        studio.page.wait_for_function(
            "() => document.querySelector('[data-testid=setup-step-camera]')"
            ".dataset.state === 'done'",
            timeout=60_000,
        )
        studio.screenshot("setup-2-camera-solved")
        # used from then on: the status has it, the live pose is metric
        status = server.api("/api/status")
        assert status["camera"]["focal_length"] == solve["camera"]["focal_length"]
        assert Path(status["calibration"]).name == "camera.yaml"
        studio.wait("s.lastPose() !== null && s.lastPose().metric === true", 120)
        studio.close()
    finally:
        browser.close()


def test_own_character_maps_plays_a_kick_and_bad_models_get_their_message(
    server: sb.StudioServer, playwright: Playwright, workdir: Path, data_dir: Path
) -> None:
    video = sb.kick_video(data_dir, workdir)
    browser = sb.launch_chromium(playwright, video)
    try:
        studio = sb.StudioPage(browser, server.url, SHOTS, keep_setup=True)
        if not studio.testid("setup").is_visible():
            studio.testid("setup-open").click()
        studio.testid("setup-step-character").click()

        # the broken models first: each one's message, and the server goes on
        for name, (path, words) in broken_models(workdir / "broken", data_dir).items():
            before = studio.probe("s.setup.uploads")
            studio.testid("upload-model").set_input_files(str(path))
            studio.wait(f"s.setup.uploads > {before}", 120)
            message = studio.testid("model-message")
            assert message.get_attribute("data-kind") == "error", name
            text = message.inner_text()
            assert name in text and words in text, (name, text)
            if name == "two-roots.glb":
                studio.screenshot("setup-4-character-bad-model")
        assert server.alive()
        assert server.api("/api/characters")["characters"] == ["mannequin"]

        # a shared character: uploaded, mapped automatically, one bone corrected, used
        before = studio.probe("s.setup.uploads")
        studio.testid("upload-model").set_input_files(str(data_dir / "models" / "Xbot.glb"))
        studio.wait(f"s.setup.uploads > {before}", 120)
        assert studio.testid("model-message").get_attribute("data-kind") == "ok"
        studio.page.wait_for_function(
            "() => document.querySelectorAll('[data-testid=bone-map-row]').length >= 20"
            " && window.__studio.setup.character()?.name === 'Xbot'",
            timeout=30_000,
        )
        time.sleep(0.5)  # the list is drawn again once the character list comes back
        statuses = studio.page.evaluate(
            "() => Object.fromEntries([...document.querySelectorAll('[data-testid=bone-map-row]')]"
            ".map((r) => [r.dataset.joint, r.dataset.status]))"
        )
        assert statuses["left_upper_arm"] == "ok" and statuses["hips"] == "ok", statuses
        assert "missing" not in statuses.values(), statuses
        # correct the head: pick mixamorig:HeadTop_End from the list
        head = studio.page.locator("[data-testid=bone-map-row][data-joint=head] select")
        head.select_option("mixamorig:HeadTop_End")
        studio.page.wait_for_function(
            "() => document.querySelector('[data-testid=bone-map-row][data-joint=head]')"
            ".dataset.status === 'user'",
            timeout=30_000,
        )
        saved = json.loads((server_project(server) / "characters/Xbot/bone_map.json").read_text())
        assert saved == {"head": "mixamorig:HeadTop_End"}
        head.select_option("")  # back to the automatic choice
        studio.page.wait_for_function(
            "() => document.querySelector('[data-testid=bone-map-row][data-joint=head]')"
            ".dataset.status === 'ok'",
            timeout=30_000,
        )
        studio.screenshot("setup-4-character")
        loads = studio.probe("s.modelLoads()")
        studio.testid("use-character").click()
        studio.wait(f"s.modelLoads() > {loads} && s.character() === 'Xbot'", 120)
        assert server.api("/api/status")["model"]["name"] == "Xbot"
        studio.testid("setup-close").click()

        # it follows the puppet and plays a found kick
        studio.wait_live(min_markers=6)
        pose = studio.probe("s.lastPose()")
        assert any(name.startswith("mixamorig:") for name in pose["bones"])
        studio.record_take(4.0)
        results = studio.find()
        classes = [r["class"] for r in results]
        assert "kick" in classes, results
        studio.pick(classes.index("kick"))
        animation = server.api(f"/api/results/{studio.probe('s.picked()')}/animation")
        assert all(name.startswith("mixamorig:") for name in animation["bones"])
        _, moved, drawn = sb.view_motion(lambda: view_png(studio), 0.3)
        assert drawn > 0.01, drawn  # the character is drawn
        assert moved > 0.3, moved  # and it moves
        studio.screenshot("setup-4-character-kick")
        studio.close()
    finally:
        browser.close()


def server_project(server: sb.StudioServer) -> Path:
    return Path(server.api("/api/status")["project"])


def test_puppet_calibration_in_the_page(
    server: sb.StudioServer, playwright: Playwright, workdir: Path
) -> None:
    """Start at the rest pose (after the video's empty gap); the page counts the rest and
    moved frames and each joint's turns, and enables Finish once there are enough; Finish
    once every limb has moved: the solve's progress shows, the fitted skeleton is drawn over
    the video, the project's rig is saved, and its bone lengths are within 5 % of the filmed
    (perturbed) puppet's."""
    video = sb.puppet_calibration_video(workdir)
    browser = sb.launch_chromium(playwright, video)
    try:
        studio = sb.StudioPage(browser, server.url, SHOTS, keep_setup=True)
        studio.testid("setup-step-puppet").click()
        studio.page.wait_for_function(
            "() => document.querySelector('#puppet-video').videoWidth === 640", timeout=60_000
        )
        studio.wait_live(min_markers=8)
        deadline = time.monotonic() + sb.STEP_TIMEOUT_S
        while studio.probe("s.markerCount") != 0:  # the gap: the loop's start
            assert time.monotonic() < deadline, "the video's empty gap never came"
            time.sleep(0.05)
        # Start in the gap: the recording begins with the first frame showing the puppet,
        # so the whole rest pose counts (a busy machine delivers only a few frames of it)
        studio.testid("calibrate-puppet").click()
        # the page counts the rest frames, then the moved ones and each joint's turns; Finish
        # is enabled once there are enough (frames, not seconds: a busy machine delivers
        # fewer a second, and the looping video then comes round again)
        studio.wait("s.setup.puppetProgress !== null && s.setup.puppetProgress.rest_frames > 0")
        at_rest = studio.probe("s.setup.puppetProgress")
        assert not at_rest["rest_ended"] and studio.testid("finish-puppet").is_disabled()
        limbs = [n for n in sb.perturbed_puppet().names if n not in ("pelvis", "chest")]
        deadline = time.monotonic() + 3 * sb.STEP_TIMEOUT_S
        while True:  # until enough frames and every limb has turned in enough of them
            progress = studio.probe("s.setup.puppetProgress")
            if progress["ready"] and all(
                progress["turned"][n] >= progress["min_turned_frames"] for n in limbs
            ):
                break
            assert time.monotonic() < deadline, (progress, studio.probe("s.fps()"))
            time.sleep(0.2)
        print("page fps", round(studio.probe("s.fps()"), 1), "progress", progress)
        assert studio.testid("finish-puppet").is_enabled()
        # the video's rest pose recorded (frames in flight when Start was pressed are left
        # out: the page sends puppet_start with its time, tests/studio/
        # test_server_recording_start.py; the recording starts again only for an early move)
        assert progress["rest_s"] >= 2 * progress["min_rest_s"]
        assert studio.testid("puppet-joint").count() == len(progress["turned"])
        studio.testid("finish-puppet").click()
        # the solve (pivots, then the corner fit): its progress shows in the page
        studio.wait("s.setup.puppet !== null", 3 * sb.STEP_TIMEOUT_S)
        answer = studio.probe("s.setup.puppet")
        assert answer["ok"], answer
        assert studio.probe("s.setup.puppetSolving") == 1.0  # the last progress message came
        print(
            f"rest frames {answer['rest_frames']} (at least {progress['min_rest_frames']}), "
            f"moved frames {answer['moved_frames']} (at least {progress['min_moved_frames']})"
        )
        assert answer["rest_frames"] >= progress["min_rest_frames"]
        assert answer["moved_frames"] >= progress["min_moved_frames"]
        assert studio.testid("puppet-result").get_attribute("data-ok") == "true"
        # the page marks the step done once it has fetched the set-up state again
        studio.page.wait_for_function(
            "() => document.querySelector('[data-testid=setup-step-puppet]')"
            ".dataset.state === 'done'",
            timeout=60_000,
        )
        rows = studio.testid("puppet-segment")
        assert rows.count() == 10
        time.sleep(0.5)
        studio.screenshot("setup-3-puppet")
        status = server.api("/api/status")
        assert Path(status["rig_file"]).name == "rig.yaml"
        # issue 19: every calibrated bone within 5 % of the filmed puppet's
        saved, truth = load_rig(status["rig_file"]), sb.perturbed_puppet()
        errors = {}
        for name in sb.PUPPET_LENGTH_SCALE:
            true = truth.segments[truth.index(name)].length
            errors[name] = abs(saved.segments[saved.index(name)].length - true) / true
        print("bone length errors", {k: round(100 * v, 2) for k, v in errors.items()}, "%")
        assert max(errors.values()) < 0.05, errors
        studio.close()
    finally:
        browser.close()
