"""Fuzz the BVH reader with mutated real files: only BvhParseError, never a hang.

Each example takes a real shared file cut to a few frames and applies one to three
mutations (truncation, byte flips, inserted bytes, deleted, duplicated or swapped lines,
swapped tokens). A file that still parses must convert to a Motion and write back
unchanged; one that does not must give a BvhParseError naming a line of the file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from puppetcap.formats.bvh import BvhFile, parse_bvh
from puppetcap.formats.bvh_write import format_bvh
from puppetcap.formats.errors import BvhParseError


def shortened(path: Path, n_frames: int) -> bytes:
    """The file with only its first ``n_frames`` frames (``Frames:`` adjusted)."""
    raw = path.read_bytes()
    lines = raw.split(b"\n")
    at = next(i for i, line in enumerate(lines) if line.strip().upper() == b"MOTION")
    ending = b"\r" if lines[at].endswith(b"\r") else b""
    head = lines[: at + 1] + [b"Frames: %d" % n_frames + ending, lines[at + 2]]
    return b"\n".join(head + lines[at + 3 : at + 3 + n_frames]) + b"\n"


@pytest.fixture(scope="module")
def seeds(data_dir: Path) -> list[bytes]:
    return [
        shortened(data_dir / "cmu" / "bvh" / "143_20.bvh", 4),  # CRLF, 31 joints
        shortened(data_dir / "bandai" / "dataset-1" / "data" / "dataset-1_kick_normal_001.bvh", 3),
    ]


def _mutate(data: bytes, kind: str, a: int, b: int, c: int) -> bytes:
    n = max(len(data), 1)
    if kind == "truncate":
        return data[: a % n]
    if kind == "flip":
        i = a % n
        return data[:i] + bytes([b % 256]) + data[i + 1 :]
    if kind == "insert":
        i = a % n
        return data[:i] + bytes([b % 256, c % 256]) + data[i:]
    lines = data.split(b"\n")
    i, j = a % len(lines), b % len(lines)
    if kind == "delete_line":
        del lines[i]
    elif kind == "duplicate_line":
        lines.insert(i, lines[i])
    elif kind == "swap_lines":
        lines[i], lines[j] = lines[j], lines[i]
    else:  # swap_tokens
        tokens = data.split(b" ")
        i, j = a % len(tokens), b % len(tokens)
        tokens[i], tokens[j] = tokens[j], tokens[i]
        return b" ".join(tokens)
    return b"\n".join(lines)


MUTATION = st.tuples(
    st.sampled_from(
        [
            "truncate",
            "flip",
            "insert",
            "delete_line",
            "duplicate_line",
            "swap_lines",
            "swap_tokens",
        ]
    ),
    st.integers(0, 2**31),
    st.integers(0, 2**31),
    st.integers(0, 2**31),
)


@settings(
    max_examples=250,
    deadline=2000,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(which=st.integers(0, 1), mutations=st.lists(MUTATION, min_size=1, max_size=3))
def test_mutated_real_files_raise_only_bvh_parse_error(
    seeds: list[bytes], which: int, mutations: list[tuple[str, int, int, int]]
) -> None:
    data = seeds[which]
    for kind, a, b, c in mutations:
        data = _mutate(data, kind, a, b, c)
    try:
        bvh = parse_bvh(data, "fuzz.bvh")
    except BvhParseError as error:
        n_lines = data.replace(b"\r\n", b"\n").replace(b"\r", b"\n").count(b"\n") + 1
        assert error.path == "fuzz.bvh"
        assert error.line is not None and 1 <= error.line <= n_lines
        assert str(error).startswith(f"fuzz.bvh:{error.line}: expected ")
        assert "\n" not in str(error)
        return
    motion = bvh.to_motion(1.0)
    assert np.isfinite(motion.local_rotations).all()
    again = parse_bvh(format_bvh(bvh))
    assert np.array_equal(again.values, bvh.values)
    assert again.names == bvh.names


def _outcome(data: bytes, reader: str) -> tuple[str, BvhFile | None]:
    """The error message (or ``""``) and the parse (or None) with the given reader."""
    try:
        return "", parse_bvh(data, "fuzz.bvh", reader)
    except BvhParseError as error:
        return str(error), None


@settings(
    max_examples=150,
    deadline=2000,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(which=st.integers(0, 1), mutations=st.lists(MUTATION, min_size=1, max_size=3))
def test_compiled_path_agrees_with_general_path(
    seeds: list[bytes], which: int, mutations: list[tuple[str, int, int, int]]
) -> None:
    # Even these small files can be sent through the compiled reader. Same values or the
    # same error message as with numpy.loadtxt, always.
    data = seeds[which]
    for kind, a, b, c in mutations:
        data = _mutate(data, kind, a, b, c)
    (compiled_error, compiled), (general_error, general) = (
        _outcome(data, "compiled"),
        _outcome(data, "numpy"),
    )
    assert compiled_error == general_error
    if compiled is not None and general is not None:
        assert compiled.names == general.names
        assert [j.channels for j in compiled.joints] == [j.channels for j in general.joints]
        assert compiled.frame_time == general.frame_time
        assert np.array_equal(compiled.values, general.values)
    else:
        assert compiled is None and general is None


def test_unmutated_seeds_parse(seeds: list[bytes]) -> None:
    for data, joints, frames in zip(seeds, (31, 22), (4, 3), strict=True):
        bvh = parse_bvh(data)
        assert (len(bvh.joints), bvh.n_frames) == (joints, frames)
