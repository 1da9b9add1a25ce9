"""The compiled, batched edge-fit corner refinement against a plain NumPy reference.

:func:`_reference_refine` is the edge fit written out with NumPy, SciPy and one
``cv2.remap`` per edge (the implementation the compiled kernel replaced, kept verbatim):
the kernel must give the same corners (within 1e-3 px) on real photos and studio
renders, and keep the input corners wherever the reference does.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray
from scipy.ndimage import convolve1d

from puppetcap.capture.detect import (
    MarkerDetector,
    refine_corners_by_edges,
    refine_corners_by_edges_batch,
    tracking_parameters,
)
from puppetcap.capture.errors import CaptureError
from puppetcap.capture.ippe import marker_object_points
from puppetcap.capture.tracking import refine_corners_subpix
from puppetcap.formats.io import load_motion
from puppetcap.rig import load_rig
from puppetcap.sim.studio import Studio, StudioSettings

FloatArray = NDArray[np.float64]

#: Agreement required between the kernel and the reference, pixels.
AGREE_PX = 1e-3

_PROFILE_STEP = 0.25
_PROFILE_KERNEL = np.exp(-0.5 * (np.arange(-4, 5) * _PROFILE_STEP / 0.6) ** 2)
_PROFILE_KERNEL /= _PROFILE_KERNEL.sum()


def _sample(gray: NDArray[Any], points: FloatArray) -> FloatArray:
    flat = points.reshape(-1, 2).astype(np.float32)
    values = cv2.remap(
        gray,
        flat[:, 0].reshape(1, -1),
        flat[:, 1].reshape(1, -1),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    )
    return values.reshape(points.shape[:-1]).astype(np.float64)


def _fit_edge_line(
    gray: NDArray[Any], start: FloatArray, end: FloatArray, outward: FloatArray, reach: float
) -> tuple[FloatArray, FloatArray] | None:
    length = float(np.linalg.norm(end - start))
    n_along = int(np.clip(length / 1.5, 6, 40))
    along = np.linspace(0.15, 0.85, n_along)
    offsets = np.arange(-reach, reach + 1e-9, _PROFILE_STEP)
    base = start[None, :] + along[:, None] * (end - start)[None, :]
    grid = base[:, None, :] + offsets[None, :, None] * outward[None, None, :]
    profile = _sample(gray, grid)
    smooth = convolve1d(profile, _PROFILE_KERNEL, axis=1, mode="nearest")
    slope = np.gradient(smooth, axis=1)
    prior = np.exp(-0.5 * (offsets / (0.6 * reach)) ** 2)
    best = np.argmax((slope * prior[None, :])[:, 1:-1], axis=1) + 1
    rows = np.arange(n_along)
    y0, y1, y2 = slope[rows, best - 1], slope[rows, best], slope[rows, best + 1]
    denom = y0 - 2 * y1 + y2
    shift = np.where(np.abs(denom) > 1e-12, 0.5 * (y0 - y2) / np.where(denom == 0, 1, denom), 0)
    strength = y1
    keep = strength > 0.25 * max(float(np.median(strength)), 1e-6)
    if keep.sum() < 4:
        return None
    edge_offset = offsets[best] + np.clip(shift, -1, 1) * _PROFILE_STEP
    points = base + edge_offset[:, None] * outward[None, :]
    points, weights = points[keep], strength[keep]
    for _ in range(2):
        centre = (weights[:, None] * points).sum(0) / weights.sum()
        d = points - centre
        cov = (weights[:, None, None] * d[:, :, None] * d[:, None, :]).sum(0)
        _, vectors = np.linalg.eigh(cov)
        normal = vectors[:, 0]
        residual = np.abs(d @ normal)
        inliers = residual <= max(3.0 * float(np.median(residual)), 0.3)
        if inliers.sum() < 4 or inliers.all():
            break
        points, weights = points[inliers], weights[inliers]
    return centre, normal


def _reference_refine(gray: NDArray[Any], corners: FloatArray) -> FloatArray:
    corners = np.asarray(corners, dtype=np.float64)
    side = float(np.linalg.norm(corners - np.roll(corners, -1, axis=0), axis=1).min())
    x0, y0 = np.floor(corners.min(axis=0) - 8).astype(int)
    x1, y1 = np.ceil(corners.max(axis=0) + 8).astype(int)
    x0, y0 = max(x0, 0), max(y0, 0)
    patch = gray[y0 : y1 + 1, x0 : x1 + 1].astype(np.float32)
    if patch.size == 0:
        return corners
    local = corners - np.array([x0, y0], dtype=np.float64)
    centroid = local.mean(axis=0)
    refined = local
    for reach in (float(np.clip(0.12 * side, 1.5, 4.0)), 1.25):
        lines = []
        for i in range(4):
            start, end = refined[i], refined[(i + 1) % 4]
            direction = (end - start) / max(float(np.linalg.norm(end - start)), 1e-9)
            outward = np.array([direction[1], -direction[0]])
            if np.dot(outward, 0.5 * (start + end) - centroid) < 0:
                outward = -outward
            lines.append(_fit_edge_line(patch, start, end, outward, reach))
        new = refined.copy()
        for i in range(4):
            a, b = lines[(i - 1) % 4], lines[i]
            if a is None or b is None:
                continue
            normals = np.stack([a[1], b[1]])
            if abs(np.linalg.det(normals)) < 1e-3:
                continue
            point = np.linalg.solve(normals, np.array([a[1] @ a[0], b[1] @ b[0]]))
            if np.linalg.norm(point - refined[i]) < 0.5 * side:
                new[i] = point
        refined = new
    return refined + np.array([x0, y0], dtype=np.float64)


def _assert_agrees(gray: NDArray[Any], corners: FloatArray) -> FloatArray:
    """Batch vs reference on ``corners`` (n, 4, 2); returns the batch result."""
    batch = refine_corners_by_edges_batch(gray, corners)
    reference = np.stack([_reference_refine(gray, quad) for quad in corners])
    assert batch.shape == corners.shape
    assert np.abs(batch - reference).max() < AGREE_PX
    assert np.array_equal(batch == corners, reference == corners)
    return batch


@pytest.fixture(scope="module")
def photo_markers(data_dir: Path) -> list[tuple[NDArray[Any], FloatArray]]:
    """Real photos with the contour detector's unrefined corners."""
    out = []
    swarmathon = MarkerDetector("apriltag_36h11", refine="none", upsample=2)
    for jpg in sorted((data_dir / "photos" / "apriltag-swarmathon").glob("*.jpg")):
        gray = cv2.imread(str(jpg), cv2.IMREAD_GRAYSCALE)
        out.append((gray, np.array([d.corners for d in swarmathon.detect(gray)])))
    folder = data_dir / "photos" / "aruco-phone"
    aruco = MarkerDetector("5x5_100", refine="none")
    small = cv2.imread(str(folder / "test_image_1.png"), cv2.IMREAD_GRAYSCALE)
    phone = cv2.imread(str(folder / "pose_test.jpg"), cv2.IMREAD_GRAYSCALE)
    phone = cv2.resize(phone, None, fx=0.25, fy=0.25, interpolation=cv2.INTER_AREA)
    for gray in (small, phone):
        out.append((gray, np.array([d.corners for d in aruco.detect(gray)])))
    return out


