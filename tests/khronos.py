"""Test helper: the Khronos glTF validator (npm ``gltf-validator`` in ``tools/``, via node).

It lives with the tests because it needs the repository checkout (``tools/gltf-validator``,
installed by ``make install``), which an installed package does not have.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path
from typing import Any


def validator_script() -> Path:
    """The node script that runs the Khronos glTF validator (``tools/gltf-validator``)."""
    return Path(__file__).resolve().parents[1] / "tools" / "gltf-validator" / "validate.js"


def khronos_validate(path: str | Path) -> dict[str, Any]:
    """Validate a file with the Khronos glTF validator (npm ``gltf-validator``, via node).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    dict
        The validator's JSON report (``report["issues"]["numErrors"]`` etc.).

    Raises
    ------
    RuntimeError
        If node or the validator is not installed (``npm ci --prefix tools/gltf-validator``,
        done by ``make install``) or the validator cannot read the file.
    """
    script = validator_script()
    node = shutil.which("node")
    if node is None or not (script.parent / "node_modules" / "gltf-validator").is_dir():
        raise RuntimeError(
            f"{path}: the Khronos validator is not installed: needs node and "
            "'npm ci --prefix tools/gltf-validator'"
        )
    done = subprocess.run(
        [node, str(script), str(path)], capture_output=True, text=True, check=False, timeout=300
    )
    if done.returncode not in (0, 1):
        raise RuntimeError(f"{path}: validator failed: {done.stderr.strip()}")
    report: dict[str, Any] = json.loads(done.stdout)
    return report
