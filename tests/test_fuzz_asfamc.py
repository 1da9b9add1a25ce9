"""Fuzz the ASF and AMC parsers with mutated real CMU files.

Mutations: truncation, byte replacement, deleted, duplicated and swapped lines, and
inserted tokens that are plausible in these files. A mutated file must either load or
raise :class:`AsfAmcParseError`; nothing else, and no hang (the timeout marker is only a
hang guard). The AMC seed is the first frames of ``01_01.amc`` so each example is small.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from puppetcap.formats.asfamc import read_amc, read_asf
from puppetcap.formats.asfamc_motion import amc_to_motion
from puppetcap.formats.errors import AsfAmcParseError
from puppetcap.skeleton import forward_kinematics

N_SEED_FRAMES = 6
FUZZ = settings(
    max_examples=150,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
TOKENS = [
    b"begin",
    b"end",
    b":root",
    b":bonedata",
    b":hierarchy",
    b":DEGREES",
    b":RADIANS",
    b"root",
    b"dof rx",
    b"limits",
    b"(",
    b")",
    b"-inf",
    b"nan",
    b"1e400",
    b"99999999999999999999",
    b"#",
    b"\r\n",
    b"\n",
    b"\x00",
    b"\xff",
    b"lfemur",
]


@pytest.fixture(scope="module")
def seeds(data_dir: Path) -> tuple[bytes, bytes]:
    asf = (data_dir / "cmu" / "asfamc" / "01.asf").read_bytes()
    amc_lines = (data_dir / "cmu" / "asfamc" / "01_01.amc").read_bytes().split(b"\n")
    cut = amc_lines.index(str(N_SEED_FRAMES + 1).encode() + b"\r")
    return asf, b"\n".join(amc_lines[:cut]) + b"\n"


@st.composite
def mutated(draw: st.DrawFn, seed: bytes) -> bytes:
    data = seed
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["truncate", "byte", "delete", "duplicate", "swap", "insert"]))
        if not data:
            break
        at = draw(st.integers(0, len(data) - 1))
        if kind == "truncate":
            data = data[:at]
        elif kind == "byte":
            data = data[:at] + bytes([draw(st.integers(0, 255))]) + data[at + 1 :]
        elif kind == "insert":
            data = data[:at] + draw(st.sampled_from(TOKENS)) + data[at:]
        else:
            lines = data.split(b"\n")
            i = draw(st.integers(0, len(lines) - 1))
            if kind == "delete":
                del lines[i]
            elif kind == "duplicate":
                lines.insert(i, lines[i])
            else:
                k = draw(st.integers(0, len(lines) - 1))
                lines[i], lines[k] = lines[k], lines[i]
            data = b"\n".join(lines)
    return data


def _loads_or_parse_error(asf_path: Path, amc_path: Path | None) -> None:
    try:
        asf = read_asf(asf_path)
        if amc_path is None:
            return
        motion = amc_to_motion(asf, read_amc(amc_path, asf))
    except AsfAmcParseError as error:
        assert error.path is not None
        assert str(error).startswith(error.path)
        assert "\n" not in str(error)
        return
    with np.errstate(all="ignore"):
        forward_kinematics(motion)


@pytest.mark.timeout(120)
@FUZZ
@given(data=st.data())
def test_mutated_asf(data: st.DataObject, seeds: tuple[bytes, bytes], tmp_path: Path) -> None:
    asf_path = tmp_path / "m.asf"
    asf_path.write_bytes(data.draw(mutated(seeds[0])))
    _loads_or_parse_error(asf_path, None)


@pytest.mark.timeout(120)
@FUZZ
@given(data=st.data())
def test_mutated_amc(data: st.DataObject, seeds: tuple[bytes, bytes], tmp_path: Path) -> None:
    asf_path = tmp_path / "ok.asf"
    if not asf_path.exists():
        asf_path.write_bytes(seeds[0])
    amc_path = tmp_path / "m.amc"
    amc_path.write_bytes(data.draw(mutated(seeds[1])))
    _loads_or_parse_error(asf_path, amc_path)


@pytest.mark.timeout(120)
@FUZZ
@given(data=st.data())
def test_mutated_asf_and_amc(
    data: st.DataObject, seeds: tuple[bytes, bytes], tmp_path: Path
) -> None:
    asf_path = tmp_path / "m.asf"
    asf_path.write_bytes(data.draw(mutated(seeds[0])))
    amc_path = tmp_path / "m.amc"
    amc_path.write_bytes(data.draw(mutated(seeds[1])))
    _loads_or_parse_error(asf_path, amc_path)


def test_seeds_load_unmutated(seeds: tuple[bytes, bytes], tmp_path: Path) -> None:
    asf_path = tmp_path / "s.asf"
    asf_path.write_bytes(seeds[0])
    amc_path = tmp_path / "s.amc"
    amc_path.write_bytes(seeds[1])
    asf = read_asf(asf_path)
    assert read_amc(amc_path, asf).n_frames == N_SEED_FRAMES
