"""Detection on real photos: AprilTag 36h11 (Swarmathon, with reference corners) and ArUco."""

from __future__ import annotations

import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from puppetcap.capture.detect import MarkerDetector, code_distance
from puppetcap.capture.dictionaries import dictionary_constant, dictionary_names
from puppetcap.capture.errors import CaptureError
from puppetcap.capture.single import detect_markers
from puppetcap.cli import main

#: The detector's stated limit: markers whose shorter side is below this are not promised.
MIN_SIDE_PX = 12.0
#: Corners meeting at an angle below this are ill-conditioned along the bisector (two
#: nearly parallel edge lines): there the edges, not the intersection, are compared.
ACUTE_DEG = 40.0


def _reference(txt: Path) -> list[tuple[int, np.ndarray]]:
    """Reference detections in OpenCV's conventions.

    The AprilTag library numbers corners counter-clockwise from the tag's bottom-left and
    puts pixel *corners* at integer coordinates; OpenCV goes clockwise from the top-left
    with pixel *centres* at integers. So: reverse, rotate by two, shift by -0.5 px.
    """
    rows = []
    for line in txt.read_text().splitlines():
        numbers = [float(v) for v in re.findall(r"-?\d+(?:\.\d+)?", line)]
        if len(numbers) != 9:
            continue
        corners = np.array(numbers[1:]).reshape(4, 2) - 0.5
        rows.append((int(numbers[0]), np.roll(corners[::-1], 2, axis=0)))
    return rows


def _angles_deg(quad: np.ndarray) -> np.ndarray:
    out = []
    for i in range(4):
        a, b = quad[i - 1] - quad[i], quad[(i + 1) % 4] - quad[i]
        cos = a @ b / np.linalg.norm(a) / np.linalg.norm(b)
        out.append(np.degrees(np.arccos(np.clip(cos, -1, 1))))
    return np.array(out)


