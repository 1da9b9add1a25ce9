"""Shared fixtures: the real data directory (never skipped) and a scratch directory."""

from __future__ import annotations

from pathlib import Path

import pytest

from puppetcap.paths import resolve_data_dir


@pytest.fixture(scope="session")
def data_dir() -> Path:
    """``../shared/data`` (or ``$PUPPETCAP_DATA``); a test that needs it fails if it is absent."""
    path = resolve_data_dir()
    if not (path / "cmu").is_dir():
        pytest.fail(f"shared data not found at {path}; set PUPPETCAP_DATA")
    return path
