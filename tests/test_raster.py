"""The software rasterizer: geometry, z-buffer, textures, Lambert shading, shadows."""

from __future__ import annotations

import cv2
import numpy as np

from puppetcap.capture.detect import MarkerDetector
from puppetcap.render.lens import distort_image
from puppetcap.render.primitives import box_mesh, quad_mesh
from puppetcap.render.raster import Lighting, Mesh, PinholeCamera, merge_meshes, rasterize
from puppetcap.render.renderer import render


def _pose(rvec=(0.0, 0.0, 0.0), t=(0.0, 0.0, 0.0)) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = cv2.Rodrigues(np.asarray(rvec, float))[0]
    out[:3, 3] = t
    return out


def _camera(width: int = 320, height: int = 240, f: float = 300.0) -> PinholeCamera:
    return PinholeCamera(np.eye(4), f, f, (width - 1) / 2, (height - 1) / 2, width, height)


def test_depth_of_a_box_face_matches_geometry() -> None:
    cam = _camera()
    box = box_mesh(_pose(t=(0.0, 0.0, 1.0)), np.array([0.1, 0.1, 0.05]), (0.5, 0.5, 0.5))
    g = rasterize(box, cam.camera_from_world, (cam.fx, cam.fy, cam.cx, cam.cy), (320, 240))
    assert abs(g.depth[120, 160] - 0.95) < 1e-9
    # silhouette: half width 0.1 m at 0.95 m -> 300 * 0.1 / 0.95 = 31.6 px each side
    row = g.covered[120]
    assert abs(row.sum() - 2 * 300 * 0.1 / 0.95) <= 2
    assert not g.covered[0, 0]


def test_z_buffer_keeps_the_nearest_surface_in_any_order() -> None:
    cam = _camera()
    near = box_mesh(_pose(t=(0.0, 0.0, 0.8)), np.array([0.05, 0.05, 0.01]), (1.0, 0.0, 0.0))
    far = box_mesh(_pose(t=(0.02, 0.0, 1.0)), np.array([0.2, 0.2, 0.01]), (0.0, 0.0, 1.0))
    light = Lighting(np.array([0.0, 0.0, -1.0]), shadows=False, specular=0.0)
    for meshes in ([near, far], [far, near]):
        image, depth = render(merge_meshes(meshes), cam, light, supersample=1)
        assert image[120, 160, 0] > 0.5 and image[120, 160, 2] < 0.1
        assert image[120, 300 - 160 + 160 - 40, 2] > 0.5
        assert abs(depth[120, 160] - 0.79) < 1e-6


def test_textured_marker_is_detected_at_its_projected_corners() -> None:
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    marker = cv2.aruco.generateImageMarker(dictionary, 7, 120, borderBits=1)
    pad = 30
    texture = np.full((120 + 2 * pad, 120 + 2 * pad), 255, np.uint8)
    texture[pad:-pad, pad:-pad] = marker
    rgb = np.repeat(texture[..., None], 3, axis=2).astype(np.float32) / 255
    size = 0.05
    half_quad = 0.5 * size * (120 + 2 * pad) / 120
    world_from_quad = _pose((0.5, -0.4, 0.3), (0.01, -0.005, 0.3))
    world_from_quad[:3, :3] = world_from_quad[:3, :3] @ np.diag([1.0, -1.0, -1.0])  # faces us
    quad = quad_mesh(world_from_quad, half_quad, (-0.5, -0.5, 179.5, 179.5))
    cam = _camera(640, 480, 600.0)
    image, _ = render(
        quad,
        cam,
        Lighting(np.array([0, 0, -1.0]), ambient=1.0, intensity=0.0, specular=0.0, shadows=False),
        texture=rgb,
    )
    gray = (image[..., 0] * 255).astype(np.uint8)
    found = MarkerDetector("4x4_50", refine="edges").detect(gray)
    assert [d.marker_id for d in found] == [7]
    h = size / 2
    obj = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]])
    rvec = cv2.Rodrigues(world_from_quad[:3, :3])[0]
    expected, _ = cv2.projectPoints(obj, rvec, world_from_quad[:3, 3], cam.camera_matrix, None)
    assert np.abs(found[0].corners - expected.reshape(4, 2)).max() < 0.3


def test_lambert_shading_follows_the_cosine() -> None:
    cam = _camera()
    quad = Mesh(
        np.array([[-0.2, -0.2, 1.0], [0.2, -0.2, 1.0], [0.2, 0.2, 1.0], [-0.2, 0.2, 1.0]]),
        np.tile([0.0, 0.0, -1.0], (4, 1)),
        np.full((4, 3), 0.8),
        np.array([[0, 1, 2], [0, 2, 3]]),
    )
    values = []
    for angle in (0.0, np.radians(60)):
        light = Lighting(
            np.array([np.sin(angle), 0.0, -np.cos(angle)]),
            intensity=1.0,
            ambient=0.0,
            specular=0.0,
            shadows=False,
        )
        image, _ = render(quad, cam, light, supersample=1)
        values.append(float(image[120, 160, 0]))
    assert abs(values[0] - 0.8) < 1e-5
    assert abs(values[1] / values[0] - 0.5) < 1e-4


def test_shadow_map_darkens_what_lies_under_an_occluder() -> None:
    cam = PinholeCamera(_pose(t=(0, 0, 1.0)), 300, 300, 159.5, 119.5, 320, 240)
    floor = box_mesh(_pose(t=(0, 0, 0.05)), np.array([0.4, 0.4, 0.005]), (0.8, 0.8, 0.8))
    blocker = box_mesh(_pose(t=(0, 0, -0.1)), np.array([0.05, 0.05, 0.01]), (0.8, 0.8, 0.8))
    scene = merge_meshes([floor, blocker])
    # light from the camera side at 45 degrees: the blocker's shadow falls beside it
    direction = np.array([1.0, 0.0, -1.0])
    lit, _ = render(scene, cam, Lighting(direction, shadows=True, specular=0.0), supersample=1)
    unlit, _ = render(scene, cam, Lighting(direction, shadows=False, specular=0.0), supersample=1)
    gray = lit[..., 0]
    # shadow centre on the floor (z = 0.045) is 0.145 m towards -x from the blocker's
    u = round(300 * -0.145 / 1.045 + 159.5)
    assert gray[119, u] < 0.7 * unlit[119, u, 0]
    assert abs(gray[119, u - 40] - unlit[119, u - 40, 0]) < 1e-6
    assert abs(gray[40, 40] - unlit[40, 40, 0]) < 1e-6


def test_distortion_moves_pixels_like_opencv_projection() -> None:
    width, height = 320, 240
    k = np.array([[300.0, 0, 159.5], [0, 300.0, 119.5], [0, 0, 1]])
    dist = np.array([-0.3, 0.05, 0.0, 0.0, 0.0])
    image = np.zeros((height, width, 1), np.float32)
    point = np.array([[0.4, 0.3, 1.0]])
    ideal = (k @ point.T).ravel()
    ideal = ideal[:2] / ideal[2]
    image[round(ideal[1]), round(ideal[0]), 0] = 1.0
    warped = distort_image(image[..., 0:1].repeat(3, axis=2), k, dist)[..., 0]
    expected, _ = cv2.projectPoints(point, np.zeros(3), np.zeros(3), k, dist)
    y, x = np.unravel_index(np.argmax(warped), warped.shape)
    assert np.hypot(x - expected[0, 0, 0], y - expected[0, 0, 1]) < 1.5
    assert np.hypot(x - ideal[0], y - ideal[1]) > 5
