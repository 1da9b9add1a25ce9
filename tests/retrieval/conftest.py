"""A motion database of all the shared data, built once per test session."""

from __future__ import annotations

from pathlib import Path

import pytest

from puppetcap.motiondb.build import BuildReport, build_database
from puppetcap.motiondb.storage import MotionDb
from puppetcap.retrieval.search import SearchEngine


@pytest.fixture(scope="session")
def shared_build(data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> BuildReport:
    """``db build`` of the CMU BVH, CMU ASF/AMC and Bandai Namco data."""
    out = tmp_path_factory.mktemp("motiondb") / "shared.db"
    return build_database(
        [data_dir / "cmu" / "bvh", data_dir / "cmu" / "asfamc", data_dir / "bandai"], out
    )


@pytest.fixture(scope="session")
def shared_db(shared_build: BuildReport) -> MotionDb:
    """The shared database, loaded."""
    return MotionDb(shared_build.path)


@pytest.fixture(scope="session")
def engine(shared_db: MotionDb) -> SearchEngine:
    """A search engine over the shared database that always prunes (never compares all)."""
    return SearchEngine(shared_db, direct_below=0)
