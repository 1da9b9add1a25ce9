"""``puppetcap eval occlusion``: the table and JSON on real clips, options, errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from puppetcap.cli import main
from puppetcap.evaluation.occlusion import hidden_sets


def _run(capsys, *args: str) -> tuple[int, str, str]:
    code = main(["eval", "occlusion", *args])
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def clips(data_dir: Path) -> list[str]:
    return [
        str(data_dir / "cmu/bvh/10_04.bvh"),
        str(data_dir / "bandai/dataset-1/data/dataset-1_kick_normal_001.bvh"),
    ]


def test_json_rows_without_noise_are_exact_for_single_hidden(clips: list[str], capsys) -> None:
    code, out, _ = _run(capsys, "--motions", *clips, "--noise", "0", "--frames", "3",
                        "--triples", "4", "--json")  # fmt: skip
    assert code == 0
    rows = json.loads(out)["rows"]
    assert {r["hidden"] for r in rows} == {0, 1, 2, 3}
    assert {r["method"] for r in rows} == {"paper", "general"}
    assert set(rows[0]) == {"hidden", "method", "state", "count", "median_deg", "p95_deg"}
    by = {(r["hidden"], r["method"], r["state"]): r for r in rows}
    # 2 clips x 3 frames x 10 joints, all observed, exact
    assert by[(0, "general", "observed")]["count"] == 60
    assert by[(0, "general", "observed")]["p95_deg"] < 1e-6
    # every single marker: 10 hidden sets; leaves (4 of them) are unknown
    single = by[(1, "general", "inferred")]
    assert single["p95_deg"] < 1e-6 and single["count"] > 0
    assert by[(1, "general", "unknown")]["median_deg"] is None
    assert by[(1, "general", "unknown")]["count"] == 2 * 3 * 4
    total_1 = sum(r["count"] for r in rows if r["hidden"] == 1 and r["method"] == "general")
    assert total_1 == 2 * 3 * 10 * 10
    # the paper's closed forms are counted only where they apply: fewer hidden sets
    total_paper_2 = sum(r["count"] for r in rows if r["hidden"] == 2 and r["method"] == "paper")
    total_general_2 = sum(r["count"] for r in rows if r["hidden"] == 2 and r["method"] == "general")
    assert 0 < total_paper_2 < total_general_2 == 2 * 3 * 45 * 10
    assert by[(1, "paper", "inferred")]["p95_deg"] < 1e-6
    # 3 hidden: a sample of 4 triples per frame
    total_3 = sum(r["count"] for r in rows if r["hidden"] == 3 and r["method"] == "general")
    assert total_3 == 2 * 3 * 4 * 10


def test_noise_gives_degrees_of_error_and_the_seed_repeats(
    clips: list[str], capsys, tmp_path: Path
) -> None:
    args = ["--motions", clips[0], "--frames", "3", "--triples", "2", "--json", "--seed", "5"]
    _, first, _ = _run(capsys, *args)
    _, again, _ = _run(capsys, *args)
    _, other, _ = _run(capsys, *args[:-1], "6")
    assert first == again and first != other
    rows = json.loads(first)["rows"]
    observed = next(r for r in rows if (r["hidden"], r["state"]) == (0, "observed"))
    assert 0.3 < observed["median_deg"] < 5.0
    plot = tmp_path / "occ.png"
    code, out, _ = _run(capsys, "--motions", clips[0], "--frames", "2", "--triples", "2",
                        "--plot", str(plot))  # fmt: skip
    assert code == 0 and plot.stat().st_size > 1000
    assert "hidden" in out and "inferred" in out and "1 mm and 1 deg RMS" in out.replace("\n", " ")


def test_bad_options_are_one_line_exit_2(tmp_path: Path, capsys) -> None:
    code, _, err = _run(capsys, "--motions", str(tmp_path), "--noise", "1,x")
    assert (
        code == 2
        and err.strip() == "--noise: expected MM,DEG (two non-negative numbers), found '1,x'"
    )
    code, _, err = _run(capsys, "--motions", str(tmp_path))
    assert code == 2 and err.strip().startswith("--motions: no motion files found")


def test_hidden_sets_sample_without_repeats() -> None:
    rng = np.random.default_rng(0)
    assert len(hidden_sets(10, 2, rng, 5)) == 45
    triples = hidden_sets(10, 3, rng, 20)
    assert len(triples) == len(set(triples)) == 20 and all(len(t) == 3 for t in triples)


def test_continuous_mode_predicts_hidden_leaves(clips: list[str], capsys) -> None:
    code, out, _ = _run(capsys, "--motions", *clips, "--frames", "6", "--triples", "2",
                        "--continuous", "--json")  # fmt: skip
    assert code == 0
    rows = json.loads(out)["rows"]
    by = {(r["hidden"], r["method"], r["state"]): r for r in rows}
    # 4 leaves (forearms, shins) x 2 clips x 6 tracked frames, all predicted from the prior
    assert by[(1, "general", "predicted")]["count"] == 4 * 2 * 6
    assert (1, "general", "unknown") not in by
    # 6 frames at 30 fps: the prediction is still close; inferred joints as in keyframes
    assert by[(1, "general", "predicted")]["median_deg"] < 15
    assert by[(1, "general", "inferred")]["median_deg"] < 3
