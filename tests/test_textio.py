"""The one reader for text inputs (puppetcap.textio): every problem as one line."""

from __future__ import annotations

from pathlib import Path

import pytest

from puppetcap.textio import TextInputError, read_json, read_text, read_yaml


def test_wrong_encoding_names_line_and_byte(tmp_path: Path) -> None:
    path = tmp_path / "t.json"
    path.write_bytes(b'{\n "a":\n "\xff"}')
    with pytest.raises(TextInputError) as info:
        read_json(path, "a track file")
    message = str(info.value)
    assert message == f"{path}:3: not UTF-8 text (byte 0xff at offset 10); expected a track file"


def test_utf16_and_nul_bytes_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "t.yaml"
    path.write_bytes("a: 1\n".encode("utf-16"))
    with pytest.raises(TextInputError, match="not UTF-8"):
        read_yaml(path)
    path.write_bytes(b"a: 1\x00\n")
    with pytest.raises(TextInputError, match="NUL byte"):
        read_text(path)


def test_bom_is_dropped_and_malformed_content_has_its_line(tmp_path: Path) -> None:
    path = tmp_path / "t.json"
    path.write_bytes(b"\xef\xbb\xbf[1, 2]")
    assert read_json(path) == [1, 2]
    path.write_text("[1,\n 2,,]")
    with pytest.raises(TextInputError, match=r"t\.json:2: not valid JSON"):
        read_json(path)
    path.write_text("[" * 100000 + "]" * 100000)
    with pytest.raises(TextInputError, match="nested too deeply"):
        read_json(path)
    path.write_text("a: [1, 2\nb: 3\n")
    with pytest.raises(TextInputError, match="not valid YAML"):
        read_yaml(path)


def test_folder_and_missing_file(tmp_path: Path) -> None:
    with pytest.raises(TextInputError, match="is a folder; expected a rig file"):
        read_text(tmp_path, "a rig file")
    with pytest.raises(TextInputError, match="no such file"):
        read_text(tmp_path / "nope.yaml", "a rig file")
