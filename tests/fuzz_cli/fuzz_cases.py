"""The table of bad inputs: for every command, inputs generated from the real shared files.

Kinds (the table's columns):

``byte mutation``
    truncations, flipped and inserted bytes, random bytes of the input's size;
``encoding``
    UTF-16, Latin-1, a stray 0xff, NUL bytes, a byte-order mark;
``count``
    zero and huge counts written into the file (frames, fps, times, sizes);
``numeric extreme``
    every numeric option at 0, negative, NaN, inf, huge, not a number;
``wrong kind``
    a file of another format under the expected name or extension, a wrong output
    extension, an unknown name;
``folder for file``
    a folder where a file is expected (input or output), a file where a folder is;
``read-only target``
    outputs into a read-only file system (``/proc``), under a file, over a read-only file;
``signal``
    SIGTERM or SIGINT in the middle of a run;
``listed``
    the cases of issue 14, each as reported.
"""

from __future__ import annotations

import json
import os
import signal
import stat
from collections.abc import Callable
from pathlib import Path

import numpy as np
from fuzz_runner import Case, Validator

#: A YAML "billion laughs": nine aliases nested seven deep (4.8 million strings).
_ALIAS_BOMB = b'a: &a ["x","x","x","x","x","x","x","x","x"]\n' + b"".join(
    f"{n}: &{n} [{','.join([f'*{p}'] * 9)}]\n".encode()
    for p, n in zip("abcdef", "bcdefg", strict=True)
)
NUMERIC_EXTREMES = ("0", "-1", "nan", "inf", "-inf", "1e308", "abc", "1e9")
INT_EXTREMES = ("0", "-1", "99999999999999999999", "1.5", "abc", "1000000")


# ----------------------------------------------------------------------- validators


def bvh_ok(name: str) -> Validator:
    def check(folder: Path) -> str | None:
        from puppetcap.formats.bvh import read_bvh

        try:
            bvh = read_bvh(folder / name)
        except Exception as exc:
            return f"{name}: {exc}"
        return None if bvh.n_frames >= 0 else f"{name}: no frames"

    return check


def image_ok(name: str) -> Validator:
    def check(folder: Path) -> str | None:
        import cv2

        image = cv2.imread(str(folder / name))
        return None if image is not None and image.size else f"{name}: not a readable image"

    return check


def frames_ok(name: str) -> Validator:
    def check(folder: Path) -> str | None:
        from puppetcap.video import read_frames

        try:
            n = sum(1 for _ in read_frames(folder / name))
        except Exception as exc:
            return f"{name}: {exc}"
        return None if n else f"{name}: no frames"

    return check


def json_ok(name: str) -> Validator:
    def check(folder: Path) -> str | None:
        try:
            json.loads((folder / name).read_text(encoding="utf-8"))
        except Exception as exc:
            return f"{name}: {exc}"
        return None

    return check


def track_ok(name: str) -> Validator:
    def check(folder: Path) -> str | None:
        from puppetcap.pose.trackfile import read_track

        try:
            read_track(folder / name)
        except Exception as exc:
            return f"{name}: {exc}"
        return None

    return check


def db_ok(name: str, at_least: int = 1) -> Validator:
    def check(folder: Path) -> str | None:
        from puppetcap.motiondb.storage import MotionDb

        try:
            db = MotionDb(folder / name)
        except Exception as exc:
            return f"{name}: {exc}"
        return None if len(db.records) >= at_least else f"{name}: {len(db.records)} motions"

    return check


def prefix_ok(name: str, prefix: bytes) -> Validator:
    def check(folder: Path) -> str | None:
        p = folder / name
        return None if p.is_file() and p.read_bytes().startswith(prefix) else f"{name}: bad"

    return check


def rig_ok(name: str) -> Validator:
    def check(folder: Path) -> str | None:
        from puppetcap.rig.model import load_rig

        try:
            load_rig(folder / name)
        except Exception as exc:
            return f"{name}: {exc}"
        return None

    return check


def camera_ok(name: str) -> Validator:
    def check(folder: Path) -> str | None:
        from puppetcap.capture.camera import load_camera

        try:
            load_camera(folder / name)
        except Exception as exc:
            return f"{name}: {exc}"
        return None

    return check


def glb_ok(name: str) -> Validator:
    def check(folder: Path) -> str | None:
        from puppetcap.formats.gltf import load_gltf_skeleton

        try:
            load_gltf_skeleton(folder / name)
        except Exception as exc:
            return f"{name}: {exc}"
        return None

    return check


def nothing(folder: Path) -> str | None:
    return None


# ----------------------------------------------------------------------- mutations