@pytest.fixture(scope="module")
def studio_markers(data_dir: Path):
    """Studio frames (kick), the detector's corners and the true projected corners."""
    rig = load_rig("humanoid-10")
    motion = load_motion(data_dir / "cmu/bvh/10_01.bvh").slice_frames(1, 120)
    studio = Studio(rig, motion, StudioSettings(), max_frames=12)
    grays = [cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f, _ in studio.frames()]
    truth = studio.ground_truth
    assert truth is not None
    cam = studio.camera
    detector = MarkerDetector(
        rig.marker_dictionary, refine="none", parameters=tracking_parameters()
    )
    segment_of = {seg.marker_id: s for s, seg in enumerate(rig.segments)}
    out = []
    for k, gray in enumerate(grays):
        found = [d for d in detector.detect(gray) if d.marker_id in segment_of]
        true = []
        for det in found:
            s = segment_of[det.marker_id]
            pose = truth.camera_from_marker[k, s]
            pixels, _ = cv2.projectPoints(
                marker_object_points(rig.segments[s].marker_size),
                cv2.Rodrigues(pose[:3, :3])[0],
                pose[:3, 3],
                cam.camera_matrix,
                cam.distortion,
            )
            true.append(pixels.reshape(4, 2))
        out.append((gray, np.array([d.corners for d in found]), np.array(true)))
    return out


