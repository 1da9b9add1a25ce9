"""Exports opened by the real clients: Blender (bpy) and three.js (GLTFLoader in Chromium).

Each shared character gets a CMU kick (10_01 at 30 frames/s) through ``puppetcap
retarget`` as GLB, BVH and FBX (the FBX written by Blender's exporter, the ``fbx``
extra), and one GLB with ``--keep-animations``. Then:

- Blender imports every file with its default importer options (one ``bpy`` process,
  ``blender_probe.py``): one armature with the model's bone count, the retargeted motion
  as the active action, its frame range, and the world position of five bones at four
  frames, against puppetcap's own forward kinematics of the retargeted motion;
- three.js loads every GLB in headless Chromium (``threejs/probe.js``, bundled locally):
  the first clip is the motion (name, duration), the file opens at the motion's first
  frame, and the bones are where puppetcap puts them at two times of the clip.

Tolerance: 1 mm in the model's metres [measured: at most 0.0X mm, float32 storage and
Blender's matrix round trips]. Frames: glTF keys land on Blender frame ``k`` (importer:
time x scene rate), BVH and FBX on ``k + 1`` (both importers start at frame 1).
"""

from __future__ import annotations

import json
import struct
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from puppetcap.cli import main
from puppetcap.retarget.core import retarget
from puppetcap.retarget.fbx import find_bpy_python
from puppetcap.retarget.sources import frame_range_ok, load_source_motion, load_target
from puppetcap.skeleton.kinematics import forward_kinematics, resample

HERE = Path(__file__).resolve().parent
MODELS = ("RobotExpressive", "Xbot", "Michelle", "mannequin")
CLIP = "cmu/bvh/10_01.bvh"
FPS = 30.0
#: Canonical joints whose world positions are compared.
CHECKED = ("hips", "head", "left_lower_arm", "right_lower_leg", "right_foot")
TOLERANCE_M = 1e-3
#: First Blender frame of an imported action, per importer.
FIRST_FRAME = {"gltf": 0.0, "bvh": 1.0, "fbx": 1.0}
#: What each check measured, for the summary printed at the end (``pytest -s``).
MEASURED: dict[tuple[str, str], dict] = {}