def byte_mutations(data: bytes, seed: int) -> list[tuple[str, bytes]]:
    """Truncations, a flipped byte, a deleted line and random bytes of ``data``."""
    rng = np.random.default_rng(seed)
    n = len(data)
    out = [
        ("empty", b""),
        ("truncated at a third", data[: n // 3]),
        ("truncated at two thirds", data[: 2 * n // 3]),
    ]
    flipped = bytearray(data)
    for pos in rng.integers(0, n, 3):
        flipped[pos] ^= 0x5A
    out.append(("three flipped bytes", bytes(flipped)))
    lines = data.split(b"\n")
    if len(lines) > 4:
        k = int(rng.integers(1, len(lines) - 1))
        out.append(("a line deleted", b"\n".join(lines[:k] + lines[k + 1 :])))
    out.append(
        ("random bytes", rng.integers(0, 256, min(max(n, 64), 4096), dtype=np.uint8).tobytes())
    )
    return out


def encoding_mutations(data: bytes) -> list[tuple[str, bytes]]:
    """The same content in wrong encodings, or with bytes no UTF-8 text has."""
    text = data.decode("utf-8", errors="replace")
    middle = len(data) // 2
    return [
        ("UTF-16", text.encode("utf-16")),
        ("a stray 0xff byte", data[:middle] + b"\xff" + data[middle:]),
        ("NUL bytes", data[:middle] + b"\x00\x00" + data[middle:]),
        ("Latin-1 accent", data[:middle] + "\u00e9".encode("latin-1") + data[middle:]),
        ("UTF-8 byte-order mark", b"\xef\xbb\xbf" + data),
    ]


def bvh_counts(data: bytes) -> list[tuple[str, bytes]]:
    """Zero, huge and negative counts in a BVH file."""
    text = data.decode("latin-1")
    lines = text.split("\n")
    motion = next(i for i, ln in enumerate(lines) if ln.strip().upper() == "MOTION")
    head = "\n".join(lines[: motion + 1])
    frame_time = lines[motion + 2]
    body = [ln for ln in lines[motion + 3 :] if ln.strip()]

    def with_(frames: str, ftime: str, rows: list[str]) -> bytes:
        return ("\n".join([head, f"Frames: {frames}", ftime, *rows]) + "\n").encode("latin-1")

    return [
        ("zero frames", with_("0", frame_time, [])),
        ("one frame", with_("1", frame_time, body[:1])),
        ("Frames: 10^12", with_("1000000000000", frame_time, body)),
        ("Frames: -5", with_("-5", frame_time, body)),
        ("frame time 1e-300", with_(str(len(body)), "Frame Time: 1e-300", body)),
        ("frame time 0", with_(str(len(body)), "Frame Time: 0", body)),
        ("frame time 1e300", with_(str(len(body)), "Frame Time: 1e300", body)),
        (
            "values 1e308",
            with_(str(len(body)), frame_time, [" ".join(["1e308"] * len(r.split())) for r in body]),
        ),
        (
            "values nan",
            with_(str(len(body)), frame_time, [" ".join(["nan"] * len(r.split())) for r in body]),
        ),
    ]


def track_counts(track: dict) -> list[tuple[str, bytes]]:
    """Zero and huge counts and times in a track file."""

    def dump(d: dict) -> bytes:
        return json.dumps(d).encode()

    out = []
    d = json.loads(json.dumps(track))
    d["frames"] = []
    out.append(("zero frames", dump(d)))
    d = json.loads(json.dumps(track))
    d["fps"] = 1e308
    out.append(("fps 1e308", dump(d)))
    d = json.loads(json.dumps(track))
    d["fps"] = 1e-300
    out.append(("fps 1e-300", dump(d)))
    d = json.loads(json.dumps(track))
    for k, f in enumerate(d["frames"]):
        f["t"] = k * 1e300
    out.append(("times 1e300 apart", dump(d)))
    d = json.loads(json.dumps(track))
    for k, f in enumerate(d["frames"]):
        f["t"] = 1e15 + k * 1e-3
    out.append(("times near 1e15", dump(d)))
    d = json.loads(json.dumps(track))
    d["frames"][0]["markers"][0]["id"] = 10**30
    out.append(("marker id 10^30", dump(d)))
    d = json.loads(json.dumps(track))
    d["frames"][0]["markers"][0]["translation"] = [1e308, 1e308, 1e308]
    out.append(("translation 1e308", dump(d)))
    d = json.loads(json.dumps(track))
    d["frames"] = d["frames"][:1]
    out.append(("one frame", dump(d)))
    d = json.loads(json.dumps(track))
    d["frames"][0]["markers"] = []
    for f in d["frames"]:
        f["markers"] = []
    out.append(("no markers", dump(d)))
    d = json.loads(json.dumps(track))
    d["rig"] = "no-such-rig"
    out.append(("unknown rig", dump(d)))
    d = json.loads(json.dumps(track))
    d["rig"] = "lamp-4"
    out.append(("another rig (lamp-4)", dump(d)))
    out.append(("nested 100000 deep", b"[" * 100000 + b"]" * 100000))
    return out


# ----------------------------------------------------------------------- the table


class Writer:
    """Writes mutated inputs into the fixtures folder, once each."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        folder.mkdir(parents=True, exist_ok=True)
        self.count = 0

    def write(self, name: str, data: bytes) -> str:
        self.count += 1
        path = self.folder / f"{self.count:03d}-{name}"
        path.write_bytes(data)
        return str(path)

    def folder_named(self, name: str) -> str:
        self.count += 1
        path = self.folder / f"{self.count:03d}-{name}"
        path.mkdir()
        return str(path)


def _earlier(name: str, source: Path) -> Callable[[Path], None]:
    def setup(folder: Path) -> None:
        target = folder / name
        if source.is_dir():
            import shutil

            shutil.copytree(source, target, symlinks=True)
        else:
            target.write_bytes(source.read_bytes())

    return setup


def _mkdir(name: str, files: tuple[str, ...] = ()) -> Callable[[Path], None]:
    def setup(folder: Path) -> None:
        (folder / name).mkdir()
        for f in files:
            (folder / name / f).write_bytes(b"stale")

    return setup


def _readonly_file(name: str, source: Path) -> Callable[[Path], None]:
    def setup(folder: Path) -> None:
        target = folder / name
        target.write_bytes(source.read_bytes())
        os.chmod(target, stat.S_IRUSR | stat.S_IRGRP)

    return setup


def _parent_is_file(folder: Path) -> None:
    (folder / "afile").write_text("x")


def _corrupt_db(kind: str, db: Path) -> Callable[[Path], None]:
    def setup(folder: Path) -> None:
        import shutil

        target = folder / "db"
        shutil.copytree(db, target, symlinks=True)
        gen = target / os.readlink(target / "current")
        rng = np.random.default_rng(7)
        if kind == "random frames":
            size = (gen / "frames.f32").stat().st_size
            (gen / "frames.f32").write_bytes(rng.integers(0, 256, size, dtype=np.uint8).tobytes())
        elif kind == "nan frames":
            size = (gen / "frames.f32").stat().st_size
            (gen / "frames.f32").write_bytes(np.full(size // 4, np.nan, np.float32).tobytes())
        elif kind == "truncated frames":
            data = (gen / "frames.f32").read_bytes()
            (gen / "frames.f32").write_bytes(data[: len(data) // 2])
        elif kind == "random meta":
            size = (gen / "meta.sqlite").stat().st_size
            (gen / "meta.sqlite").write_bytes(rng.integers(0, 256, size, dtype=np.uint8).tobytes())
        elif kind == "flipped meta byte":
            data = bytearray((gen / "meta.sqlite").read_bytes())
            data[len(data) - 200] ^= 0x01
            (gen / "meta.sqlite").write_bytes(bytes(data))
        elif kind == "no current link":
            (target / "current").unlink()
        elif kind == "dangling current":
            (target / "current").unlink()
            (target / "current").symlink_to("gen-999999")
        elif kind == "stale generation":
            number = int(gen.name.split("-")[1]) + 1
            (target / f"gen-{number:06d}").mkdir()
            (target / f"gen-{number:06d}" / "frames.f32").write_bytes(b"half")

    return setup


def build_cases(fx: dict[str, Path], mut: Path) -> list[Case]:
    """Every case of the harness (see the module docstring)."""
    w = Writer(mut)
    cases: list[Case] = []
    add = cases.append
    bvh_bytes = fx["bvh"].read_bytes()
    track_bytes = fx["track"].read_bytes()
    track = json.loads(track_bytes)
    db = str(fx["db"])

    # mutated inputs, shared by the commands that read them
    bad_bvh: list[tuple[str, str, str]] = []  # (kind, label, path)
    for label, data in byte_mutations(bvh_bytes, 1):
        bad_bvh.append(("byte mutation", label, w.write("m.bvh", data)))
    for label, data in encoding_mutations(bvh_bytes):
        bad_bvh.append(("encoding", label, w.write("e.bvh", data)))
    for label, data in bvh_counts(bvh_bytes):
        bad_bvh.append(("count", label, w.write("c.bvh", data)))
    bad_bvh.append(("wrong kind", "a PNG named .bvh", w.write("png.bvh", fx["image"].read_bytes())))
    bad_bvh.append(("wrong kind", "a track file named .bvh", w.write("track.bvh", track_bytes)))
    bad_bvh.append(("wrong kind", "unknown extension", w.write("walk.txt", bvh_bytes)))
    bad_bvh.append(("folder for file", "a folder named .bvh", w.folder_named("dir.bvh")))
    bad_bvh.append(("folder for file", "missing file", str(mut / "no-such.bvh")))

    bad_amc: list[tuple[str, str, str]] = []
    amc_bytes = fx["amc"].read_bytes()
    asf_bytes = fx["asf"].read_bytes()
    for label, data in byte_mutations(amc_bytes, 2)[:4]:
        d = w.folder_named("amc")
        (Path(d) / "11.asf").write_bytes(asf_bytes)
        (Path(d) / "11_01.amc").write_bytes(data)
        bad_amc.append(("byte mutation", f"AMC {label}", f"{d}/11_01.amc"))
    for label, data in byte_mutations(asf_bytes, 3)[:4] + encoding_mutations(asf_bytes)[:2]:
        d = w.folder_named("asf")
        (Path(d) / "11.asf").write_bytes(data)
        (Path(d) / "11_01.amc").write_bytes(amc_bytes)
        kind = "encoding" if "UTF" in label or "0xff" in label else "byte mutation"
        bad_amc.append((kind, f"ASF {label}", f"{d}/11_01.amc"))
    d = w.folder_named("noasf")
    (Path(d) / "11_01.amc").write_bytes(amc_bytes)
    bad_amc.append(("wrong kind", "AMC without its ASF", f"{d}/11_01.amc"))

    bad_track: list[tuple[str, str, str]] = []
    for label, data in byte_mutations(track_bytes, 4):
        bad_track.append(("byte mutation", label, w.write("m.json", data)))
    for label, data in encoding_mutations(track_bytes):
        bad_track.append(("encoding", label, w.write("e.json", data)))
    for label, data in track_counts(track):
        bad_track.append(("count", label, w.write("c.json", data)))
    bad_track.append(("wrong kind", "a BVH named .json", w.write("bvh.json", bvh_bytes)))
    bad_track.append(
        ("wrong kind", "JSON of another kind", w.write("other.json", b'{"format": "x"}'))
    )
    bad_track.append(("folder for file", "a folder named .json", w.folder_named("dir.json")))

    # ------------------------------------------------------------------ info, convert
    for kind, label, path in bad_bvh + bad_amc:
        add(Case("info", kind, ["info", path], note=label))
    for kind, label, path in bad_bvh + bad_amc[:3]:
        add(
            Case(
                "convert",
                kind,
                ["convert", path, "-o", "out.bvh"],
                ["out.bvh"],
                bvh_ok("out.bvh"),
                note=label,
            )
        )
    for value in NUMERIC_EXTREMES:
        add(
            Case(
                "convert",
                "numeric extreme",
                ["convert", str(fx["bvh"]), "-o", "out.bvh", "--fps", value],
                ["out.bvh"],
                bvh_ok("out.bvh"),
            )
        )
    for value in INT_EXTREMES + ("100000",):
        add(
            Case(
                "convert",
                "numeric extreme",
                ["convert", str(fx["bvh"]), "-o", "out.bvh", "--precision", value],
                ["out.bvh"],
                bvh_ok("out.bvh"),
            )
        )
    for value in ("0", "-1", "nan", "1e308"):
        add(Case("info", "numeric extreme", ["info", str(fx["bvh"]), "--metres-per-unit", value]))
    add(
        Case(
            "convert",
            "wrong kind",
            ["convert", str(fx["bvh"]), "-o", "out.txt"],
            ["out.txt"],
            allow_success=False,
        )
    )
    add(
        Case(
            "convert",
            "wrong kind",
            ["convert", str(fx["bvh"]), "-o", "out.bvh", "--rotation-order", "XXY"],
            ["out.bvh"],
            bvh_ok("out.bvh"),
        )
    )
    add(
        Case(
            "convert",
            "folder for file",
            ["convert", str(fx["bvh"]), "-o", "out.bvh"],
            ["out.bvh"],
            setup=_mkdir("out.bvh"),
        )
    )
    add(
        Case(
            "convert",
            "folder for file",
            ["convert", str(fx["bvh"]), "-o", "afile/out.bvh"],
            setup=_parent_is_file,
        )
    )
    add(
        Case(
            "convert",
            "read-only target",
            ["convert", str(fx["bvh"]), "-o", "/proc/puppetcap-out.bvh"],
        )
    )
    add(
        Case(
            "convert",
            "read-only target",
            ["convert", str(fx["bvh"]), "-o", "out.bvh"],
            ["out.bvh"],
            bvh_ok("out.bvh"),
            setup=_readonly_file("out.bvh", fx["bvh2"]),
        )
    )
    add(Case("convert", "read-only target", ["convert", str(fx["bvh"]), "-o", "/sys/out.bvh"]))
    add(
        Case(
            "info",
            "wrong kind",
            ["info", str(fx["bvh"]), "--plot", "plot.txt"],
            ["plot.txt"],
            allow_success=False,
        )
    )
    add(
        Case(
            "info",
            "folder for file",
            ["info", str(fx["bvh"]), "--plot", "plot.png"],
            ["plot.png"],
            setup=_mkdir("plot.png"),
        )
    )
    add(Case("info", "read-only target", ["info", str(fx["bvh"]), "--plot", "/proc/x.png"]))
    add(Case("info", "wrong kind", ["info", str(fx["amc"]), "--asf", str(fx["bvh"])]))
    for sig, after in ((signal.SIGTERM, 1.2), (signal.SIGINT, 1.2), (signal.SIGTERM, 2.5)):
        add(
            Case(
                "convert",
                "signal",
                ["convert", str(fx["bvh"]), "-o", "out.bvh", "--fps", "4000"],
                ["out.bvh"],
                bvh_ok("out.bvh"),
                setup=_earlier("out.bvh", fx["bvh2"]),
                signal_after=after,
                signum=sig,
            )
        )

    # ------------------------------------------------------------------ data fetch
    fetch = [
        "data",
        "fetch",
        "cmu",
        "--dest",
        "dest",
        "--index",
        str(fx["index"]),
        "--base-url",
        "http://127.0.0.1:9",
    ]
    for value in ("0", "-1", "nan", "inf", "abc", "1e308"):
        add(
            Case(
                "data fetch",
                "numeric extreme",
                [*fetch, "--trials", "02_01", "--timeout", value],
                allow_success=False,
            )
        )
    for value in ("-1", "abc", "99999999999999999999"):
        add(
            Case(
                "data fetch",
                "numeric extreme",
                [*fetch, "--trials", "02_01", "--retries", value],
                allow_success=False,
            )
        )
    for value in ("abc", "-3", "99999", "", ",,"):
        add(Case("data fetch", "wrong kind", [*fetch, "--subjects", value], allow_success=False))
    for value in ("zz_99", "", "../../etc"):
        add(Case("data fetch", "wrong kind", [*fetch, "--trials", value], allow_success=False))
    add(
        Case(
            "data fetch",
            "wrong kind",
            [*fetch[:-1], "ftp://x", "--trials", "02_01"],
            allow_success=False,
        )
    )
    add(
        Case(
            "data fetch",
            "wrong kind",
            [*fetch, "--trials", "02_01"],
            allow_success=False,
            note="server refuses",
        )
    )
    for kind, label, path in bad_track[:3] + [bad_track[7]]:
        args = [
            "data",
            "fetch",
            "cmu",
            "--dest",
            "dest",
            "--index",
            path,
            "--base-url",
            "http://127.0.0.1:9",
            "--trials",
            "02_01",
        ]
        add(Case("data fetch", kind, args, allow_success=False, note=f"index {label}"))
    add(
        Case(
            "data fetch",
            "folder for file",
            [
                "data",
                "fetch",
                "cmu",
                "--dest",
                "dest",
                "--index",
                str(mut),
                "--base-url",
                "http://127.0.0.1:9",
                "--trials",
                "02_01",
            ],
            allow_success=False,
        )
    )
    add(
        Case(
            "data fetch",
            "folder for file",
            [*fetch, "--trials", "02_01"],
            allow_success=False,
            setup=lambda f: (f / "dest").write_text("a file"),
        )
    )
    add(
        Case(
            "data fetch",
            "read-only target",
            [
                "data",
                "fetch",
                "cmu",
                "--dest",
                "/proc/cmu",
                "--index",
                str(fx["index"]),
                "--base-url",
                "http://127.0.0.1:9",
                "--trials",
                "02_01",
            ],
            allow_success=False,
        )
    )

    # ------------------------------------------------------------------ rig
    rig_bytes = fx["rig"].read_bytes()
    bad_rig: list[tuple[str, str, str]] = []
    for label, data in byte_mutations(rig_bytes, 5):
        bad_rig.append(("byte mutation", label, w.write("m.yaml", data)))
    for label, data in encoding_mutations(rig_bytes)[:3]:
        bad_rig.append(("encoding", label, w.write("e.yaml", data)))
    bad_rig.append(("wrong kind", "a BVH named .yaml", w.write("bvh.yaml", bvh_bytes)))
    bad_rig.append(("wrong kind", "a YAML list", w.write("list.yaml", b"- 1\n- 2\n")))
    bad_rig.append(
        (
            "wrong kind",
            "YAML alias bomb",
            w.write(
                "bomb.yaml",
                _ALIAS_BOMB,
            ),
        )
    )
    bad_rig.append(("wrong kind", "unknown rig name", "no-such-rig"))
    bad_rig.append(("folder for file", "a folder named .yaml", w.folder_named("dir.yaml")))
    for kind, label, path in bad_rig:
        add(
            Case(
                "rig show",
                kind,
                ["rig", "show", path, "-o", "rig.png"],
                ["rig.png"],
                image_ok("rig.png"),
                note=label,
            )
        )
    add(
        Case(
            "rig show",
            "wrong kind",
            ["rig", "show", "humanoid-10", "-o", "rig.txt"],
            ["rig.txt"],
            allow_success=False,
        )
    )
    add(
        Case(
            "rig show",
            "folder for file",
            ["rig", "show", "humanoid-10", "-o", "rig.png"],
            ["rig.png"],
            setup=_mkdir("rig.png"),
        )
    )
    add(Case("rig show", "read-only target", ["rig", "show", "humanoid-10", "-o", "/proc/rig.png"]))
    for kind, label, path in bad_rig[:3]:
        add(
            Case(
                "rig preview",
                kind,
                ["rig", "preview", path, "-o", "preview.png", "--size", "320x240"],
                ["preview.png"],
                image_ok("preview.png"),
                note=label,
            )
        )
    for option, value in (("--size", "0x0"), ("--size", "99999x99999"), ("--yaw", "nan")):
        add(
            Case(
                "rig preview",
                "numeric extreme",
                ["rig", "preview", "humanoid-10", "-o", "preview.png", option, value],
                ["preview.png"],
                image_ok("preview.png"),
            )
        )
    add(
        Case(
            "rig preview",
            "wrong kind",
            ["rig", "preview", "humanoid-10", "-o", "preview.txt"],
            ["preview.txt"],
            allow_success=False,
        )
    )
    add(Case("rig list", "wrong kind", ["rig", "list", "extra"], allow_success=False))
    for kind, label, path in bad_track:
        add(
            Case(
                "rig calibrate",
                kind,
                ["rig", "calibrate", path, "-o", "cal.yaml"],
                ["cal.yaml"],
                rig_ok("cal.yaml"),
                note=label,
            )
        )
    for option, values in (("--rest-seconds", NUMERIC_EXTREMES), ("--rest-frames", INT_EXTREMES)):
        for value in values:
            add(
                Case(
                    "rig calibrate",
                    "numeric extreme",
                    ["rig", "calibrate", str(fx["track"]), "-o", "cal.yaml", option, value],
                    ["cal.yaml"],
                    rig_ok("cal.yaml"),
                )
            )
    for kind, label, path in bad_rig[:4] + bad_rig[-3:]:
        add(
            Case(
                "rig calibrate",
                kind,
                ["rig", "calibrate", str(fx["track"]), "--rig", path, "-o", "cal.yaml"],
                ["cal.yaml"],
                rig_ok("cal.yaml"),
                note=f"rig {label}",
            )
        )
    add(
        Case(
            "rig calibrate",
            "wrong kind",
            ["rig", "calibrate", str(fx["track"]), "-o", "cal.txt"],
            ["cal.txt"],
            rig_ok("cal.txt"),
        )
    )
    add(
        Case(
            "rig calibrate",
            "folder for file",
            ["rig", "calibrate", str(fx["track"]), "-o", "cal.yaml"],
            ["cal.yaml"],
            setup=_mkdir("cal.yaml"),
        )
    )
    add(
        Case(
            "rig calibrate",
            "read-only target",
            ["rig", "calibrate", str(fx["track"]), "-o", "/proc/cal.yaml"],
        )
    )

    # ------------------------------------------------------------------ markers, calibrate-camera
    for kind, label, path in bad_rig[:2] + bad_rig[-3:]:
        add(
            Case(
                "markers",
                kind,
                ["markers", "--rig", path, "-o", "m.pdf"],
                ["m.pdf"],
                prefix_ok("m.pdf", b"%PDF"),
                note=label,
            )
        )
    add(Case("markers", "wrong kind", ["markers", "-o", "m.png"], ["m.png"], allow_success=False))
    add(
        Case(
            "markers",
            "wrong kind",
            ["markers", "--paper", "a0", "-o", "m.pdf"],
            ["m.pdf"],
            allow_success=False,
        )
    )
    add(
        Case(
            "markers",
            "folder for file",
            ["markers", "-o", "m.pdf"],
            ["m.pdf"],
            setup=_mkdir("m.pdf"),
        )
    )
    add(Case("markers", "read-only target", ["markers", "--charuco", "-o", "/proc/m.pdf"]))
    images = w.folder_named("images")
    Path(images, "a.png").write_bytes(b"not a png")
    empty = w.folder_named("empty")
    one = w.folder_named("one")
    Path(one, "a.png").write_bytes(fx["image"].read_bytes())
    for label, args in (
        ("broken image", ["--images", images]),
        ("empty folder", ["--images", empty]),
        ("one view without a board", ["--images", one]),
        ("a file for --images", ["--images", str(fx["image"])]),
        ("missing folder", ["--images", str(mut / "nope")]),
        ("a BVH for --video", ["--video", str(fx["bvh"])]),
        ("a folder for --video", ["--video", empty]),
        ("no camera 99", ["--camera", "99"]),
    ):
        kind = "folder for file" if "folder" in label or "file for" in label else "wrong kind"
        add(
            Case(
                "calibrate-camera",
                kind,
                ["calibrate-camera", *args, "-o", "cam.yaml"],
                ["cam.yaml"],
                camera_ok("cam.yaml"),
                note=label,
            )
        )
    for option in ("--every", "--views", "--camera"):
        for value in ("0", "-1", "abc", "99999999999999999999"):
            add(
                Case(
                    "calibrate-camera",
                    "numeric extreme",
                    [
                        "calibrate-camera",
                        "--video",
                        str(fx["video"]),
                        option,
                        value,
                        "-o",
                        "cam.yaml",
                    ]
                    if option != "--camera"
                    else ["calibrate-camera", "--camera", value, "-o", "cam.yaml"],
                    ["cam.yaml"],
                    camera_ok("cam.yaml"),
                )
            )

    # ------------------------------------------------------------------ detect
    image_bytes = fx["image"].read_bytes()
    bad_image = [
        ("byte mutation", lbl, w.write("m.png", d)) for lbl, d in byte_mutations(image_bytes, 6)
    ]
    bad_image.append(("wrong kind", "a BVH named .png", w.write("bvh.png", bvh_bytes)))
    bad_image.append(("folder for file", "a folder named .png", w.folder_named("dir.png")))
    for kind, label, path in bad_image:
        add(Case("detect", kind, ["detect", path, "--dict", "4x4_50"], note=label))
    camera_bytes = fx["camera"].read_bytes()
    bad_calib = [
        ("byte mutation", lbl, w.write("m.yaml", d))
        for lbl, d in byte_mutations(camera_bytes, 8)[1:]
    ]
    bad_calib += [
        ("encoding", lbl, w.write("e.yaml", d)) for lbl, d in encoding_mutations(camera_bytes)[:3]
    ]
    bad_calib.append(
        (
            "wrong kind",
            "plain YAML, not FileStorage",
            w.write(
                "plain.yaml",
                b"camera_matrix: [[500, 0, 320], [0, 500, 240], [0, 0, 1]]\n"
                b"image_width: 640\nimage_height: 480\n",
            ),
        )
    )
    bad_calib.append(("wrong kind", "a rig file", str(fx["rig"])))
    bad_calib.append(
        (
            "count",
            "zero focal length",
            w.write(
                "zero.yaml",
                camera_bytes.replace(b"6.4e+02", b"0.", 1)
                if b"6.4e+02" in camera_bytes
                else camera_bytes.replace(b"640.", b"0.", 1),
            ),
        )
    )
    bad_calib.append(
        (
            "count",
            "image size 0x0",
            w.write("size.yaml", camera_bytes.replace(b"image_width: 640", b"image_width: 0")),
        )
    )
    bad_calib.append(("folder for file", "a folder", w.folder_named("calib.yaml")))
    for kind, label, path in bad_calib:
        add(
            Case(
                "detect",
                kind,
                [
                    "detect",
                    str(fx["image"]),
                    "--dict",
                    "4x4_50",
                    "--calib",
                    path,
                    "--marker-size",
                    "0.03",
                ],
                note=label,
            )
        )
    for value in ("0", "-1", "abc", "1000", "99999999999999999999"):
        add(
            Case(
                "detect",
                "numeric extreme",
                ["detect", str(fx["image"]), "--dict", "4x4_50", "--upsample", value],
            )
        )
    for value in NUMERIC_EXTREMES:
        add(
            Case(
                "detect",
                "numeric extreme",
                ["detect", str(fx["image"]), "--dict", "4x4_50", "--marker-size", value],
            )
        )
    add(Case("detect", "wrong kind", ["detect", str(fx["image"]), "--dict", "nope"]))
    add(
        Case(
            "detect",
            "wrong kind",
            ["detect", str(fx["image"]), "--dict", "4x4_50", "--overlay", "o.xyz"],
            ["o.xyz"],
            allow_success=False,
        )
    )
    add(
        Case(
            "detect",
            "folder for file",
            ["detect", str(fx["image"]), "--dict", "4x4_50", "--overlay", "o.png"],
            ["o.png"],
            setup=_mkdir("o.png"),
        )
    )
    add(
        Case(
            "detect",
            "read-only target",
            ["detect", str(fx["image"]), "--dict", "4x4_50", "--overlay", "/proc/o.png"],
        )
    )

    # ------------------------------------------------------------------ track
    video_bytes = fx["video"].read_bytes()
    bad_video = [
        ("byte mutation", lbl, w.write("m.y4m", d))
        for lbl, d in byte_mutations(video_bytes[:200000], 9)[:4]
    ]
    bad_video.append(
        (
            "count",
            "huge frame size in header",
            w.write("huge.y4m", video_bytes.replace(b"W160 H120", b"W99999999 H99999999", 1)),
        )
    )
    bad_video.append(
        (
            "count",
            "zero frame size",
            w.write("zero.y4m", video_bytes.replace(b"W160 H120", b"W0 H0", 1)),
        )
    )
    bad_video.append(("wrong kind", "a BVH named .mp4", w.write("bvh.mp4", bvh_bytes)))
    bad_video.append(("folder for file", "an empty folder", w.folder_named("frames")))
    for kind, label, path in bad_video:
        add(
            Case(
                "track",
                kind,
                ["track", path, "--rig", "humanoid-10", "-o", "t.json"],
                ["t.json"],
                track_ok("t.json"),
                note=label,
            )
        )
    for kind, label, path in bad_rig[-3:] + bad_calib[-4:-1]:
        option = "--rig" if "rig" in label or kind == "folder for file" else "--calib"
        args = (
            ["track", str(fx["video"]), "--rig", path, "-o", "t.json"]
            if option == "--rig"
            else [
                "track",
                str(fx["video"]),
                "--rig",
                "humanoid-10",
                "--calib",
                path,
                "-o",
                "t.json",
            ]
        )
        add(Case("track", kind, args, ["t.json"], track_ok("t.json"), note=label))
    add(
        Case(
            "track",
            "wrong kind",
            [
                "track",
                str(fx["video"]),
                "--rig",
                "humanoid-10",
                "-o",
                "t.json",
                "--preview",
                "p.txt",
            ],
            ["t.json", "p.txt"],
            allow_success=False,
        )
    )
    add(
        Case(
            "track",
            "folder for file",
            ["track", str(fx["video"]), "--rig", "humanoid-10", "-o", "t.json"],
            ["t.json"],
            setup=_mkdir("t.json"),
        )
    )
    add(
        Case(
            "track",
            "read-only target",
            ["track", str(fx["video"]), "--rig", "humanoid-10", "-o", "/proc/t.json"],
        )
    )
    for value in ("-1", "abc", "99"):
        add(
            Case(
                "track",
                "numeric extreme",
                ["track", "--camera", value, "--rig", "humanoid-10", "-o", "t.json"],
                ["t.json"],
                allow_success=False,
            )
        )

    # ------------------------------------------------------------------ simulate
    for kind, label, path in bad_bvh[:6] + bad_bvh[11:21] + bad_bvh[-4:]:
        add(
            Case(
                "simulate",
                kind,
                ["simulate", path, "-o", "v.y4m", "--size", "96x64", "--frames", "2"],
                ["v.y4m"],
                frames_ok("v.y4m"),
                note=label,
            )
        )
    sim = ["simulate", str(fx["bvh"]), "--size", "96x64", "--frames", "2"]
    for value in (
        "0x0",
        "63x64",
        "65x64",
        "100000x100000",
        "8192x8192",
        "abc",
        "-64x64",
        "64x64x64",
    ):
        add(
            Case(
                "simulate",
                "numeric extreme",
                [*sim[:2], "-o", "v.y4m", "--size", value, "--frames", "2"],
                ["v.y4m"],
                frames_ok("v.y4m"),
            )
        )
    for option in ("--fps", "--keyframes", "--frames", "--occlude-random", "--seed"):
        values = NUMERIC_EXTREMES if option == "--fps" else INT_EXTREMES
        for value in values:
            args = [*sim, "-o", "v.y4m", option, value]
            add(Case("simulate", "numeric extreme", args, ["v.y4m"], frames_ok("v.y4m")))
    add(
        Case(
            "simulate",
            "wrong kind",
            [*sim, "-o", "v.y4m", "--occlude", "nose"],
            ["v.y4m"],
            allow_success=False,
        )
    )
    add(
        Case(
            "simulate",
            "wrong kind",
            [*sim, "-o", "v.y4m", "--rig", "no-such-rig"],
            ["v.y4m"],
            allow_success=False,
        )
    )
    add(
        Case(
            "simulate",
            "wrong kind",
            [*sim, "-o", "v.y4m", "--ground-truth", "gt.txt"],
            ["v.y4m", "gt.txt"],
            allow_success=False,
        )
    )
    add(
        Case(
            "simulate",
            "folder for file",
            [*sim, "-o", "v.y4m", "--ground-truth", "gt.json"],
            ["v.y4m", "gt.json"],
            setup=_mkdir("gt.json"),
        )
    )
    add(
        Case("simulate", "folder for file", [*sim, "-o", "v.y4m"], ["v.y4m"], setup=_mkdir("v.y4m"))
    )
    add(
        Case(
            "simulate",
            "folder for file",
            [*sim, "-o", "frames"],
            ["frames"],
            setup=_mkdir("frames", ("notes.txt",)),
        )
    )
    add(
        Case(
            "simulate",
            "folder for file",
            [*sim, "-o", "frames"],
            ["frames"],
            setup=lambda f: (f / "frames").write_text("a file"),
        )
    )
    add(Case("simulate", "read-only target", [*sim, "-o", "/proc/v.y4m"]))
    add(Case("simulate", "read-only target", [*sim, "-o", "/proc/frames"]))
    for sig, after, out in (
        (signal.SIGTERM, 2.0, "v.mp4"),
        (signal.SIGTERM, 2.0, "frames"),
        (signal.SIGINT, 2.0, "v.y4m"),
        (signal.SIGTERM, 3.5, "v.y4m"),
    ):
        valid = image_ok("frames/frame_00000.png") if out == "frames" else frames_ok(out)
        add(
            Case(
                "simulate",
                "signal",
                ["simulate", str(fx["bvh"]), "--size", "320x240", "-o", out],
                [out],
                valid,
                signal_after=after,
                signum=sig,
            )
        )

    # ------------------------------------------------------------------ db
    for kind, label, path in bad_bvh + bad_amc[:4]:
        add(
            Case(
                "db build", kind, ["db", "build", path, "-o", "db"], ["db"], db_ok("db"), note=label
            )
        )
    for kind, label, path in (bad_bvh[0], bad_bvh[6], bad_bvh[11]):
        add(
            Case(
                "db build",
                kind,
                ["db", "build", path, str(fx["bvh"]), "-o", "db"],
                ["db"],
                db_ok("db"),
                note=f"{label} beside a good file",
            )
        )
    for value in NUMERIC_EXTREMES:
        add(
            Case(
                "db build",
                "numeric extreme",
                ["db", "build", str(fx["bvh"]), "-o", "db", "--fps", value],
                ["db"],
                db_ok("db"),
            )
        )
    for kind, label, path in bad_rig[-3:]:
        add(
            Case(
                "db build",
                kind,
                ["db", "build", str(fx["bvh"]), "-o", "db", "--rig", path],
                ["db"],
                db_ok("db"),
                note=label,
            )
        )
    labels_bytes = fx["labels"].read_bytes()
    for label, data in byte_mutations(labels_bytes, 10)[:3] + encoding_mutations(labels_bytes)[:3]:
        path = w.write("labels.csv", data)
        add(
            Case(
                "db build",
                "encoding"
                if "UTF" in label or "0x" in label or "NUL" in label
                else "byte mutation",
                ["db", "build", str(fx["bvh"]), "-o", "db", "--labels", path],
                ["db"],
                db_ok("db"),
                note=f"labels {label}",
            )
        )
    add(
        Case(
            "db build",
            "folder for file",
            ["db", "build", str(fx["bvh"]), "-o", "db", "--labels", str(mut)],
            ["db"],
            db_ok("db"),
        )
    )
    add(
        Case(
            "db build",
            "listed",
            ["db", "build", bad_bvh[0][2], bad_bvh[5][2], "-o", "db"],
            ["db"],
            expect_failure=True,
            setup=_earlier("db", fx["db"]),
            note="all sources fail; existing database kept",
        )
    )
    add(
        Case(
            "db build",
            "listed",
            ["db", "build", bad_bvh[0][2], "-o", "db"],
            ["db"],
            expect_failure=True,
            note="all sources fail; no empty database",
        )
    )
    add(
        Case(
            "db build",
            "listed",
            ["db", "build", str(fx["bvh"]), "-o", "db"],
            ["db"],
            db_ok("db"),
            setup=_corrupt_db("stale generation", fx["db"]),
            note="stale generation folder",
        )
    )
    add(
        Case(
            "db build",
            "folder for file",
            ["db", "build", str(fx["bvh"]), "-o", "db"],
            ["db"],
            setup=_mkdir("db", ("notes.txt",)),
            allow_success=False,
        )
    )
    add(
        Case(
            "db build",
            "folder for file",
            ["db", "build", str(fx["bvh"]), "-o", "db"],
            ["db"],
            setup=lambda f: (f / "db").write_text("a file"),
            allow_success=False,
        )
    )
    add(Case("db build", "read-only target", ["db", "build", str(fx["bvh"]), "-o", "/proc/db"]))
    for sig, after in ((signal.SIGTERM, 1.5), (signal.SIGTERM, 3.0), (signal.SIGINT, 2.0)):
        add(
            Case(
                "db build",
                "signal",
                [
                    "db",
                    "build",
                    str(fx["bvh"]),
                    str(fx["bvh2"]),
                    str(fx["bandai"]),
                    str(fx["amc"]),
                    "-o",
                    "db",
                    "--fps",
                    "120",
                ],
                ["db"],
                db_ok("db"),
                setup=_earlier("db", fx["db"]),
                signal_after=after,
                signum=sig,
            )
        )
    corruptions = (
        "random frames",
        "nan frames",
        "truncated frames",
        "random meta",
        "flipped meta byte",
        "no current link",
        "dangling current",
        "stale generation",
    )
    for kind_c in corruptions:
        add(
            Case(
                "db info",
                "byte mutation" if "frames" in kind_c or "meta" in kind_c else "wrong kind",
                ["db", "info", "db"],
                setup=_corrupt_db(kind_c, fx["db"]),
                valid=nothing,
                note=kind_c,
                allow_success=kind_c in ("stale generation",),
            )
        )
        add(
            Case(
                "db add",
                "byte mutation" if "frames" in kind_c or "meta" in kind_c else "wrong kind",
                ["db", "add", "db", str(fx["amc"])],
                ["db"],
                db_ok("db", 4),
                setup=_corrupt_db(kind_c, fx["db"]),
                note=kind_c,
                allow_success=kind_c in ("stale generation",),
            )
        )
    add(Case("db info", "folder for file", ["db", "info", str(mut)]))
    add(Case("db info", "folder for file", ["db", "info", str(fx["bvh"])]))
    add(
        Case(
            "db add",
            "listed",
            ["db", "add", "db", bad_bvh[0][2], bad_bvh[5][2]],
            ["db"],
            expect_failure=True,
            setup=_earlier("db", fx["db"]),
            note="only unreadable files",
        )
    )
    for kind, label, path in bad_bvh[6:9]:
        add(
            Case(
                "db add",
                kind,
                ["db", "add", "db", path, str(fx["amc"])],
                ["db"],
                db_ok("db", 4),
                setup=_earlier("db", fx["db"]),
                note=label,
            )
        )
    for value in ("0", "-1", "abc", "99999999999999999999", "999"):
        add(
            Case(
                "db remove",
                "numeric extreme",
                ["db", "remove", "db", value],
                ["db"],
                db_ok("db"),
                setup=_earlier("db", fx["db"]),
            )
        )
    add(
        Case(
            "db remove",
            "listed",
            ["db", "remove", "db", "1", "2", "3"],
            ["db"],
            db_ok("db", 0),
            setup=_earlier("db", fx["db"]),
            note="remove every motion",
        )
    )
    add(
        Case(
            "db remove",
            "byte mutation",
            ["db", "remove", "db", "1"],
            ["db"],
            db_ok("db", 0),
            setup=_corrupt_db("random frames", fx["db"]),
        )
    )
    add(Case("db remove", "read-only target", ["db", "remove", "/proc/db", "1"]))

    # ------------------------------------------------------------------ search
    for kind, label, path in bad_track:
        add(Case("search", kind, ["search", path, "--db", db], note=label))
    for kind, label, path in bad_track[11:15] + bad_track[16:18]:
        add(
            Case(
                "search",
                kind,
                ["search", path, "--db", db, "--mode", "continuous"],
                note=f"continuous, {label}",
            )
        )
    for kind, label, path in bad_bvh[11:16] + bad_bvh[6:8] + bad_bvh[-5:]:
        add(Case("search", kind, ["search", path, "--db", db], note=label))
    for option in ("--top", "--keyframes"):
        for value in INT_EXTREMES:
            add(
                Case(
                    "search",
                    "numeric extreme",
                    ["search", str(fx["bvh"]), "--db", db, option, value],
                    valid=nothing,
                )
            )
    for value in ("5:2", "a:b", "-1:4", "0:99999999999999999999", "100000:100001", "1:2:3"):
        add(
            Case(
                "search",
                "numeric extreme",
                ["search", str(fx["bvh"]), "--db", db, "--frames", value],
                valid=nothing,
            )
        )
    add(Case("search", "wrong kind", ["search", str(fx["track"]), "--db", db, "--joints", "nose"]))
    add(
        Case(
            "search",
            "wrong kind",
            ["search", str(fx["track"]), "--db", db, "--plot", "out.txt"],
            ["out.txt"],
            expect_failure=True,
            note="--plot out.txt",
        )
    )
    add(
        Case(
            "search",
            "folder for file",
            ["search", str(fx["track"]), "--db", db, "--plot", "p.png"],
            ["p.png"],
            setup=_mkdir("p.png"),
        )
    )
    add(
        Case(
            "search",
            "read-only target",
            ["search", str(fx["track"]), "--db", db, "--plot", "/proc/p.png"],
        )
    )
    for kind_c in corruptions[:5]:
        add(
            Case(
                "search",
                "byte mutation",
                ["search", str(fx["bvh"]), "--db", "db"],
                setup=_corrupt_db(kind_c, fx["db"]),
                note=kind_c,
                expect_failure=True,
            )
        )
    add(Case("search", "folder for file", ["search", str(fx["bvh"]), "--db", str(fx["bvh"])]))
    add(Case("search", "folder for file", ["search", str(mut), "--db", db]))

    # ------------------------------------------------------------------ retarget
    model_bytes = fx["model"].read_bytes()
    bad_model = [
        ("byte mutation", lbl, w.write("m.glb", d)) for lbl, d in byte_mutations(model_bytes, 11)
    ]
    bad_model.append(("wrong kind", "a BVH named .glb", w.write("bvh.glb", bvh_bytes)))
    bad_model.append(
        ("wrong kind", "JSON named .gltf", w.write("x.gltf", b'{"asset": {"version": "2.0"}}'))
    )
    bad_model.append(("folder for file", "a folder named .glb", w.folder_named("dir.glb")))
    ret = ["retarget", str(fx["bvh"]), "--to", str(fx["model"]), "-o", "out.glb"]
    for kind, label, path in bad_model:
        add(
            Case(
                "retarget",
                kind,
                ["retarget", str(fx["bvh"]), "--to", path, "-o", "out.bvh"],
                ["out.bvh"],
                bvh_ok("out.bvh"),
                note=label,
            )
        )
    for kind, label, path in bad_bvh[:3] + bad_bvh[11:16] + bad_bvh[-4:]:
        add(
            Case(
                "retarget",
                kind,
                ["retarget", path, "--to", str(fx["model"]), "-o", "out.glb"],
                ["out.glb"],
                glb_ok("out.glb"),
                note=label,
            )
        )
    for kind, label, path in bad_track[:2] + bad_track[6:8] + bad_track[11:16] + bad_track[-2:]:
        add(
            Case(
                "retarget",
                kind,
                [*ret, "--timing", path],
                ["out.glb"],
                glb_ok("out.glb"),
                note=f"timing {label}",
            )
        )
    for kind, label, path in bad_rig[:3] + bad_rig[-3:-1]:
        add(
            Case(
                "retarget",
                kind,
                [*ret, "--map", path],
                ["out.glb"],
                glb_ok("out.glb"),
                note=f"map {label}",
            )
        )
    for value in NUMERIC_EXTREMES:
        add(
            Case(
                "retarget",
                "numeric extreme",
                [*ret, "--fps", value],
                ["out.glb"],
                glb_ok("out.glb"),
            )
        )
    for ident in ("abc", "999", "1:5-2", "1:0-99999999999", "-1"):
        add(
            Case(
                "retarget",
                "wrong kind",
                ["retarget", ident, "--db", db, "--to", str(fx["model"]), "-o", "out.glb"],
                ["out.glb"],
                glb_ok("out.glb"),
                note=f"id {ident}",
            )
        )
    add(Case("retarget", "wrong kind", [*ret[:-1], "out.txt"], ["out.txt"], allow_success=False))
    add(
        Case(
            "retarget",
            "wrong kind",
            ["retarget", str(fx["bvh"]), "--to", str(fx["bvh2"]), "-o", "out.glb"],
            ["out.glb"],
            allow_success=False,
        )
    )
    add(
        Case(
            "retarget",
            "folder for file",
            [*ret[:-1], "out.glb"],
            ["out.glb"],
            setup=_mkdir("out.glb"),
        )
    )
    add(Case("retarget", "read-only target", [*ret[:-1], "/proc/out.glb"]))

    # ------------------------------------------------------------------ render
    for kind, label, path in bad_bvh[:2] + bad_bvh[11:17] + bad_bvh[-4:]:
        add(
            Case(
                "render",
                kind,
                ["render", path, "-o", "r.png", "--size", "64x48"],
                ["r.png"],
                image_ok("r.png"),
                note=label,
            )
        )
    for kind, label, path in bad_model[:4] + bad_model[-3:]:
        add(
            Case(
                "render",
                kind,
                ["render", path, "-o", "r.png", "--size", "64x48"],
                ["r.png"],
                image_ok("r.png"),
                note=label,
            )
        )
    for value in ("0x0", "15x15", "8193x16", "8192x8192", "abc", "100000000000x1"):
        add(
            Case(
                "render",
                "numeric extreme",
                ["render", str(fx["bvh"]), "-o", "r.png", "--size", value],
                ["r.png"],
                image_ok("r.png"),
            )
        )
    for value in INT_EXTREMES + ("50",):
        add(
            Case(
                "render",
                "numeric extreme",
                ["render", str(fx["bvh"]), "-o", "r.png", "--size", "64x48", "--sheet", value],
                ["r.png"],
                image_ok("r.png"),
            )
        )
    for value in NUMERIC_EXTREMES:
        add(
            Case(
                "render",
                "numeric extreme",
                ["render", str(fx["bvh"]), "-o", "r.gif", "--size", "32x32", "--fps", value],
                ["r.gif"],
                prefix_ok("r.gif", b"GIF"),
            )
        )
    add(
        Case(
            "render",
            "listed",
            ["render", str(fx["bvh"]), "-o", "r.png", "--size", "8192x8192", "--sheet", "50"],
            ["r.png"],
            image_ok("r.png"),
        )
    )
    for ident in ("abc", "999", "0"):
        add(
            Case(
                "render",
                "wrong kind",
                ["render", ident, "--db", db, "-o", "r.png", "--size", "64x48"],
                ["r.png"],
                image_ok("r.png"),
                note=f"id {ident}",
            )
        )
    add(
        Case(
            "render",
            "wrong kind",
            ["render", str(fx["bvh"]), "-o", "r.txt"],
            ["r.txt"],
            allow_success=False,
        )
    )
    add(
        Case(
            "render",
            "wrong kind",
            ["render", str(fx["model"]), "-o", "r.png", "--size", "64x48", "--animation", "nope"],
            ["r.png"],
            image_ok("r.png"),
        )
    )
    add(
        Case(
            "render",
            "folder for file",
            ["render", str(fx["bvh"]), "-o", "r.png", "--size", "64x48"],
            ["r.png"],
            setup=_mkdir("r.png"),
        )
    )
    add(
        Case(
            "render",
            "read-only target",
            ["render", str(fx["bvh"]), "-o", "/proc/r.png", "--size", "64x48"],
        )
    )
    for sig, after in ((signal.SIGTERM, 2.0), (signal.SIGINT, 2.0), (signal.SIGTERM, 4.0)):
        add(
            Case(
                "render",
                "signal",
                ["render", str(fx["bvh"]), "-o", "r.mp4", "--size", "320x240"],
                ["r.mp4"],
                frames_ok("r.mp4"),
                setup=_earlier("r.mp4", fx["video"]),
                signal_after=after,
                signum=sig,
            )
        )

    # ------------------------------------------------------------------ eval
    for kind, label, path in bad_bvh[:2] + bad_bvh[11:14] + bad_bvh[-2:]:
        add(
            Case(
                "eval occlusion",
                kind,
                ["eval", "occlusion", "--motions", path, "--frames", "2", "--triples", "1"],
                valid=nothing,
                note=label,
            )
        )
    for option in ("--frames", "--triples", "--seed"):
        for value in ("0", "-1", "abc", "99999999999999999999"):
            add(
                Case(
                    "eval occlusion",
                    "numeric extreme",
                    [
                        "eval",
                        "occlusion",
                        "--motions",
                        str(fx["bvh"]),
                        "--frames",
                        "2",
                        "--triples",
                        "1",
                        option,
                        value,
                    ],
                    valid=nothing,
                )
            )
    for value in ("a,b", "-1,1", "nan,1", "1,2,3", "inf,0"):
        add(
            Case(
                "eval occlusion",
                "numeric extreme",
                ["eval", "occlusion", "--motions", str(fx["bvh"]), "--noise", value],
            )
        )
    add(
        Case(
            "eval occlusion",
            "wrong kind",
            ["eval", "occlusion", "--motions", str(fx["bvh"]), "--frames", "2", "--plot", "o.txt"],
            ["o.txt"],
            allow_success=False,
        )
    )
    for option, value in (
        ("--frames", "0"),
        ("--frames", "-1"),
        ("--frames", "99999999999"),
        ("--hidden", "a"),
        ("--hidden", "-1"),
        ("--hidden", "99"),
        ("--seed", "-1"),
    ):
        add(
            Case(
                "eval tracking",
                "numeric extreme",
                ["eval", "tracking", str(fx["bvh"]), option, value],
            )
        )
    for command, args in (
        ("eval tracking", ["eval", "tracking", str(fx["bvh"]), "--cameras", "3"]),
        ("eval coverage", ["eval", "coverage", str(fx["bvh"]), "--cameras", "3"]),
        ("eval coverage", ["eval", "coverage", str(fx["bvh"]), "--cameras", "a,b"]),
        ("eval coverage", ["eval", "coverage", str(fx["bvh"]), "--frames", "-1"]),
        ("eval coverage", ["eval", "coverage", str(fx["bvh"]), "--rigs", "nope"]),
        ("eval coverage", ["eval", "coverage", str(fx["bvh"]), "--rigs", "humanoid-10,lamp-4"]),
        ("eval multiview", ["eval", "multiview", "--setups", "7"]),
        ("eval multiview", ["eval", "multiview", "--jobs", "0"]),
        ("eval multiview", ["eval", "multiview", "--frames", "0"]),
        ("eval multiview", ["eval", "multiview", "--variant", "nope"]),
        ("eval multiview", ["eval", "multiview", "--variant", ","]),
        ("eval multiview", ["eval", "multiview", "--exposure", "1/0"]),
        ("eval multiview", ["eval", "multiview", "--exposure", "fast"]),
        ("eval multiview", ["eval", "multiview", "--exposure", "1/10"]),
        ("eval multiview", ["eval", "multiview", "--decompose", "--setups", "0"]),
        ("eval multiview", ["eval", "multiview", "--multi-face-rig", "lamp-4", "--setups", "1"]),
        ("eval multiview", ["eval", "multiview", "--multi-face-rig", "nope", "--setups", "1"]),
        ("simulate", ["simulate", str(fx["bvh"]), "-o", "v.y4m", "--second-camera", "x"]),
        ("simulate", ["simulate", str(fx["bvh"]), "-o", "v.y4m", "--second-camera", "999"]),
        ("simulate", ["simulate", str(fx["bvh"]), "-o", "v.y4m", "--second-camera", "60"]),
        ("simulate", ["simulate", str(fx["bvh"]), "-o", "v.y4m", "--stereo-calib", "s.yaml"]),
        ("track", ["track", str(fx["video"]), str(fx["video"]), "--rig", "humanoid-10",
                   "-o", "t.json"]),
        ("track", ["track", "--camera", "0,1,2", "--rig", "humanoid-10", "-o", "t.json"]),
    ):  # fmt: skip
        add(Case(command, "numeric extreme", args))
    add(
        Case(
            "eval coverage",
            "wrong kind",
            ["eval", "coverage", str(fx["bvh"]), "--frames", "1", "--plot", "o.txt"],
            ["o.txt"],
            allow_success=False,
        )
    )
    for kind, label, path in bad_bvh[:1] + bad_bvh[-2:]:
        add(
            Case(
                "eval tracking",
                kind,
                ["eval", "tracking", path, "--frames", "1", "--hidden", "0"],
                note=label,
            )
        )
    for option, value in (
        ("--repeats", "0"),
        ("--repeats", "-1"),
        ("--repeats", "99999999999999999999"),
        ("--max-clips", "0"),
        ("--max-clips", "-1"),
        ("--seed", "-1"),
        ("--classes", "nope"),
        ("--variant", "nope"),
    ):
        add(
            Case(
                "eval retrieval",
                "numeric extreme"
                if option != "--classes" and option != "--variant"
                else "wrong kind",
                ["eval", "retrieval", "--db", db, option, value],
            )
        )
    for kind_c in corruptions[:3]:
        add(
            Case(
                "eval retrieval",
                "byte mutation",
                ["eval", "retrieval", "--db", "db"],
                setup=_corrupt_db(kind_c, fx["db"]),
                note=kind_c,
                expect_failure=True,
            )
        )
    add(
        Case(
            "eval retrieval",
            "wrong kind",
            ["eval", "retrieval", "--db", db, "--plot", "o.txt"],
            ["o.txt"],
            allow_success=False,
        )
    )

    # ------------------------------------------------------------------ the listed cases
    nonutf8 = next(p for k, lbl, p in bad_track if lbl == "a stray 0xff byte")
    zero_bvh = next(p for k, lbl, p in bad_bvh if lbl == "zero frames")
    times = next(p for k, lbl, p in bad_track if lbl == "times 1e300 apart")
    other_rig = next(p for k, lbl, p in bad_track if lbl == "unknown rig")
    plain = next(p for k, lbl, p in bad_calib if lbl.startswith("plain YAML"))
    listed = [
        ("search", ["search", nonutf8, "--db", db], [], True),
        ("retarget", [*ret, "--timing", nonutf8], ["out.glb"], True),
        ("rig calibrate", ["rig", "calibrate", nonutf8, "-o", "cal.yaml"], ["cal.yaml"], True),
        ("search", ["search", zero_bvh, "--db", db], [], True),
        ("simulate", ["simulate", zero_bvh, "-o", "v.y4m"], ["v.y4m"], True),
        ("render", ["render", zero_bvh, "-o", "r.png"], ["r.png"], True),
        (
            "detect",
            [
                "detect",
                str(fx["image"]),
                "--dict",
                "4x4_50",
                "--calib",
                plain,
                "--marker-size",
                "0.03",
            ],
            [],
            True,
        ),
        (
            "detect",
            ["detect", str(fx["image"]), "--dict", "4x4_50", "--overlay", "o.xyz"],
            ["o.xyz"],
            True,
        ),
        ("search", ["search", times, "--db", db, "--mode", "continuous"], [], True),
        (
            "convert",
            ["convert", str(fx["bvh"]), "-o", "out.bvh", "--fps", "1e9"],
            ["out.bvh"],
            True,
        ),
        (
            "convert",
            ["convert", str(fx["bvh"]), "-o", "out.bvh", "--precision", "100000"],
            ["out.bvh"],
            True,
        ),
        (
            "detect",
            ["detect", str(fx["image"]), "--dict", "4x4_50", "--upsample", "1000"],
            [],
            True,
        ),
        (
            "render",
            ["render", str(fx["bvh"]), "-o", "r.png", "--size", "8192x8192"],
            ["r.png"],
            False,
        ),
        (
            "rig calibrate",
            ["rig", "calibrate", str(fx["track"]), "--rig", "lamp-4", "-o", "cal.yaml"],
            ["cal.yaml"],
            True,
        ),
        ("search", ["search", other_rig, "--db", db], [], True),
        (
            "simulate",
            ["simulate", str(fx["bvh"]), "-o", "out.avi", "--frames", "2", "--size", "96x64"],
            ["out.avi"],
            True,
        ),
        (
            "simulate",
            ["simulate", str(fx["bvh"]), "-o", "v.y4m", "--keyframes", "10000", "--size", "96x64"],
            ["v.y4m"],
            True,
        ),
        ("info", ["info", str(mut)], [], True),
    ]
    for command, args, outputs, must_fail in listed:
        valid = image_ok(outputs[0]) if outputs and outputs[0].endswith(".png") else None
        add(
            Case(
                command,
                "listed",
                args,
                outputs,
                valid,
                allow_success=not must_fail,
                expect_failure=must_fail,
            )
        )
    add(
        Case(
            "simulate",
            "listed",
            ["simulate", str(fx["bvh"]), "-o", "frames", "--frames", "2", "--size", "96x64"],
            ["frames"],
            _only_frames(2),
            setup=_mkdir("frames", tuple(f"frame_{k:05d}.png" for k in range(6))),
            note="stale frames replaced",
        )
    )
    return cases


def _only_frames(n: int) -> Validator:
    def check(folder: Path) -> str | None:
        names = sorted(p.name for p in (folder / "frames").iterdir())
        expected = [f"frame_{k:05d}.png" for k in range(n)]
        return None if names == expected else f"frames holds {names[:8]}"

    return check


#: Cases kept per command and kind in ``make test`` (all of ``listed`` and ``signal``; more
#: of the cheap numeric extremes, which the parser refuses): the whole table takes a few
#: minutes on 2 cores. ``tests/fuzz_cli/run.py --all`` runs every generated case.
PER_KIND = 3
PER_NUMERIC_KIND = 8


def select_cases(
    cases: list[Case], per_kind: int = PER_KIND, per_numeric: int = PER_NUMERIC_KIND
) -> list[Case]:
    """At most ``per_kind`` cases of each (command, kind), spread evenly over its list."""
    groups: dict[tuple[str, str], list[Case]] = {}
    for case in cases:
        groups.setdefault((case.command, case.kind), []).append(case)
    keep: set[int] = set()
    for (_, kind), members in groups.items():
        cap = per_numeric if kind == "numeric extreme" else per_kind
        if kind in ("listed", "signal") or len(members) <= cap:
            keep.update(id(c) for c in members)
            continue
        picks = np.unique(np.round(np.linspace(0, len(members) - 1, cap)).astype(int))
        keep.update(id(members[k]) for k in picks)
    return [c for c in cases if id(c) in keep]