def test_batch_matches_reference_on_photos(photo_markers) -> None:
    n = 0
    for gray, corners in photo_markers:
        refined = _assert_agrees(gray, corners)
        n += len(corners)
        assert np.abs(refined - corners).max() > 0.1  # the fit moved the corners
    assert n >= 60


def test_batch_matches_reference_on_studio_renders_and_perturbed_corners(studio_markers) -> None:
    rng = np.random.default_rng(7)
    n = 0
    for gray, corners, _ in studio_markers:
        _assert_agrees(gray, corners)
        _assert_agrees(gray, corners + rng.uniform(-2.0, 2.0, corners.shape))
        n += len(corners)
    assert n >= 80


def test_edges_beat_corner_subpix_against_the_truth(studio_markers) -> None:
    """On studio renders the edge fit is closer to the true corners than ``cornerSubPix``
    in the tail (p99 0.62 against 0.81 px: ``cornerSubPix`` windows catch neighbouring
    structure) and close to it in the median: on the larger markers (35-50 px a side)
    ``cornerSubPix`` is better in the median (0.12 against 0.19 px per marker; 0.15 without
    the lens distortion, which bends the edges the fit takes for straight lines), on the
    smaller ones the edge fit is (0.22 against 0.25 px)."""
    detected, subpix, edges = [], [], []
    for gray, corners, true in studio_markers:
        detected.append(np.linalg.norm(corners - true, axis=2).ravel())
        subpix.append(np.linalg.norm(refine_corners_subpix(gray, corners) - true, axis=2).ravel())
        batch = refine_corners_by_edges_batch(gray, corners)
        edges.append(np.linalg.norm(batch - true, axis=2).ravel())
    d, s, e = (np.concatenate(v) for v in (detected, subpix, edges))
    assert np.median(e) < 0.5 * np.median(d) and np.median(e) < 1.3 * np.median(s)
    assert np.percentile(e, 99) < 0.85 * np.percentile(s, 99) and e.max() < 2.0


def test_border_featureless_and_outside_markers_follow_the_reference() -> None:
    rng = np.random.default_rng(3)
    gray = np.full((120, 160), 200, np.uint8)
    gray[20:60, 30:70] = 30  # a dark square with corners at pixel edges
    gray[90:120, 130:160] = 30  # one cut by the image's bottom-right border
    noisy = np.clip(gray + rng.normal(0, 3, gray.shape), 0, 255).astype(np.uint8)
    square = np.array([[29.5, 19.5], [69.5, 19.5], [69.5, 59.5], [29.5, 59.5]])
    quads = np.stack(
        [
            square + [[1.2, -0.8], [-0.9, 1.1], [0.7, 0.6], [-1.0, -1.3]],
            np.array([[129.5, 89.5], [161.0, 89.5], [161.0, 121.0], [129.5, 121.0]]),
            square + [400.0, 300.0],  # outside the image: empty patch
            square - [100.0, 100.0],  # outside, above-left (Python slicing from the end)
        ]
    )
    refined = _assert_agrees(noisy, quads)
    assert np.abs(refined[0] - square).max() < 0.1
    assert np.array_equal(refined[2:], quads[2:])
    featureless = quads[:1] + [70.0, 0.0]  # on the noiseless background: no edge to fit
    assert np.array_equal(_assert_agrees(gray, featureless), featureless)
    single = refine_corners_by_edges(noisy, quads[0])
    assert np.array_equal(single, refined[0])
    not_finite = quads[:1].copy()
    not_finite[0, 2, 0] = np.nan
    assert np.array_equal(
        refine_corners_by_edges_batch(noisy, not_finite), not_finite, equal_nan=True
    )
    assert refine_corners_by_edges_batch(noisy, np.zeros((0, 4, 2))).shape == (0, 4, 2)
    as_float = refine_corners_by_edges_batch(noisy.astype(np.float32), quads[:1])
    assert np.abs(as_float - refined[:1]).max() < AGREE_PX


def test_bad_shapes_are_capture_errors() -> None:
    gray = np.zeros((20, 20), np.uint8)
    with pytest.raises(CaptureError, match=r"shape \(n, 4, 2\)"):
        refine_corners_by_edges_batch(gray, np.zeros((4, 2)))
    with pytest.raises(CaptureError, match="grey image"):
        refine_corners_by_edges_batch(np.zeros((20, 20, 3), np.uint8), np.zeros((1, 4, 2)))
    with pytest.raises(CaptureError, match=r"shape \(4, 2\)"):
        refine_corners_by_edges(gray, np.zeros((1, 4, 2)))
