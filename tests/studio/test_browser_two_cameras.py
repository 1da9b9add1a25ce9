"""Two cameras and the multi-face rig in the studio page, in a real browser (issue 16).

Debian's headless Chromium, driven by Playwright, opens a real ``puppetcap studio --rig
humanoid-10x2 --camera 0,1`` whose project calibration is the virtual studio's two cameras
(``simulate --second-camera 35,15 --stereo-calib``). Chromium's file-backed fake camera
exposes a single device, so it plays both cameras' videos side by side and the page sees
its halves as two cameras (``scripts/studio_browser.py``, ``TWO_CAMERAS_JS``); from
getUserMedia on everything is the page's and the server's real path. The page must:

- open both cameras at start (``--camera 0,1``), draw both videos with their marker
  outlines, every marker coloured by its segment's joint state, and get poses fused from
  both cameras (markers only camera 1 sees);
- let the user drop and pick the second camera in the chooser, and remember the choice
  across a reload;
- record a 4 s continuous take with both cameras and find a kick in the top 3;
- with a one-camera calibration, say in one line how to get a second camera and stay on one.

Screenshots are kept in ``out/test-studio-browser/two-cameras-*.png``.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from playwright.sync_api import Playwright

from conftest import StereoClip
from puppetcap.capture.camera import load_camera, save_camera
from puppetcap.pose.trackfile import read_track

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts"))
import studio_browser as sb  # noqa: E402  (the shared driver in scripts/)

SHOTS = ROOT / "out" / "test-studio-browser"

pytestmark = pytest.mark.slow

#: The last pose's markers, per camera: the colours drawn on that camera's overlay at eight
#: points of each marker's outline (its edges' quarter points: the id label at the centre
#: and neighbours' labels may cover a corner) and the colour of its segment's joint state.
MARKER_COLOURS_JS = """
() => {
  const pose = window.__studio.lastPose();
  if (!pose || !pose.views) return null;
  const colours = {
    observed: "#3ddc84", inferred: "#f5b83d", predicted: "#4da3ff", unknown: "#6b7280",
  };
  const rgb = (hex) => [1, 3, 5].map((i) => parseInt(hex.slice(i, i + 2), 16));
  return pose.views.map((view) => {
    const canvas = document.querySelector(`[data-testid=overlay-${view.camera}]`);
    const ctx = canvas.getContext("2d");
    const [fw, fh] = view.size;
    const scale = Math.min(canvas.width / fw, canvas.height / fh);
    const offX = (canvas.width - fw * scale) / 2;
    const offY = (canvas.height - fh * scale) / 2;
    return view.markers.map((m) => {
      const drawn = [];
      for (let e = 0; e < 4; e += 1) {
        const [a, b] = [m.corners[e], m.corners[(e + 1) % 4]];
        for (const f of [0.35, 0.65]) {
          const x = offX + (a[0] + f * (b[0] - a[0])) * scale;
          const y = offY + (a[1] + f * (b[1] - a[1])) * scale;
          const px = ctx.getImageData(Math.round(x), Math.round(y), 1, 1).data;
          drawn.push([px[0], px[1], px[2], px[3]]);
        }
      }
      const state = document.querySelector(`[data-testid=joint-state-${m.segment}]`).dataset
        .state;
      return { id: m.id, segment: m.segment, state, drawn, expected: rgb(colours[state]) };
    });
  });
}
"""


def outline_matches(marker: dict[str, Any]) -> bool:
    """Whether the marker's outline is drawn in its segment's state colour.

    At least two of the eight sampled points have that colour's hue (channels relative to
    the brightest within 0.12; anti-aliasing and the ids' translucent labels, which may
    cover much of a small marker's outline, darken it).
    """

    def hue(rgb: Any) -> np.ndarray:
        values = np.asarray(rgb[:3], dtype=float)
        return values / max(values.max(), 1.0)

    expected = hue(marker["expected"])
    hits = [
        px[3] > 150 and max(px[:3]) > 40 and np.abs(hue(px) - expected).max() < 0.12
        for px in marker["drawn"]
    ]
    return sum(hits) >= 2


@pytest.fixture(scope="module")
def two_camera_video(
    stereo_clip: Callable[[str], StereoClip], tmp_path_factory: pytest.TempPathFactory
) -> tuple[StereoClip, Path]:
    clip = stereo_clip("humanoid-10x2")
    out = tmp_path_factory.mktemp("two-cameras") / "side-by-side.y4m"
    return clip, sb.side_by_side_video(*clip.videos, out)


def wait_cameras(studio: sb.StudioPage, n: int, timeout_s: float = sb.STEP_TIMEOUT_S) -> None:
    """Until the page sends ``n`` cameras and the server answers with ``n``-camera poses."""
    studio.wait(
        f"s.cameras() === {n} && s.lastPose() !== null && (s.lastPose().cameras || 1) === {n}"
        f" && s.markerCounts.length === {n} && s.markerCounts[0] >= 6",
        timeout_s,
    )


def test_two_cameras_in_the_page_with_the_multi_face_rig(
    playwright: Playwright,
    two_camera_video: tuple[StereoClip, Path],
    cmu_db: Path,
    tmp_path: Path,
) -> None:
    clip, video = two_camera_video
    project = tmp_path / "project"
    project.mkdir()
    (project / "camera.yaml").write_bytes(clip.calibration.read_bytes())
    extra = ("--rig", "humanoid-10x2", "--camera", "0,1")
    with sb.StudioServer(cmu_db, project, tmp_path / "server.log", *extra) as server:
        browser = sb.launch_chromium(playwright, video)
        try:
            studio = sb.StudioPage(browser, server.url, SHOTS, two_cameras=True)
            # --camera 0,1: both cameras from the start
            wait_cameras(studio, 2, sb.FIRST_POSE_TIMEOUT_S)
            assert studio.testid("camera-video-1").is_visible()
            for testid in ("camera-video", "camera-video-1"):
                size = studio.testid(testid).evaluate("v => [v.videoWidth, v.videoHeight]")
                assert size == [640, 480], (testid, size)
            assert studio.testid("camera2-select").input_value() == "puppet-camera-1"
            status = sb_status(studio)
            assert status["cameras"]["in_use"] == 2 and status["cameras"]["available"] == 2

            # the pose comes from both cameras: camera 1 sees markers camera 0 does not
            only_camera_1: set[int] = set()
            colours: list[Any] = []
            for _ in range(60):
                pose = studio.probe("s.lastPose()")
                ids = [{m["id"] for m in v["markers"]} for v in pose["views"]]
                only_camera_1 |= ids[1] - ids[0]
                colours = studio.page.evaluate(MARKER_COLOURS_JS) or colours
                if only_camera_1 and len(ids[1]) >= 4:
                    break
                studio.page.wait_for_timeout(100)
            assert only_camera_1, "camera 1 adds no marker to the pose"
            # every marker of a segment (ids 0-9 and the second faces' 10-19) is outlined in
            # its segment's state colour, on both cameras' overlays
            drawn = [m for view in colours for m in view]
            assert len(colours) == 2 and len(colours[1]) >= 1, colours
            assert any(m["id"] >= 10 for m in drawn), drawn
            studio.screenshot("two-cameras-1-live")
            for m in drawn:
                assert outline_matches(m), m

            # the chooser: drop the second camera; the choice survives a reload
            studio.testid("camera2-select").select_option("")
            wait_cameras(studio, 1)
            assert not studio.testid("camera-video-1").is_visible()
            studio.page.reload()
            studio.page.wait_for_function("() => window.__studio && window.__studio.status")
            wait_cameras(studio, 1)
            # ... pick it again; remembered too
            studio.testid("camera2-select").select_option("puppet-camera-1")
            wait_cameras(studio, 2)
            studio.page.reload()
            studio.page.wait_for_function("() => window.__studio && window.__studio.status")
            wait_cameras(studio, 2)

            # capture with both cameras and find
            take = studio.record_take(4.0)
            track = read_track(project / "takes" / f"{take['id']}.json")
            assert track.rig == "humanoid-10x2"
            assert len(track.camera["more_cameras"]) == 1
            results = studio.find()
            studio.screenshot("two-cameras-2-find")
            assert "kick" in [r["class"] for r in results[:3]], results
            assert not studio.errors, studio.errors
            studio.close()
        finally:
            browser.close()


def sb_status(studio: sb.StudioPage) -> dict[str, Any]:
    """The server's ``/api/status``, fetched by the page."""
    return dict(studio.page.evaluate("async () => (await fetch('/api/status')).json()"))


