"""The compiled MOTION-block reader gives exactly ``float(token)`` or declines."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from puppetcap.formats import bvh as bvh_module
from puppetcap.formats.bvh import parse_bvh, read_bvh
from puppetcap.formats.bvh_numbers import MALFORMED, NOT_FAST, OK, parse_rows


def test_plain_rows() -> None:
    status, values = parse_rows(b"1 -2.5 +3\n\n  .5 6. -0\r\n7e2 -8E-1 9.25e+1", 3, 3)
    assert status == OK
    assert values.tolist() == [[1.0, -2.5, 3.0], [0.5, 6.0, 0.0], [700.0, -0.8, 92.5]]
    assert np.signbit(values[1, 2])


@pytest.mark.parametrize(
    "text",
    [
        b"1 2\n3\n",  # short row
        b"1 2 3\n4 5\n",  # long row
        b"1 2\n3 4\n5 6\n",  # too many rows
        b"1 2\n",  # too few rows
        b"1 x\n3 4\n",
        b"1 2.3.4\n5 6\n",
        b"1 -\n3 4\n",
        b"1 .\n3 4\n",
        b"1 2e\n3 4\n",
        b"1 nan\n3 4\n",
        b"1 2,5\n3 4\n",
        b"1 1-2\n3 4\n",
        b"1 2\r3 4\n",  # a lone CR: a line break for the general path, not here
    ],
)
def test_malformed_rows_are_refused(text: bytes) -> None:
    assert parse_rows(text, 2, 2)[0] == MALFORMED


def test_no_final_newline_and_an_offset() -> None:
    status, values = parse_rows(b"header\n1 2\n3 4", 2, 2, start=7)
    assert status == OK and values.tolist() == [[1.0, 2.0], [3.0, 4.0]]


def test_numbers_outside_the_exact_fast_path_are_declined() -> None:
    assert parse_rows(b"1.2345678901234567 2\n", 1, 2)[0] == NOT_FAST
    assert parse_rows(b"1e300 2\n", 1, 2)[0] == NOT_FAST
    assert parse_rows(b"1e-30 2\n", 1, 2)[0] == NOT_FAST
    status, values = parse_rows(b"0e999 -0e-999\n", 1, 2)
    assert status == OK and values.tolist() == [[0.0, 0.0]]


def test_implausible_row_count_allocates_nothing() -> None:
    status, values = parse_rows(b"1 2\n", 10**12, 2)
    assert status == MALFORMED and values.size == 0


@settings(max_examples=300, deadline=2000, database=None)
@given(
    st.lists(
        st.tuples(
            st.floats(allow_nan=False, allow_infinity=False, width=64),
            st.sampled_from(["repr", ".6f", ".3e", ".0f", ".4g", "+.10f"]),
        ),
        min_size=1,
        max_size=12,
    )
)
def test_values_equal_python_float(items: list[tuple[float, str]]) -> None:
    tokens = [repr(v) if spec == "repr" else format(v, spec) for v, spec in items]
    status, values = parse_rows(" ".join(tokens).encode(), 1, len(tokens))
    assert status in (OK, NOT_FAST)
    if status == OK:
        expected = [float(t) for t in tokens]
        assert values[0].tolist() == expected
        assert np.array_equal(np.signbit(values[0]), np.signbit(expected))


def test_every_large_shared_file_takes_the_compiled_path(data_dir: Path) -> None:
    large = [
        p for p in data_dir.rglob("*.bvh") if p.stat().st_size >= bvh_module.COMPILED_PARSE_BYTES
    ]
    assert len(large) >= 20
    declined = [p.name for p in large if bvh_module._parse_large(p.read_bytes(), str(p)) is None]
    assert declined == []


def test_compiled_and_general_paths_agree_on_the_large_shared_files(data_dir: Path) -> None:
    large = sorted(
        (p for p in data_dir.rglob("*.bvh") if p.stat().st_size >= bvh_module.COMPILED_PARSE_BYTES),
        key=lambda p: p.stat().st_size,
    )
    assert len(large) >= 20
    for path in large[-6:]:
        compiled = read_bvh(path, reader="compiled")
        general = read_bvh(path, reader="numpy")
        from_text = parse_bvh(path.read_text(), path, reader="compiled")
        assert np.array_equal(compiled.values, from_text.values), path
        assert np.array_equal(compiled.values, general.values), path
        assert compiled.frame_time == general.frame_time
        assert [j.channels for j in compiled.joints] == [j.channels for j in general.joints]