@dataclass
class Export:
    """One character's exports and what puppetcap says they hold."""

    model: str
    files: dict[str, Path]
    name: str
    n_frames: int
    bone_names: list[str]
    nodes: list[int]
    n_bones: int
    n_model_clips: int
    metres_per_unit: float
    #: World positions (metres, glTF axes) of the checked bones, shape (n_frames, 5, 3).
    world: np.ndarray

    def frames(self) -> list[int]:
        n = self.n_frames
        return [0, n // 3, (2 * n) // 3, n - 1]


def target_argument(data_dir: Path, model: str) -> Path:
    """What ``retarget --to`` gets for a model: a shared character's file, or the built-in one."""
    if model == "mannequin":
        return Path("mannequin")
    return data_dir / "models" / f"{model}.glb"


def yup_from_blender(p: list[float]) -> np.ndarray:
    """A Blender world point (Z up) in glTF/BVH axes (Y up): the importers' default axes."""
    x, y, z = p
    return np.array([x, z, -y])


@pytest.fixture(scope="module")
def exports(data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Export]:
    out = tmp_path_factory.mktemp("interop")
    source_path = data_dir / CLIP
    built = {}
    for model in MODELS:
        model_path = target_argument(data_dir, model)
        files = {
            "glb": out / f"{model}-kick.glb",
            "bvh": out / f"{model}-kick.bvh",
            "fbx": out / f"{model}-kick.fbx",
            "keep": out / f"{model}-kick-keep.glb",
        }
        for kind, path in files.items():
            extra = ["--keep-animations"] if kind == "keep" else []
            args = ["retarget", str(source_path), "--to", str(model_path), "-o", str(path)]
            assert main([*args, "--fps", str(FPS), *extra]) == 0, (model, kind)
        # The same motion, in this process: what puppetcap's own kinematics say.
        target = load_target(model_path)
        source = resample(frame_range_ok(load_source_motion(str(source_path))), FPS)
        result = retarget(source, target.skeleton)
        joints = [result.target_map[c] for c in CHECKED]
        skel = target.skeleton
        assert target.rig is not None and target.doc is not None
        positions = forward_kinematics(result.motion).positions[:, joints] * skel.metres_per_unit
        built[model] = Export(
            model=model,
            files=files,
            name=result.motion.name,
            n_frames=result.motion.n_frames,
            bone_names=[skel.names[j] for j in joints],
            nodes=[target.rig.joint_nodes[j] for j in joints],
            n_bones=skel.n_joints,
            n_model_clips=len(target.doc.gltf.get("animations", [])),
            metres_per_unit=skel.metres_per_unit,
            world=positions,
        )
    return built


@pytest.fixture(scope="module")
def blender(exports: dict[str, Export], tmp_path_factory: pytest.TempPathFactory) -> dict:
    """Every export imported into Blender, in one bpy process."""
    python = find_bpy_python()
    assert python is not None, "bpy is missing: make install sets up .venv/bpy"
    spec = []
    for exp in exports.values():
        for kind, path in exp.files.items():
            spec.append(
                {
                    "file": str(path),
                    "kind": {"glb": "gltf", "keep": "gltf"}.get(kind, kind),
                    "fps": FPS,
                    "bones": exp.bone_names,
                    "frames": exp.frames(),
                }
            )
    work = tmp_path_factory.mktemp("blender")
    (work / "spec.json").write_text(json.dumps(spec))
    done = subprocess.run(
        [
            str(python),
            str(HERE / "blender_probe.py"),
            str(work / "spec.json"),
            str(work / "o.json"),
        ],
        capture_output=True,
        text=True,
        timeout=900,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    report: dict = json.loads((work / "o.json").read_text())
    return report


@pytest.fixture(scope="module")
def threejs(exports: dict[str, Export]) -> dict:
    """Every GLB export loaded by three.js's GLTFLoader in headless Chromium."""
    from playwright.sync_api import sync_playwright

    bundle = HERE / "threejs" / "dist" / "probe.js"
    assert bundle.is_file(), "the three.js bundle is missing: make install builds it"
    served = {"/probe.js": (bundle.read_bytes(), "text/javascript")}
    served["/index.html"] = (b'<!doctype html><script src="probe.js"></script>', "text/html")
    for exp in exports.values():
        for kind in ("glb", "keep"):
            served[f"/{exp.files[kind].name}"] = (exp.files[kind].read_bytes(), "model/gltf-binary")

    def serve(route) -> None:
        path = "/" + route.request.url.split("://", 1)[1].split("/", 1)[1]
        body, kind = served.get(path, (b"", "text/plain"))
        route.fulfill(status=200 if path in served else 404, body=body, content_type=kind)

    out = {}
    errors: list[str] = []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path="/usr/bin/chromium")
        page = browser.new_page()
        page.on("pageerror", lambda exc: errors.append(str(exc)))
        page.route("http://interop.test/**", serve)
        page.goto("http://interop.test/index.html")
        for exp in exports.values():
            frames = exp.frames()[1:3]
            times = [k / FPS for k in frames]
            for kind in ("glb", "keep"):
                out[str(exp.files[kind])] = page.evaluate(
                    "([url, nodes, times]) => window.puppetcapProbe(url, nodes, times)",
                    [f"http://interop.test/{exp.files[kind].name}", exp.nodes, times],
                )
        browser.close()
    assert not errors, errors
    return out


def _check_positions(exp: Export, report: dict, kind: str) -> float:
    """Largest distance (metres) between Blender's bones and puppetcap's at the frames."""
    scale = exp.metres_per_unit if kind == "bvh" else 1.0
    worst = 0.0
    for k, frame in zip(exp.frames(), report["positions"], strict=True):
        assert set(frame) == set(exp.bone_names), (exp.model, kind, sorted(frame))
        for b, bone in enumerate(exp.bone_names):
            got = yup_from_blender(frame[bone]) * scale
            worst = max(worst, float(np.linalg.norm(got - exp.world[k, b])))
    return worst


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("kind", ["glb", "keep", "bvh", "fbx"])
def test_blender_imports_the_motion(exports, blender, model: str, kind: str) -> None:
    exp = exports[model]
    report = blender[str(exp.files[kind])]
    assert "error" not in report, report.get("error")
    assert len(report["armatures"]) == 1, report["armatures"]
    assert report["bones"] == exp.n_bones
    if kind == "fbx":
        # Blender's FBX take is ARMATURE|ACTION; its importer prefixes the object again,
        # and makes one action per animated object of the take (shape keys: Key|...).
        assert report["active_action"] == f"{report['armatures'][0]}|{exp.name}" or report[
            "active_action"
        ].endswith(f"|{report['armatures'][0]}|{exp.name}"), report["active_action"]
        assert all(a.endswith(f"|{exp.name}") for a in report["actions"]), report["actions"]
    elif kind == "bvh":
        assert report["active_action"] == exp.files["bvh"].stem
    else:
        assert report["active_action"] == exp.name, report["actions"]
        expected_clips = 1 + (exp.n_model_clips if kind == "keep" else 0)
        assert len(report["actions"]) == expected_clips
    first = FIRST_FRAME["gltf" if kind == "keep" else kind.replace("glb", "gltf")]
    np.testing.assert_allclose(report["frame_range"], [first, first + exp.n_frames - 1])
    worst = _check_positions(exp, report, kind)
    MEASURED[(model, f"blender-{kind}")] = {
        "worst_mm": worst * 1e3,
        "active": report["active_action"],
        "clips": len(report["actions"]),
        "blender": report["blender"],
    }
    assert worst < TOLERANCE_M, (model, kind, worst)


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("kind", ["glb", "keep"])
def test_threejs_plays_the_motion_first(exports, threejs, model: str, kind: str) -> None:
    exp = exports[model]
    report = threejs[str(exp.files[kind])]
    clips = report["clips"]
    assert clips[0]["name"] == exp.name
    assert clips[0]["duration"] == pytest.approx((exp.n_frames - 1) / FPS, abs=1e-4)
    assert len(clips) == 1 + (exp.n_model_clips if kind == "keep" else 0)
    assert report["bones"] >= exp.n_bones and report["skinnedMeshes"] >= 1
    opened = np.asarray(report["opened"], dtype=float)
    worst_open = float(np.linalg.norm(opened - exp.world[0], axis=1).max())
    worst = 0.0
    for k, sampled in zip(exp.frames()[1:3], report["sampled"], strict=True):
        got = np.asarray(sampled, dtype=float)
        worst = max(worst, float(np.linalg.norm(got - exp.world[k], axis=1).max()))
    MEASURED[(model, f"threejs-{kind}")] = {
        "worst_mm": worst * 1e3,
        "open_mm": worst_open * 1e3,
        "first": clips[0]["name"],
        "clips": len(clips),
        "three": report["revision"],
    }
    assert worst_open < TOLERANCE_M, (model, kind, worst_open)
    assert worst < TOLERANCE_M, (model, kind, worst)


#: FBX time unit: ticks per second.
FBX_TICKS = 46186158000


def fbx_property(data: bytes, name: str) -> list[float]:
    """Every value of a number property ``P: "NAME", type, label, flags, value`` in a binary FBX."""
    key = b"S" + struct.pack("<I", len(name)) + name.encode()
    values = []
    at = data.find(key)
    while at >= 0:
        pos = at + len(key)
        for _ in range(3):  # the type, label and flags strings
            assert data[pos : pos + 1] == b"S"
            pos += 5 + struct.unpack_from("<I", data, pos + 1)[0]
        code = data[pos : pos + 1].decode()
        values.append(struct.unpack_from({"D": "<d", "I": "<i", "L": "<q"}[code], data, pos + 1)[0])
        at = data.find(key, at + 1)
    return values


@pytest.mark.parametrize("model", MODELS)
def test_fbx_declares_what_unity_unreal_and_maya_read(exports, model: str) -> None:
    """Y up, -Z forward (Maya's Y-up axis system), 1 unit = 100 cm, the motion's rate."""
    exp = exports[model]
    data = exp.files["fbx"].read_bytes()
    assert data.startswith(b"Kaydara FBX Binary")
    assert fbx_property(data, "UpAxis") == [1] and fbx_property(data, "UpAxisSign") == [1]
    assert fbx_property(data, "FrontAxis") == [2] and fbx_property(data, "FrontAxisSign") == [1]
    assert fbx_property(data, "CoordAxis") == [0] and fbx_property(data, "CoordAxisSign") == [1]
    assert fbx_property(data, "UnitScaleFactor") == [100.0]
    assert fbx_property(data, "CustomFrameRate") == [FPS]
    # One take, from frame 0 to the last (FBX time in ticks).
    stop = fbx_property(data, "ReferenceStop")[-1] / FBX_TICKS * FPS
    assert stop == pytest.approx(exp.n_frames - 1, abs=1e-6)
    assert data.count(f"{exp.name}".encode()) >= 1


def test_summary(exports) -> None:
    """Print the table of the issue, redone (run with ``-s``); every row was measured."""
    assert len(MEASURED) == len(MODELS) * 6, sorted(MEASURED)
    print(
        "\n| file | Blender's active action on import | where the retargeted clip is (three.js) |"
    )
    print("|---|---|---|")
    for model in MODELS:
        for kind, label in (("glb", ".glb"), ("keep", ".glb --keep-animations")):
            b = MEASURED[(model, f"blender-{kind}")]
            t = MEASURED[(model, f"threejs-{kind}")]
            print(f"| {model}{label} | `{b['active']}` | 1st of {t['clips']} |")
        for kind in ("bvh", "fbx"):
            print(f"| {model}.{kind} | `{MEASURED[(model, f'blender-{kind}')]['active']}` | |")
    print("\nlargest bone distance to puppetcap's kinematics (mm), 5 bones:")
    for model in MODELS:
        row = [f"{model}:"]
        for key in ("blender-glb", "blender-keep", "blender-bvh", "blender-fbx"):
            row.append(f"{key} {MEASURED[(model, key)]['worst_mm']:.4f}")
        for key in ("threejs-glb", "threejs-keep"):
            m = MEASURED[(model, key)]
            row.append(f"{key} {m['worst_mm']:.4f} (opened {m['open_mm']:.4f})")
        print("  " + ", ".join(row))
    blender = MEASURED[(MODELS[0], "blender-glb")]["blender"]
    print(f"Blender {blender}, three.js r{MEASURED[(MODELS[0], 'threejs-glb')]['three']}")