def test_without_a_two_camera_calibration_the_page_says_how_to_get_one(
    playwright: Playwright,
    two_camera_video: tuple[StereoClip, Path],
    cmu_db: Path,
    tmp_path: Path,
) -> None:
    clip, video = two_camera_video
    project = tmp_path / "project"
    project.mkdir()
    save_camera(load_camera(clip.calibration), project / "camera.yaml")  # camera 0 only
    with sb.StudioServer(cmu_db, project, tmp_path / "server.log", "--camera", "0,1") as server:
        browser = sb.launch_chromium(playwright, video)
        try:
            studio = sb.StudioPage(browser, server.url, SHOTS, two_cameras=True)
            note = studio.testid("camera-note")
            note.wait_for(state="visible", timeout=sb.STEP_TIMEOUT_S * 1000)
            text = note.inner_text()
            assert "\n" not in text and "has no second camera" in text
            assert "puppetcap calibrate-camera --images DIR0 DIR1" in text
            assert studio.probe("s.cameras()") == 1
            assert not studio.testid("camera-video-1").is_visible()
            assert studio.testid("camera2-select").input_value() == ""
            studio.screenshot("two-cameras-3-no-calibration")
            studio.close()
        finally:
            browser.close()
    # the command line says it too, in one line
    log = (tmp_path / "server.log").read_text()
    said = [line for line in log.splitlines() if line.startswith("--camera 0,1: ")]
    assert len(said) == 1 and "has no second camera" in said[0], log[-2000:]
    assert said[0].endswith("using one camera"), said
