"""Cross-check of the ASF/AMC reader against CMU trial 01_01 as converted to BVH.

``cmu/asfamc/01.asf`` + ``01_01.amc`` are CMU's originals; ``cmu/bvh/01_01.bvh`` is
B. Hahne's BVH conversion of the same capture. Everything needed to compare them is
found from the data here, not assumed:

- Joint names: both skeletons list their 31 joints in the same depth-first order with
  the same parent array, and each BVH OFFSET equals the ASF vector
  (``direction * length``) of the parent bone, so BVH joint ``j`` is the *start* of
  ASF bone ``j`` (``LeftUpLeg`` -> ``lfemur``, ``Neck`` -> ``lowerneck``, ...).
- Rest-pose difference: three ASF bones have no counterpart in the BVH offsets
  (their children sit at OFFSET 0): ``thorax`` (2.065 units, about 11.7 cm) and the
  two ``wrist`` bones. Joints beyond them are displaced by those bones in the BVH;
  the ASF with the three lengths set to zero is the BVH's skeleton.
- Frame alignment: the BVH's first frame is an extra reference pose; BVH frame
  ``f + 1`` is AMC frame ``f`` (the only offset that makes the legs agree).
- Axes and units: a similarity fit between the two gives scale 1 and the identity
  rotation, so both are in the same axes and the same CMU length unit; each reader's
  ``metres_per_unit`` (ASF: ``0.0254 / 0.45``) then gives metres.

Tolerance. The BVH prints root positions with 4 decimals (rounding <= 0.87e-4 units),
angles with 4 decimals of a degree (<= 0.5e-4 deg each, i.e. <= 2.6e-6 rad of
accumulated rotation over a chain of 9 joints at 4 sigma, times a reach of 20 units =
2e-4 units) and offsets with 5 decimals (<= 0.8e-4 units over 9 bones): positions may
differ by up to 4e-4 units (23 micrometres), orientations by 9 x sqrt(3) x 0.5e-4 deg
< 1e-3 deg. Measured (``pytest tests/test_asfamc_vs_bvh.py -s`` prints it): position
error median 3.0e-5, 99th percentile 6.8e-5, max 9.2e-5 units (max 5.2 micrometres);
orientation error max 3.3e-4 deg.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from puppetcap.formats.asfamc import Amc, Asf, read_amc, read_asf
from puppetcap.formats.asfamc_motion import amc_to_motion
from puppetcap.formats.bvh import load_bvh
from puppetcap.skeleton import Motion, end_site_positions, forward_kinematics
from puppetcap.skeleton.rotations import (
    quaternion_angle,
    quaternion_conjugate,
    quaternion_from_euler,
    quaternion_multiply,
)

#: The mapping the data gives (checked, not assumed, below): BVH joint -> ASF bone.
EXPECTED_MAPPING = {
    "Hips": "root",
    "LHipJoint": "lhipjoint",
    "LeftUpLeg": "lfemur",
    "LeftLeg": "ltibia",
    "LeftFoot": "lfoot",
    "LeftToeBase": "ltoes",
    "RHipJoint": "rhipjoint",
    "RightUpLeg": "rfemur",
    "RightLeg": "rtibia",
    "RightFoot": "rfoot",
    "RightToeBase": "rtoes",
    "LowerBack": "lowerback",
    "Spine": "upperback",
    "Spine1": "thorax",
    "Neck": "lowerneck",
    "Neck1": "upperneck",
    "Head": "head",
    "LeftShoulder": "lclavicle",
    "LeftArm": "lhumerus",
    "LeftForeArm": "lradius",
    "LeftHand": "lwrist",
    "LeftFingerBase": "lhand",
    "LeftHandIndex1": "lfingers",
    "LThumb": "lthumb",
    "RightShoulder": "rclavicle",
    "RightArm": "rhumerus",
    "RightForeArm": "rradius",
    "RightHand": "rwrist",
    "RightFingerBase": "rhand",
    "RightHandIndex1": "rfingers",
    "RThumb": "rthumb",
}

#: BVH OFFSETs are printed with 5 decimals.
OFFSET_TOLERANCE = 1e-5
#: Largest position difference the BVH's printed precision allows (module docstring).
POSITION_TOLERANCE = 4e-4
#: Largest orientation difference, degrees.
ROTATION_TOLERANCE_DEG = 1e-3


@dataclasses.dataclass
class Pair:
    asf: Asf
    amc: Amc
    bvh: Motion


@pytest.fixture(scope="module")
def pair(data_dir: Path) -> Pair:
    asf = read_asf(data_dir / "cmu" / "asfamc" / "01.asf")
    amc = read_amc(data_dir / "cmu" / "asfamc" / "01_01.amc", asf)
    bvh = load_bvh(data_dir / "cmu" / "bvh" / "01_01.bvh")
    return Pair(asf, amc, bvh)


def _mapping(pair: Pair) -> dict[str, str]:
    """BVH joint -> ASF joint from topology (same parent array in the same order)."""
    asf_skeleton = amc_to_motion(pair.asf, pair.amc).skeleton
    np.testing.assert_array_equal(pair.bvh.skeleton.parents, asf_skeleton.parents)
    return dict(zip(pair.bvh.skeleton.names, asf_skeleton.names, strict=True))


def _dropped_bones(pair: Pair) -> set[str]:
    """ASF bones whose vector is missing from the BVH offsets (children at OFFSET 0)."""
    parent_of = pair.asf.parent_of
    dropped = set()
    for j, asf_name in enumerate(_mapping(pair).values()):
        if j == 0 or parent_of[asf_name] == "root":
            continue
        parent_vector = pair.asf.bones[parent_of[asf_name]].vector
        offset = pair.bvh.skeleton.offsets[j]
        if np.abs(offset - parent_vector).max() > OFFSET_TOLERANCE:
            assert np.all(offset == 0), f"{asf_name}: offset {offset} is neither 0 nor the bone"
            dropped.add(parent_of[asf_name])
    return dropped


def _bvh_skeleton_asf(pair: Pair) -> Asf:
    """The ASF with the bones the BVH leaves out shortened to length 0."""
    bones = dict(pair.asf.bones)
    for name in _dropped_bones(pair):
        bones[name] = dataclasses.replace(bones[name], length=0.0)
    return dataclasses.replace(pair.asf, bones=bones)


def _exact_joints(pair: Pair) -> list[int]:
    """Joints with no dropped bone between them and the root."""
    names = _mapping(pair).values()
    parent_of = pair.asf.parent_of
    dropped = _dropped_bones(pair)
    exact = []
    for j, name in enumerate(names):
        chain = []
        while name != "root":
            name = parent_of[name]
            chain.append(name)
        if not dropped & set(chain):
            exact.append(j)
    return exact


def test_joint_mapping_comes_from_topology_and_rest_offsets(pair: Pair) -> None:
    mapping = _mapping(pair)
    assert mapping == EXPECTED_MAPPING
    assert _dropped_bones(pair) == {"thorax", "lwrist", "rwrist"}
    # Every other BVH offset is the ASF parent bone's vector; the dropped bones' children
    # sit at OFFSET 0; the root's children start at the root in both.
    parent_of = pair.asf.parent_of
    dropped = _dropped_bones(pair)
    for j, name in enumerate(mapping.values()):
        if j == 0:
            continue
        parent = parent_of[name]
        offset = pair.bvh.skeleton.offsets[j]
        if parent == "root" or parent in dropped:
            np.testing.assert_array_equal(offset, 0.0)
        else:
            vector = pair.asf.bones[parent].vector
            np.testing.assert_allclose(offset, vector, atol=OFFSET_TOLERANCE)
            assert np.linalg.norm(vector) > 0.5
    # The BVH end sites are the ASF leaf bones' vectors.
    bvh_skeleton = pair.bvh.skeleton
    names = list(mapping.values())
    for j, end in bvh_skeleton.end_sites.items():
        np.testing.assert_allclose(end, pair.asf.bones[names[j]].vector, atol=OFFSET_TOLERANCE)


def test_bvh_frame_f_plus_1_is_amc_frame_f(pair: Pair) -> None:
    asf_positions = forward_kinematics(amc_to_motion(pair.asf, pair.amc)).positions
    bvh_positions = forward_kinematics(pair.bvh).positions
    exact = _exact_joints(pair)
    assert len(exact) == 14
    median_error = {}
    for shift in range(4):
        n = min(pair.amc.n_frames, pair.bvh.n_frames - shift)
        diff = bvh_positions[shift : shift + n, exact] - asf_positions[:n, exact]
        median_error[shift] = float(np.median(np.linalg.norm(diff, axis=-1)))
    best = min(median_error, key=median_error.__getitem__)
    assert best == 1
    assert pair.bvh.n_frames == pair.amc.n_frames + 1
    others = [e for shift, e in median_error.items() if shift != best]
    assert median_error[best] * 100 < min(others)


def _similarity(source: np.ndarray, target: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares ``target ~ scale * rotation @ source + translation`` (Umeyama)."""
    mu_s, mu_t = source.mean(axis=0), target.mean(axis=0)
    s, t = source - mu_s, target - mu_t
    u, sigma, vt = np.linalg.svd(t.T @ s / len(s))
    d = np.ones(3)
    d[2] = np.sign(np.linalg.det(u @ vt))
    rotation = u @ np.diag(d) @ vt
    scale = float((sigma * d).sum() / (s**2).sum(axis=1).mean())
    return scale, rotation, mu_t - scale * rotation @ mu_s


