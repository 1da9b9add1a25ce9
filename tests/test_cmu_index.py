"""The CMU trial index: the real listing, labels.tsv, and bad input."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from puppetcap.data.cmu_index import (
    INDEX_NAME,
    CmuIndexError,
    default_index_path,
    normalize_trial_id,
    parse_cmu_index,
    parse_cmu_subjects,
    read_cmu_index,
    read_labels,
    subject_of,
    trials_of_subjects,
    write_labels,
)
from puppetcap.data.errors import DataError


def test_real_index_has_every_trial_line(data_dir: Path) -> None:
    path = data_dir / "cmu" / INDEX_NAME
    index = read_cmu_index(path)
    text = path.read_text(encoding="utf-8")
    trial_lines = re.findall(r"^(\d+_\d+)\t(.*)$", text, flags=re.M)
    assert len(index) == len(trial_lines) > 2000
    assert index["10_01"] == "soccer - kick ball"
    assert index["01_01"] == "playground - forward jumps, turn around"
    assert index["143_20"]  # three-digit subjects keep their id
    # Every id is canonical and every description is the line's text, whitespace-normalised.
    for trial, description in trial_lines:
        assert index[normalize_trial_id(trial)] == " ".join(description.split())
    # The header lines are not trials.
    assert all(re.fullmatch(r"\d{2,3}_\d{2}", t) for t in index)


def test_default_index_path_is_in_the_data_directory(data_dir: Path) -> None:
    assert default_index_path() == data_dir / "cmu" / INDEX_NAME
    assert default_index_path("/somewhere") == Path("/somewhere/cmu") / INDEX_NAME
    assert read_cmu_index() == read_cmu_index(data_dir / "cmu" / INDEX_NAME)


def test_subjects_and_their_trials(data_dir: Path) -> None:
    path = data_dir / "cmu" / INDEX_NAME
    index = read_cmu_index(path)
    subjects = parse_cmu_subjects(path.read_text(encoding="utf-8"))
    assert subjects[10] == "kick soccer ball"
    assert trials_of_subjects(index, [11]) == ["11_01"]
    assert trials_of_subjects(index, [2])[:3] == ["02_01", "02_02", "02_03"]
    assert all(subject_of(t) == 1 for t in trials_of_subjects(index, [1]))
    with pytest.raises(DataError, match="subject 4 has no trials"):
        trials_of_subjects(index, [4])


@pytest.mark.parametrize(
    ("text", "expected"), [("2_1", "02_01"), ("02_01", "02_01"), (" 143_20 ", "143_20")]
)
def test_trial_ids_are_normalised(text: str, expected: str) -> None:
    assert normalize_trial_id(text) == expected


@pytest.mark.parametrize("text", ["2-1", "02", "_01", "a_01", "1234_01", "02_01_03", ""])
def test_bad_trial_ids_are_rejected(text: str) -> None:
    with pytest.raises(DataError, match="expected a trial id like 02_01") as info:
        normalize_trial_id(text)
    assert info.value.token == text


def test_duplicate_and_empty_index_are_errors() -> None:
    with pytest.raises(CmuIndexError) as info:
        parse_cmu_index("header\n\n01_01\ta\n01_02\tb\n1_1\tagain\n", "idx.txt")
    assert info.value.line == 5
    assert info.value.token == "01_01"
    assert str(info.value).startswith("idx.txt:5: ")
    assert isinstance(info.value, ValueError)
    with pytest.raises(CmuIndexError, match="found none"):
        parse_cmu_index("only a header\n")


def test_labels_round_trip(tmp_path: Path) -> None:
    labels = {"10_01": "soccer - kick ball", "02_01": "walk", "143_20": "catch\tand throw"}
    path = tmp_path / "labels.tsv"
    write_labels(path, labels)
    lines = path.read_text().splitlines()
    assert lines[0] == "trial\tdescription"
    assert [line.split("\t")[0] for line in lines[1:]] == ["02_01", "10_01", "143_20"]
    back = read_labels(path)
    assert back == {**labels, "143_20": "catch and throw"}
    path.write_text("trial\tdescription\nnot a line\n")
    with pytest.raises(CmuIndexError) as info:
        read_labels(path)
    assert info.value.line == 2


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    cut=st.integers(0, 4000),
    junk=st.text(max_size=30),
    at=st.integers(0, 4000),
)
def test_mutated_index_parses_or_raises_cmu_index_error(
    data_dir: Path, cut: int, junk: str, at: int
) -> None:
    head = (data_dir / "cmu" / INDEX_NAME).read_text(encoding="utf-8")[:4000]
    text = head[:at] + junk + head[at:cut]
    try:
        index = parse_cmu_index(text, "idx")
    except CmuIndexError as error:
        assert error.path == "idx"
        return
    assert all(re.fullmatch(r"\d{2,3}_\d{2,3}", t) for t in index)
