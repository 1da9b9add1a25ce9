"""The import contract (``lint-imports``, in ``make lint``) holds, and it catches a breach.

The contract lives in ``pyproject.toml`` (``[tool.importlinter]``): the layers of
docs/DEVELOPING.md, counting imports inside functions, and no import cycle between the
modules of any package. These tests run import-linter on the real package and on a copy
of it with one forbidden import added.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "src" / "puppetcap"
LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")


def _run(root: Path) -> subprocess.CompletedProcess[str]:
    """``lint-imports`` on the package under ``root/src`` with the repository's contract."""
    return subprocess.run(
        [str(LINT_IMPORTS), "--config", str(root / "pyproject.toml"), "--no-cache"],
        cwd=root,
        env={"PYTHONPATH": str(root / "src"), "PATH": str(LINT_IMPORTS.parent)},
        capture_output=True,
        text=True,
        check=False,
    )


@pytest.fixture
def package_copy(tmp_path: Path) -> Path:
    """A copy of the package and the contract, to add forbidden imports to."""
    shutil.copytree(PACKAGE, tmp_path / "src" / "puppetcap", ignore=shutil.ignore_patterns("*.pyc"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    return tmp_path


def test_the_package_keeps_the_contract() -> None:
    result = _run(ROOT)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "2 kept, 0 broken" in result.stdout


def test_every_top_level_module_is_in_a_layer() -> None:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    layers = next(c for c in config["contracts"] if c["type"] == "layers")["layers"]
    named = {m.strip("() ") for layer in layers for m in layer.split("|")}
    present = {
        f"puppetcap.{p.stem}"
        for p in PACKAGE.iterdir()
        if (p.is_dir() and (p / "__init__.py").exists())
        or (p.suffix == ".py" and p.stem not in ("__init__", "__main__"))
    }
    assert present <= named, f"not in any layer: {sorted(present - named)}"


def test_importing_the_studio_from_capture_breaks_the_layers(package_copy: Path) -> None:
    """An ``import puppetcap.sim`` inside a function of a capture module is caught."""
    module = package_copy / "src" / "puppetcap" / "capture" / "filters.py"
    module.write_text(module.read_text() + "\n\ndef _breach() -> None:\n    import puppetcap.sim\n")
    result = _run(package_copy)
    assert result.returncode == 1
    assert "puppetcap.capture is not allowed to import puppetcap.sim" in result.stdout
    assert "puppetcap.capture.filters -> puppetcap.sim" in result.stdout


def test_capture_and_pose_stay_independent(package_copy: Path) -> None:
    module = package_copy / "src" / "puppetcap" / "pose" / "euler.py"
    module.write_text(module.read_text() + "\nfrom puppetcap.capture import camera as _camera\n")
    result = _run(package_copy)
    assert result.returncode == 1
    assert "puppetcap.pose is not allowed to import puppetcap.capture" in result.stdout


def test_a_cycle_between_modules_of_a_package_is_caught(package_copy: Path) -> None:
    """``rig.model`` importing ``rig.calibrate`` (which imports ``rig.model``) is a cycle."""
    module = package_copy / "src" / "puppetcap" / "rig" / "model.py"
    module.write_text(
        module.read_text() + "\n\ndef _cycle() -> None:\n    import puppetcap.rig.calibrate\n"
    )
    result = _run(package_copy)
    assert result.returncode == 1
    assert "No import cycles" in result.stdout and "BROKEN" in result.stdout
