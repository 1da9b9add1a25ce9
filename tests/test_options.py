"""Checked numeric options and allocation estimates (puppetcap.options)."""

from __future__ import annotations

import argparse

import pytest

from puppetcap.options import (
    OptionError,
    check_allocation,
    check_float,
    check_int,
    float_option,
    format_bytes,
    int_option,
    memory_limit,
    parse_bytes,
    parse_size,
)


@pytest.mark.parametrize("text", ["nan", "inf", "-inf", "0", "-1", "1e9", "abc", ""])
def test_float_option_refuses_what_is_out_of_bounds(text: str) -> None:
    parse = float_option(0.0, 1000.0, low_open=True)
    with pytest.raises(argparse.ArgumentTypeError, match="above 0 and at most 1000"):
        parse(text)


def test_float_option_accepts_bounds() -> None:
    parse = float_option(0.0, 1000.0, low_open=True)
    assert parse("1000") == 1000.0
    assert parse(" 0.5 ") == 0.5


@pytest.mark.parametrize("text", ["0", "-1", "1.5", "abc", "99999999999999999999"])
def test_int_option_refuses(text: str) -> None:
    with pytest.raises(argparse.ArgumentTypeError, match="from 1 to 8"):
        int_option(1, 8)(text)


def test_check_numbers_name_the_field() -> None:
    assert check_int(3, "frames", 0, 5) == 3
    with pytest.raises(OptionError, match="frames: expected an integer from 0 to 5, found 6"):
        check_int(6, "frames", 0, 5)
    with pytest.raises(OptionError, match="expected an integer"):
        check_int(True, "frames")
    with pytest.raises(OptionError, match="fps: expected"):
        check_float(float("nan"), "fps", 0.0)


def test_parse_size() -> None:
    assert parse_size("640x480") == (640, 480)
    for text in ("0x0", "8193x16", "abc", "64x64x64", "1" * 12 + "x1"):
        with pytest.raises(OptionError, match="--size"):
            parse_size(text)
    with pytest.raises(OptionError, match="even"):
        parse_size("65x64", even=True)


def test_allocation_refused_with_estimate_and_limit(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PUPPETCAP_MEMORY_LIMIT", "1G")
    assert memory_limit() == 1024**3
    check_allocation(1024**3, "fits")
    with pytest.raises(OptionError, match=r"would take about 2\.0 GiB; the limit is 1\.0 GiB"):
        check_allocation(2 * 1024**3, "--fps 1e9")
    with pytest.raises(OptionError):
        check_allocation(float("inf"), "infinite")
    assert parse_bytes("512M") == 512 * 1024**2
    assert format_bytes(1536) == "1.5 KiB"
