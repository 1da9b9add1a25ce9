"""``puppetcap eval tracking``: scores against the virtual studio's ground truth."""

from __future__ import annotations

import json
from pathlib import Path

from puppetcap.cli import main


def test_eval_tracking_json_rows(data_dir: Path, capsys) -> None:
    clip = data_dir / "cmu/bvh/10_04.bvh"
    code = main(["eval", "tracking", str(clip), "--frames", "8", "--hidden", "0,2", "--json"])
    assert code == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert [r["hidden"] for r in rows] == [0, 2]
    clear, covered = rows
    assert clear["frames"] == covered["frames"] == 8
    assert clear["detection_rate"] > 0.95 and clear["false_detections"] == 0
    assert covered["false_detections"] == 0
    assert 0 < clear["median_deg"] < 5 and clear["p95_deg"] >= clear["median_deg"]
    # two covered markers: fewer joints known from markers alone, none detected falsely
    assert covered["coverage"] <= clear["coverage"]
    assert {"detection_rate", "false_detections", "median_deg", "p95_deg"} <= set(covered)


def test_eval_tracking_bad_options(tmp_path: Path, capsys) -> None:
    assert main(["eval", "tracking", "--hidden", "two"]) == 2
    assert "--hidden" in capsys.readouterr().err
    assert main(["eval", "tracking", "--rig", "humanoid-10,"]) == 2
    assert "--rig: expected comma-separated rig names" in capsys.readouterr().err
    assert main(["eval", "tracking", str(tmp_path / "missing.bvh")]) == 2