def test_no_axis_or_scale_difference(pair: Pair) -> None:
    asf_motion = amc_to_motion(pair.asf, pair.amc)
    exact = _exact_joints(pair)
    source = forward_kinematics(asf_motion).positions[:, exact].reshape(-1, 3)
    target = forward_kinematics(pair.bvh).positions[1:, exact].reshape(-1, 3)
    scale, rotation, translation = _similarity(source, target)
    assert abs(scale - 1.0) < 1e-6
    angle = np.arccos(np.clip((np.trace(rotation) - 1) / 2, -1, 1))
    assert angle < 1e-6
    assert np.abs(translation).max() < 1e-4
    assert asf_motion.skeleton.metres_per_unit == pytest.approx(0.0254 / 0.45, rel=1e-12)
    assert pair.bvh.skeleton.metres_per_unit == pytest.approx(
        asf_motion.skeleton.metres_per_unit, rel=1e-9
    )


def test_world_positions_agree_to_the_bvh_precision(pair: Pair) -> None:
    asf_motion = amc_to_motion(_bvh_skeleton_asf(pair), pair.amc)
    asf_pose = forward_kinematics(asf_motion)
    bvh_motion = pair.bvh.slice_frames(1)
    bvh_pose = forward_kinematics(bvh_motion)
    error = np.linalg.norm(asf_pose.positions - bvh_pose.positions, axis=-1)
    asf_ends = end_site_positions(asf_motion, asf_pose)
    bvh_ends = end_site_positions(bvh_motion, bvh_pose)
    assert asf_ends.keys() == bvh_ends.keys()
    end_error = np.stack([np.linalg.norm(asf_ends[j] - bvh_ends[j], axis=-1) for j in asf_ends])
    metres = asf_motion.skeleton.metres_per_unit
    print(
        f"\n01_01 ASF/AMC vs BVH, {error.shape[0]} frames x {error.shape[1]} joints: "
        f"position error median {np.median(error):.2e}, p99 {np.percentile(error, 99):.2e}, "
        f"max {error.max():.2e} units (max {error.max() * metres * 1e6:.1f} um); "
        f"end sites max {end_error.max():.2e} units"
    )
    assert error.max() < POSITION_TOLERANCE
    assert end_error.max() < POSITION_TOLERANCE
    # The motion is real: joints travel far more than the tolerance.
    assert np.ptp(asf_pose.positions[:, 0], axis=0).max() > 10.0


