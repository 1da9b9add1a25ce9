"""The compiled MOTION reader gives bit for bit what ``float(token)`` gives, on hard numbers.

Adversarial tokens: long mantissas, 17 and more significant digits, leading zeros,
exponents near and far past the fast path's 10**22, subnormals down to 5e-324, -0.0,
``+`` signs, ``.5`` and ``5.``, the 2**53 boundary. Each is read by
:func:`puppetcap.formats.bvh_numbers.parse_rows` (fast path, or ``float()`` for the
numbers it hands over) and by both readers of :func:`puppetcap.formats.bvh.parse_bvh`.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from puppetcap.formats.bvh import parse_bvh, read_bvh
from puppetcap.formats.bvh_numbers import MALFORMED, NOT_FAST, OK, parse_rows
from puppetcap.formats.errors import BvhParseError

HARD_TOKENS = [
    "-0.0",
    "-0",
    "+0.000",
    "1e-320",
    "-4.9e-324",
    "2.4703282292062328e-324",  # just above half the smallest subnormal: rounds up
    "2.2250738585072011e-308",  # the largest subnormal, nearly
    "2.2250738585072014e-308",  # the smallest normal
    "1.7976931348623157e308",
    "9007199254740992",  # 2**53: still the fast path
    "9007199254740993",  # 2**53 + 1: rounds to even
    "900719925474099.3",
    "0.30000000000000004441",
    "123456789012345678901234567890",
    "0.1000000000000000055511151231257827",
    "000000000000000000000001.5",
    "1e22",
    "1e23",
    "8.98846567431158e307",
    "123456789e-22",
    "123456789e-23",
    "+.5",
    ".5",
    "5.",
    "-5.e3",
    "1E+0",
    "3e0000000000000000000000001",
    "0e99999999999",
    "1e-99999999999",
    "7.0e-10",
]


def _bits(values: np.ndarray) -> list[int]:
    return np.ascontiguousarray(values, dtype=np.float64).view(np.uint64).ravel().tolist()


def _expected_bits(tokens: list[str]) -> list[int]:
    return _bits(np.array([float(t) for t in tokens]))


def test_hard_tokens_equal_float() -> None:
    text = " ".join(HARD_TOKENS).encode()
    status, values = parse_rows(text, 1, len(HARD_TOKENS), max_slow=len(HARD_TOKENS))
    assert status == OK
    assert _bits(values) == _expected_bits(HARD_TOKENS)


def test_fast_path_alone_declines_rather_than_guess() -> None:
    """Without ``max_slow``, numbers off the fast path make it decline, never approximate."""
    status, _ = parse_rows(b"1e-320 2\n", 1, 2)
    assert status == NOT_FAST
    status, values = parse_rows(b"9007199254740992 -0.0 .5 5. +7\n", 1, 5)
    assert status == OK
    assert _bits(values) == _expected_bits(["9007199254740992", "-0.0", ".5", "5.", "+7"])


def test_more_slow_numbers_than_allowed_is_not_fast() -> None:
    assert parse_rows(b"1e-320 1e-321 1e-322\n", 1, 3, max_slow=2)[0] == NOT_FAST
    assert parse_rows(b"1e-320 1e-321 1e-322\n", 1, 3, max_slow=3)[0] == OK


@pytest.mark.parametrize("token", ["1e999", "-1e400", "18e307"])
def test_an_infinite_value_is_malformed(token: str) -> None:
    assert math.isinf(float(token))
    assert parse_rows(f"1 {token}\n".encode(), 1, 2, max_slow=4)[0] == MALFORMED


_DIGITS = st.text(alphabet="0123456789", min_size=0, max_size=26)


@st.composite
def number_tokens(draw: st.DrawFn) -> str:
    """A decimal token float() accepts, biased to the hard cases."""
    kind = draw(st.integers(0, 3))
    if kind == 0:
        return draw(st.sampled_from(HARD_TOKENS))
    if kind == 1:
        value = draw(st.floats(allow_nan=False, allow_infinity=False, allow_subnormal=True))
        return draw(st.sampled_from([repr(value), f"{value:.17g}", f"{value:+.25e}"]))
    sign = draw(st.sampled_from(["", "", "-", "+"]))
    whole = draw(_DIGITS)
    point = draw(st.sampled_from(["", "."]))
    fraction = draw(_DIGITS) if point else ""
    if not (whole + fraction):
        whole = "0"
    exponent = ""
    if draw(st.booleans()):
        exponent = draw(st.sampled_from("eE")) + draw(st.sampled_from(["", "+", "-"]))
        exponent += str(draw(st.one_of(st.integers(0, 30), st.integers(0, 400))))
    return sign + whole + point + fraction + exponent


@settings(max_examples=400, deadline=None, database=None)
@given(
    st.lists(number_tokens(), min_size=1, max_size=24),
    st.integers(1, 3),
    st.sampled_from([" ", "\t", "  ", " \t "]),
    st.sampled_from(["\n", "\r\n", " \n", "\n\n"]),
)
def test_values_equal_float_bit_for_bit(
    tokens: list[str], n_rows: int, separator: str, line_end: str
) -> None:
    finite = [t for t in tokens if math.isfinite(float(t))]
    if not finite:
        return
    rows = [finite] * n_rows
    text = line_end.join(separator.join(row) for row in rows) + line_end
    status, values = parse_rows(text.encode(), n_rows, len(finite), max_slow=len(finite) * n_rows)
    assert status == OK
    assert _bits(values) == _expected_bits(finite) * n_rows
    # The fast path alone either agrees or declines.
    status, values = parse_rows(text.encode(), n_rows, len(finite))
    assert status in (OK, NOT_FAST)
    if status == OK:
        assert _bits(values) == _expected_bits(finite) * n_rows


HIERARCHY = """HIERARCHY
ROOT Hips
{
\tOFFSET 0 0 0
\tCHANNELS 3 Xposition Yposition Zposition
\tEnd Site
\t{
\t\tOFFSET 0 1 0
\t}
}
MOTION
Frames: {frames}
Frame Time: 0.0083333
"""


@settings(max_examples=60, deadline=None, database=None)
@given(st.lists(st.tuples(number_tokens(), number_tokens(), number_tokens()), min_size=1))
def test_both_bvh_readers_equal_float(frames: list[tuple[str, str, str]]) -> None:
    text = HIERARCHY.replace("{frames}", str(len(frames)))
    text += "".join(" ".join(frame) + "\n" for frame in frames)
    tokens = [t for frame in frames for t in frame]
    if not all(math.isfinite(float(t)) for t in tokens):
        with pytest.raises(BvhParseError, match="a finite number"):
            parse_bvh(text.encode(), reader="compiled")
        return
    expected = _expected_bits(tokens)
    assert _bits(parse_bvh(text.encode(), reader="compiled").values) == expected
    assert _bits(parse_bvh(text, reader="compiled").values) == expected
    assert _bits(parse_bvh(text.encode(), reader="numpy").values) == expected


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        (b"OFFSET", b"OFFSTE", "'OFFSET'"),  # in the hierarchy
        (b"Frame Time:", b"Frame Tim:", "'Frame Time:'"),  # in the MOTION header
        (b" 0 0 0 ", b" 0 0x0 ", "a finite number"),  # in a frame line
    ],
)
def test_errors_in_a_memory_mapped_file_are_located(
    data_dir: Path, tmp_path: Path, old: bytes, new: bytes, expected: str
) -> None:
    """read_bvh maps large files for the compiled reader; their errors still name the line."""
    source = data_dir / "cmu" / "bvh" / "01_01.bvh"
    raw = source.read_bytes()
    at = raw.index(old, raw.index(b"MOTION") if old == b" 0 0 0 " else 0)
    broken = tmp_path / "broken.bvh"
    broken.write_bytes(raw[:at] + new + raw[at + len(old) :])
    with pytest.raises(BvhParseError, match=expected) as error:
        read_bvh(broken, reader="compiled")
    assert error.value.line == raw[:at].count(b"\n") + 1
    compiled, general = read_bvh(source, reader="compiled"), read_bvh(source, reader="numpy")
    assert _bits(compiled.values) == _bits(general.values)


@pytest.mark.parametrize("start", [-1, 5])
def test_a_start_outside_the_text_is_refused(start: int) -> None:
    with pytest.raises(ValueError, match=r"start must be in 0\.\.4, got"):
        parse_rows(b"1 2\n", 1, 2, start=start)
