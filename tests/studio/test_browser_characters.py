"""Every shared character through the set-up page in a real browser (issue 19).

Debian's headless Chromium (Playwright) opens ``puppetcap studio``; its fake camera plays the
virtual studio's CMU 11_01 kick. ``test_browser_setup.py`` takes Xbot through the page (one
bone corrected by hand); here the other shared characters, RobotExpressive and Michelle, are
each uploaded through the page's file input, mapped automatically (no required joint left
unmapped, the list on the page naming each joint's bone), used, driven live by the puppet,
and a take of the kick finds a kick that plays on the character: its own bones, drawn and
moving in the 3D view. Screenshots are kept in ``out/test-studio-browser/``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import pytest
from playwright.sync_api import Playwright

from puppetcap.formats.gltf import load_gltf_skeleton
from puppetcap.retarget.live import RIG_CANONICAL

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts"))
import studio_browser as sb  # noqa: E402  (the shared driver in scripts/)

SHOTS = ROOT / "out" / "test-studio-browser"
#: The shared characters not covered by test_browser_setup.py (which takes Xbot).
CHARACTERS = ("RobotExpressive", "Michelle")

pytestmark = pytest.mark.slow


def test_each_shared_character_uploads_maps_and_plays_a_kick(
    cmu_db: Path, kick_video: Path, playwright: Playwright, tmp_path: Path, data_dir: Path
) -> None:
    with sb.StudioServer(cmu_db, tmp_path / "project", tmp_path / "server.log") as server:
        browser = sb.launch_chromium(playwright, kick_video)
        try:
            studio = sb.StudioPage(browser, server.url, SHOTS, keep_setup=True)
            for name in CHARACTERS:
                path = data_dir / "models" / f"{name}.glb"
                bones = set(load_gltf_skeleton(path)[1].skeleton.names)
                if not studio.testid("setup").is_visible():
                    studio.testid("setup-open").click()
                studio.testid("setup-step-character").click()

                # uploaded through the page and mapped automatically
                before = studio.probe("s.setup.uploads")
                studio.testid("upload-model").set_input_files(str(path))
                studio.wait(f"s.setup.uploads > {before}", 120)
                assert studio.testid("model-message").get_attribute("data-kind") == "ok", name
                studio.page.wait_for_function(
                    "(name) => window.__studio.setup.character()?.name === name"
                    " && document.querySelectorAll('[data-testid=bone-map-row]').length >= 15",
                    arg=name,
                    timeout=30_000,
                )
                time.sleep(0.5)  # the list is drawn again once the character list comes back
                # the page lists every joint with its state; the mapping it shows
                statuses = studio.page.evaluate(
                    "() => Object.fromEntries([...document.querySelectorAll("
                    "'[data-testid=bone-map-row]')]"
                    ".map((r) => [r.dataset.joint, r.dataset.status]))"
                )
                assert "missing" not in statuses.values(), (name, statuses)
                for joint in RIG_CANONICAL.values():  # every joint the puppet drives
                    assert statuses[joint] in ("ok", "doubtful"), (name, joint, statuses)
                info = studio.probe("s.setup.character()")
                assert info["complete"], (name, info["mapping"])
                mapped = {m["bone"] for m in info["mapping"] if m["bone"]}
                assert len(mapped) >= 15 and mapped <= bones, (name, mapped - bones)
                studio.screenshot(f"character-{name}-1-mapped")

                # used from now on: it follows the puppet live, with its own bones
                loads = studio.probe("s.modelLoads()")
                studio.testid("use-character").click()
                studio.wait(f"s.modelLoads() > {loads} && s.character() === '{name}'", 120)
                assert server.api("/api/status")["model"]["name"] == name
                studio.testid("setup-close").click()
                studio.wait_live(min_markers=6)
                studio.wait("s.lastPose() !== null && s.lastPose().bones !== undefined", 60)
                live_bones = set(studio.probe("Object.keys(s.lastPose().bones)"))
                assert live_bones and live_bones <= bones, (name, live_bones - bones)

                # a take of the kick finds a kick, which plays on the character
                studio.record_take(4.0)
                results = studio.find()
                classes = [r["class"] for r in results]
                assert "kick" in classes, (name, results)
                studio.pick(classes.index("kick"))
                animation = server.api(f"/api/results/{studio.probe('s.picked()')}/animation")
                assert set(animation["bones"]) <= bones and len(animation["bones"]) >= 15, name
                _, moved, drawn = sb.view_motion(studio.view_png, 0.3)
                assert drawn > 0.01, (name, drawn)  # the character is drawn
                assert moved > 0.3, (name, moved)  # and it moves
                studio.screenshot(f"character-{name}-2-kick")
            assert server.api("/api/characters")["characters"] == [
                "mannequin",
                *sorted(CHARACTERS),
            ]
            assert server.alive()
            studio.close()
        finally:
            browser.close()