def test_world_orientations_agree_to_the_bvh_precision(pair: Pair) -> None:
    asf_pose = forward_kinematics(amc_to_motion(pair.asf, pair.amc))
    bvh_pose = forward_kinematics(pair.bvh.slice_frames(1))
    # BVH joints are world-aligned at rest; ASF joints carry their axis frame C_j, so the
    # BVH's world rotation is the ASF's G_j @ C_j^-1.
    names = pair.asf.joint_names
    assert pair.asf.root.axis == "XYZ"
    assert {b.axis_order for b in pair.asf.bones.values()} == {"XYZ"}
    # axis "ax ay az XYZ" is Rz(az) @ Ry(ay) @ Rx(ax): puppetcap order "ZYX", angles reversed.
    axis_frames = np.array(
        [quaternion_from_euler(pair.asf.root.orientation[::-1], "ZYX")]
        + [quaternion_from_euler(pair.asf.bones[n].axis[::-1], "ZYX") for n in names[1:]]
    )
    from_rest = quaternion_multiply(asf_pose.rotations, quaternion_conjugate(axis_frames)[None])
    error_deg = np.rad2deg(quaternion_angle(from_rest, bvh_pose.rotations))
    print(
        f"\n01_01 orientation error: median {np.median(error_deg):.1e}, "
        f"max {error_deg.max():.1e} deg"
    )
    assert error_deg.max() < ROTATION_TOLERANCE_DEG


def test_unchanged_asf_differs_exactly_by_the_thorax_above_it(pair: Pair) -> None:
    asf_positions = forward_kinematics(amc_to_motion(pair.asf, pair.amc)).positions
    bvh_positions = forward_kinematics(pair.bvh).positions[1:]
    names = pair.asf.joint_names
    thorax = pair.asf.bones["thorax"].length
    for name in ("lowerneck", "upperneck", "head", "lclavicle", "rhumerus", "lradius", "rwrist"):
        j = names.index(name)
        gap = np.linalg.norm(asf_positions[:, j] - bvh_positions[:, j], axis=-1)
        np.testing.assert_allclose(gap, thorax, atol=POSITION_TOLERANCE)