def _line_distance(point: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    d = (b - a) / np.linalg.norm(b - a)
    r = point - a
    return float(abs(r[0] * d[1] - r[1] * d[0]))


@pytest.fixture(scope="module", params=["opencv", "detect-default"])
def swarmathon(data_dir: Path, request):
    """Each photo with its detections: by :class:`MarkerDetector` (OpenCV contours, the
    tracker's detector) and by what ``puppetcap detect`` does by default (both finders,
    corners aligned to the marker pattern)."""
    detector = MarkerDetector("apriltag_36h11", upsample=2)
    out = []
    for jpg in sorted((data_dir / "photos" / "apriltag-swarmathon").glob("*.jpg")):
        gray = cv2.imread(str(jpg), cv2.IMREAD_GRAYSCALE)
        if request.param == "opencv":
            found = detector.detect(gray)
        else:
            found = detect_markers(gray, "apriltag_36h11")
        out.append((jpg, gray, found, _reference(jpg.with_suffix(".txt"))))
    assert len(out) == 3
    return out


def _match(found, ref_corners):
    centre = ref_corners.mean(axis=0)
    near = [d for d in found if np.linalg.norm(d.centre - centre) < 6]
    return near[0] if near else None


def test_every_reference_tag_found_with_accurate_corners(swarmathon) -> None:
    checked = skipped_small = acute = 0
    worst = 0.0
    for jpg, _, found, reference in swarmathon:
        for ref_id, ref in reference:
            short_side = np.linalg.norm(ref - np.roll(ref, -1, axis=0), axis=1).min()
            det = _match(found, ref)
            if short_side < MIN_SIDE_PX and det is None:
                skipped_small += 1
                continue
            assert det is not None, f"{jpg.name}: reference tag at {ref.mean(0)} not found"
            assert det.marker_id == ref_id
            angles = _angles_deg(ref)
            for i in range(4):
                error = float(np.linalg.norm(det.corners[i] - ref[i]))
                if angles[i] < ACUTE_DEG:
                    acute += 1
                    for j in (i - 1, (i + 1) % 4):
                        edge = _line_distance(ref[i], det.corners[i], det.corners[j])
                        assert edge < 1.5, f"{jpg.name}: acute corner off its edge by {edge}"
                    continue
                worst = max(worst, error)
                assert error < 1.5, f"{jpg.name}: corner {i} of tag at {ref.mean(0)} off by {error}"
            checked += 1
    assert checked >= 45 and skipped_small <= 1 and acute <= 4
    assert worst > 0.0


def test_no_false_detections(swarmathon) -> None:
    """Every detection is a real tag: id 0 (the only id on the cubes) at a distinct place.

    Detections missing from the reference lists must be the side and top faces the README
    says are missing: they decode as id 0 like the listed ones (a false positive would
    carry any of 587 ids), and the one the README names is found where it says.
    """
    extra_total = 0
    for jpg, gray, found, reference in swarmathon:
        ref_ids = {rid for rid, _ in reference}
        centres = np.array([r.mean(axis=0) for _, r in reference])
        for det in found:
            assert det.marker_id in ref_ids, f"{jpg.name}: id {det.marker_id} is not on the cubes"
            others = [d for d in found if d is not det]
            assert all(np.linalg.norm(d.centre - det.centre) > 4 for d in others)
            if np.min(np.linalg.norm(centres - det.centre, axis=1)) > 6:
                extra_total += 1
                assert code_distance(gray, det.corners, "apriltag_36h11", det.marker_id) <= 14
        if jpg.name.startswith("33369213973"):
            noted = [d for d in found if 361 <= d.centre[0] <= 378 and 339 <= d.centre[1] <= 371]
            assert len(noted) == 1
    assert extra_total < 25


def test_clear_tags_decode_strictly(swarmathon) -> None:
    """Listed tags read back with at most 3 wrong cells at the refined corners."""
    distances = []
    for _, gray, found, reference in swarmathon:
        for _, ref in reference:
            det = _match(found, ref)
            side = np.linalg.norm(ref - np.roll(ref, -1, axis=0), axis=1).min()
            if det is not None and side > 25:
                distances.append(code_distance(gray, det.corners, "apriltag_36h11", 0))
    assert len(distances) >= 10
    assert np.median(distances) <= 1 and max(distances) <= 3


def test_aruco_phone_photo_and_test_image(data_dir: Path) -> None:
    folder = data_dir / "photos" / "aruco-phone"
    detector = MarkerDetector("5x5_100")
    small = cv2.imread(str(folder / "test_image_1.png"))
    found_small = detector.detect(small)
    ids = [d.marker_id for d in found_small]
    assert ids == sorted(set(ids)) and len(ids) == 5
    gray = cv2.cvtColor(small, cv2.COLOR_BGR2GRAY)
    for det in found_small:
        x0, y0 = np.floor(det.corners.min(axis=0)).astype(int)
        x1, y1 = np.ceil(det.corners.max(axis=0)).astype(int)
        dark = gray[y0 - 3 : y1 + 4, x0 - 3 : x1 + 4] < 128
        cols = np.flatnonzero(dark.any(axis=0))
        rows = np.flatnonzero(dark.any(axis=1))
        left, right = x0 - 3 + cols[0] - 0.5, x0 - 3 + cols[-1] + 0.5
        top, bottom = y0 - 3 + rows[0] - 0.5, y0 - 3 + rows[-1] + 0.5
        box = np.array([[left, top], [right, top], [right, bottom], [left, bottom]])
        assert any(np.abs(np.roll(box, k, 0) - det.corners).max() < 0.75 for k in range(4))
    phone = cv2.imread(str(folder / "pose_test.jpg"), cv2.IMREAD_GRAYSCALE)
    phone = cv2.resize(phone, None, fx=0.25, fy=0.25, interpolation=cv2.INTER_AREA)
    found_phone = detector.detect(phone)
    assert [d.marker_id for d in found_phone] == ids
    assert MarkerDetector("4x4_50").detect(phone) == []
    assert MarkerDetector("apriltag_36h11").detect(phone) == []


def test_dictionary_names() -> None:
    names = dictionary_names()
    assert {"4x4_50", "6x6_250", "apriltag_36h11"} <= set(names)
    assert dictionary_constant("APRILTAG_36h11") == cv2.aruco.DICT_APRILTAG_36h11
    with pytest.raises(CaptureError, match="unknown marker dictionary 'nope'"):
        dictionary_constant("nope")


def test_detect_cli_json_and_errors(data_dir: Path, tmp_path: Path, capsys) -> None:
    image = data_dir / "photos" / "aruco-phone" / "test_image_1.png"
    calib = tmp_path / "camera.yaml"
    from puppetcap.capture.camera import default_camera, save_camera

    height, width = cv2.imread(str(image)).shape[:2]
    save_camera(default_camera(width, height), calib)
    assert main(["detect", str(image), "--dict", "5x5_100", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert len(rows) == 5 and all(len(r["corners"]) == 4 for r in rows)
    assert "rotation" not in rows[0]
    args = ["detect", str(image), "--dict", "5x5_100", "--calib", str(calib)]
    # the detector's own corners (the edge fit): exact on this crisp synthetic image
    assert main([*args, "--marker-size", "0.05", "--json", "--no-template"]) == 0
    rows = json.loads(capsys.readouterr().out)
    rot = np.array(rows[0]["rotation"])
    assert np.allclose(rot @ rot.T, np.eye(3), atol=1e-5) and rows[0]["translation"][2] > 0
    errors = {r["id"]: r["reprojection_error"] for r in rows}
    # marker 70 in this image is 85 x 84 px, not square: the square model cannot fit it
    assert all(e < 0.05 for i, e in errors.items() if i != 70) and errors[70] > 0.1
    # both pose solutions with their errors, the chosen one first
    for row in rows:
        first, second = row["candidates"]
        assert first["reprojection_error"] == row["reprojection_error"]
        assert second["reprojection_error"] >= first["reprojection_error"]
        assert isinstance(row["ambiguous"], bool)
    # by default the corners are aligned to the marker pattern: within 0.5 px here too (the
    # image's cells are whole pixels, up to 0.5 px off the true grid, which the
    # alignment sees and the edge fit does not)
    assert main([*args, "--marker-size", "0.05", "--json"]) == 0
    aligned = {r["id"]: np.array(r["corners"]) for r in json.loads(capsys.readouterr().out)}
    for row in rows:
        if row["id"] != 70:
            assert np.abs(aligned[row["id"]] - np.array(row["corners"])).max() < 0.5
    assert main(["detect", str(image), "--dict", "5x5_100", "--detector", "apriltag3"]) == 2
    assert "reads only AprilTag dictionaries" in capsys.readouterr().err
    assert main(["detect", str(image), "--dict", "9x9_1"]) == 2
    assert "unknown marker dictionary" in capsys.readouterr().err
    bad = tmp_path / "bad.png"
    bad.write_text("not an image")
    assert main(["detect", str(bad), "--dict", "4x4_50"]) == 2
    assert "cannot be read as an image" in capsys.readouterr().err
