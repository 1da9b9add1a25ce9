"""Offscreen previews of animated characters and skeletons: PNG, GIF, MP4, contact sheets.

A :class:`Subject` is what gets drawn: a skinned glTF character posed by a motion on its
rig (:func:`character_subject`), or a motion drawn as shaded bones
(:func:`skeleton_subject`). Each frame is drawn by :func:`puppetcap.render.renderer.render`
with a checker ground under the subject, a shadow, and a camera that follows the subject
(its look-at point is the body's centre smoothed over one second; its distance fits the
largest extent of the body about that centre over the whole clip).

Conventions: world +Y up, metres; images are 8-bit sRGB (height, width, 3) RGB arrays.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from puppetcap.formats.gltf import GltfDocument, GltfSkeleton
from puppetcap.io_utils import atomic_path
from puppetcap.render.errors import RenderError
from puppetcap.render.raster import Mesh, merge_meshes
from puppetcap.render.renderer import render
from puppetcap.render.scene import (
    CENTRE_COLOUR,
    LEFT_COLOUR,
    RIGHT_COLOUR,
    bone_mesh,
    default_lighting,
    framing_cameras,
    ground_mesh,
    skeleton_bones,
    smooth_track,
)
from puppetcap.render.skinning import load_character, node_world_for_motion, pose_mesh
from puppetcap.retarget.bone_map import automatic_bone_map, split_name
from puppetcap.skeleton.kinematics import forward_kinematics
from puppetcap.skeleton.model import FloatArray, Motion, Skeleton
from puppetcap.skeleton.rotations import quaternion_apply

Image = NDArray[np.uint8]
OUTPUT_SUFFIXES = (".png", ".gif", ".mp4")


@dataclass(frozen=True, eq=False)
class Subject:
    """Something to draw over frames.

    Attributes
    ----------
    n_frames : int
    frame_time : float, seconds
    mesh_at : callable
        ``mesh_at(frame) -> Mesh`` in world coordinates (metres, +Y up).
    anchors : ndarray, shape (n_frames, n_points, 3), metres
        A few points per frame (joints) that bound the body, for framing.
    facing : ndarray, shape (3,)
        Direction the subject faces at the start (the camera stands in front).
    name : str
    texture : ndarray, shape (h, w, 3), float32 linear RGB, or None
        The texture the meshes' textured triangles use.
    """

    n_frames: int
    frame_time: float
    mesh_at: Callable[[int], Mesh]
    anchors: FloatArray
    facing: FloatArray
    name: str
    texture: NDArray[np.float32] | None = None


def _facing(positions: FloatArray, skeleton: Skeleton) -> FloatArray:
    """Facing at frame 0, ``cross(left_hip - right_hip, up)``; +Z if the legs are not found."""
    found = automatic_bone_map(skeleton)
    if "left_upper_leg" not in found or "right_upper_leg" not in found:
        return np.array([0.0, 0.0, 1.0])
    left = skeleton.index(found["left_upper_leg"])
    right = skeleton.index(found["right_upper_leg"])
    lateral = positions[0, left] - positions[0, right]
    lateral[1] = 0.0
    fwd = np.cross(lateral, np.array([0.0, 1.0, 0.0]))
    norm = np.linalg.norm(fwd)
    return fwd / norm if norm > 1e-9 else np.array([0.0, 0.0, 1.0])


def character_subject(doc: GltfDocument, rig: GltfSkeleton, motion: Motion) -> Subject:
    """Return a skinned glTF character posed by ``motion`` (on ``rig.skeleton``).

    Raises
    ------
    RenderError
        If the motion is not on the character's skeleton or the model has no triangles.
    """
    if motion.skeleton.names != rig.skeleton.names:
        raise RenderError("the motion is not on this model's skeleton", path=doc.path)
    character = load_character(doc, rig)
    if not character.parts:
        raise RenderError("the model has no triangle meshes to draw", path=doc.path)
    frames = np.arange(motion.n_frames)
    joint_nodes = list(rig.joint_nodes)
    anchors = np.empty((motion.n_frames, len(joint_nodes), 3))
    chunk = 256
    for start in range(0, motion.n_frames, chunk):
        part = frames[start : start + chunk]
        anchors[part] = node_world_for_motion(character, motion, part)[:, joint_nodes][..., :3, 3]

    def mesh_at(frame: int) -> Mesh:
        world = node_world_for_motion(character, motion, np.array([frame]))[0]
        return pose_mesh(character, world)

    return Subject(
        motion.n_frames,
        motion.frame_time,
        mesh_at,
        anchors,
        _facing(anchors, rig.skeleton),
        motion.name or doc.path.stem,
        character.texture,
    )


def skeleton_subject(motion: Motion) -> Subject:
    """Return a motion drawn as shaded boxes along its bones (left blue, right red).

    Bones to joints whose translation is animated, and bones from joints above the hips
    (a root joint on the floor), are not drawn and do not count for framing.
    """
    skel = motion.skeleton
    pose = forward_kinematics(motion)
    metres = skel.metres_per_unit
    positions = pose.positions * metres
    parents, children = skeleton_bones(skel.parents)
    # A child whose translation is animated is not held by a bone (Bandai's Hips below a
    # joint_Root on the floor): draw no bone to it, and leave a bare root out of framing.
    size = float(np.abs(skel.offsets).max()) or 1.0
    rigid = np.ptp(motion.local_translations[:, children], axis=0).max(axis=1) < 1e-6 * size
    # Nor from joints above the hips (a root on the floor is not a body part).
    hips = automatic_bone_map(skel).get("hips")
    if hips is not None:
        above = set(skel.chain_to_root(skel.index(hips))[1:])
        rigid &= np.array([int(p) not in above for p in parents], dtype=bool)
    parents, children = parents[rigid], children[rigid]
    drawn = np.unique(np.concatenate([parents, children, list(skel.end_sites)])).astype(np.int64)
    ends = {j: off for j, off in skel.end_sites.items()}
    colours = []
    for j in list(children) + list(ends):
        side, _ = split_name(skel.names[j])
        colours.append(
            LEFT_COLOUR if side == "left" else RIGHT_COLOUR if side == "right" else CENTRE_COLOUR
        )
    colour_arr = np.array(colours) if colours else np.zeros((0, 3))
    end_joints = np.array(list(ends), dtype=np.int64)
    end_offsets = np.array([ends[j] for j in end_joints]).reshape(-1, 3) * metres
    rest_len = np.linalg.norm(skel.offsets[children] * metres, axis=1)
    end_len = np.linalg.norm(end_offsets, axis=1)
    height = float(np.ptp(positions[0, :, 1])) or 1.0
    thickness = np.clip(0.08 * np.concatenate([rest_len, end_len]), 0.006, 0.025 * height)

    def mesh_at(frame: int) -> Mesh:
        p = positions[frame]
        tips = p[end_joints] + quaternion_apply(pose.rotations[frame, end_joints], end_offsets)
        starts = np.concatenate([p[parents], p[end_joints]])
        stops = np.concatenate([p[children], tips])
        keep = np.linalg.norm(stops - starts, axis=1) > 1e-6
        return bone_mesh(starts[keep], stops[keep], colour_arr[keep], thickness[keep])

    return Subject(
        motion.n_frames,
        motion.frame_time,
        mesh_at,
        positions[:, drawn],
        _facing(positions, skel),
        motion.name,
    )


def to_srgb(linear: NDArray[np.float32]) -> Image:
    """Linear RGB floats in [0, 1] to 8-bit sRGB."""
    x = np.clip(linear, 0.0, 1.0)
    srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return (srgb * 255.0 + 0.5).astype(np.uint8)


def render_frames(
    subject: Subject,
    size: tuple[int, int],
    frames: list[int] | None = None,
    *,
    supersample: int = 1,
    shadow_map_size: int = 1024,
    on_frame: Callable[[int], None] | None = None,
) -> Iterator[Image]:
    """Draw frames of a subject.

    Parameters
    ----------
    subject : Subject
    size : (width, height), pixels
    frames : list of int, optional
        Default: every frame.
    supersample : int
        Anti-aliasing factor (1 = none).
    shadow_map_size : int, pixels
    on_frame : callable, optional
        Called with the frame index after each frame (for progress bars).

    Yields
    ------
    ndarray, shape (height, width, 3), uint8 sRGB
    """
    frames = list(range(subject.n_frames)) if frames is None else frames
    anchors = subject.anchors
    centres = 0.5 * (anchors.min(axis=1) + anchors.max(axis=1))
    window = max(1, round(1.0 / subject.frame_time))
    track = smooth_track(centres, window)
    radius = float(np.max(np.linalg.norm(anchors - track[:, None, :], axis=2)))
    floor = float(anchors[..., 1].min())
    # Joints do not bound the skin (a robot's big head hangs on a short neck): measure the
    # mesh itself in a few frames too.
    for k in np.unique(np.linspace(0, subject.n_frames - 1, 5).astype(int)):
        vertices = subject.mesh_at(int(k)).positions
        radius = max(radius, float(np.max(np.linalg.norm(vertices - track[k], axis=1))))
        floor = min(floor, float(vertices[:, 1].min()))
    radius = max(radius * 1.02, 0.2)
    cams = framing_cameras(track[frames], radius, size, subject.facing)
    lighting = default_lighting(shadow_map_size)
    span = anchors[..., [0, 2]]
    mid = 0.5 * (span.min(axis=(0, 1)) + span.max(axis=(0, 1)))
    half = 0.5 * float(np.max(span.max(axis=(0, 1)) - span.min(axis=(0, 1)))) + 2.5 * radius
    for cam, frame in zip(cams, frames, strict=True):
        body = subject.mesh_at(frame)
        low = min(floor, float(body.positions[:, 1].min()))
        ground = ground_mesh(np.array([mid[0], 0.0, mid[1]]), half, low - 0.002)
        image, _ = render(
            merge_meshes([ground, body]),
            cam,
            lighting,
            texture=subject.texture,
            supersample=supersample,
        )
        if on_frame is not None:
            on_frame(frame)
        yield to_srgb(image)


def contact_sheet(
    subject: Subject,
    n_frames: int = 8,
    tile: tuple[int, int] = (240, 240),
    columns: int = 4,
    title: str | None = None,
) -> Image:
    """Evenly spaced frames of a subject on one image, each labelled with its frame number.

    Returns
    -------
    ndarray, shape (rows * tile_h + title_h, columns * tile_w, 3), uint8 sRGB
    """
    count = max(1, min(n_frames, subject.n_frames))
    frames = [round(f) for f in np.linspace(0, subject.n_frames - 1, count)]
    tiles = list(render_frames(subject, tile, frames))
    rows = (len(tiles) + columns - 1) // columns
    tw, th = tile
    bar = 28 if title else 0
    sheet = np.full((rows * th + bar, columns * tw, 3), 255, dtype=np.uint8)
    for k, (img, frame) in enumerate(zip(tiles, frames, strict=True)):
        r, c = divmod(k, columns)
        y0 = bar + r * th
        sheet[y0 : y0 + th, c * tw : (c + 1) * tw] = img
        label = f"{frame} ({frame * subject.frame_time:.2f}s)"
        cv2.putText(
            sheet,
            label,
            (c * tw + 6, y0 + 18),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.45,
            (20, 20, 20),
            1,
            cv2.LINE_AA,
        )
    if title:
        cv2.putText(sheet, title, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
    return sheet


def write_image(path: str | Path, image: Image) -> None:
    """Write an RGB image (PNG, JPEG...) atomically."""
    path = Path(path)
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), image[:, :, ::-1]):
            raise RenderError(f"could not write an image with suffix {path.suffix!r}", path=path)


def write_preview(
    path: str | Path,
    subject: Subject,
    size: tuple[int, int] = (640, 480),
    *,
    fps: float | None = None,
    sheet: int = 0,
    on_frame: Callable[[int], None] | None = None,
) -> int:
    """Render a subject to ``.png`` (middle frame, or a contact sheet), ``.gif`` or ``.mp4``.

    Parameters
    ----------
    path : str or Path
    subject : Subject
    size : (width, height), pixels
        Frame size (for a contact sheet: the size of each tile).
    fps : float, optional
        Output frame rate for GIF/MP4 (frames are dropped or repeated to reach it); default
        the subject's own rate, at most 30.
    sheet : int
        For ``.png``: draw this many frames as a contact sheet (0 = one frame).
    on_frame : callable, optional
        Progress callback, called with each rendered frame's index.

    Returns
    -------
    int
        The number of frames rendered.

    Raises
    ------
    RenderError
        For an unknown suffix.
    """
    import imageio.v2 as imageio

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in OUTPUT_SUFFIXES:
        raise RenderError(
            f"expected an output ending in {', '.join(OUTPUT_SUFFIXES)}, got {path.name!r}",
            path=path,
            token=path.suffix,
        )
    if suffix == ".png":
        if sheet > 0:
            columns = min(4, sheet)
            write_image(path, contact_sheet(subject, sheet, size, columns, subject.name))
            return min(sheet, subject.n_frames)
        frame = subject.n_frames // 2
        write_image(path, next(render_frames(subject, size, [frame], supersample=2)))
        return 1
    rate = min(30.0, subject_fps(subject)) if fps is None else float(fps)
    if not rate > 0:
        raise RenderError(f"--fps must be positive, got {rate}", path=path, token="fps")
    n_out = max(1, int(np.floor((subject.n_frames - 1) * subject.frame_time * rate + 1e-9)) + 1)
    frames = [min(subject.n_frames - 1, round(k / rate / subject.frame_time)) for k in range(n_out)]
    images = render_frames(subject, size, frames, on_frame=on_frame)
    with atomic_path(path) as tmp:
        writer: Any
        if suffix == ".gif":
            writer = imageio.get_writer(tmp, mode="I", duration=1000.0 / rate, loop=0)
        else:
            writer = imageio.get_writer(
                tmp,
                fps=rate,
                codec="libx264",
                macro_block_size=2,
                quality=7,
                ffmpeg_log_level="error",
            )
        with writer:
            for img in images:
                writer.append_data(img)
    return n_out


def subject_fps(subject: Subject) -> float:
    """Return the subject's frame rate, frames per second."""
    return 1.0 / subject.frame_time
