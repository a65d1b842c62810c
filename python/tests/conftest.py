"""Shared fixtures. Real-data tests need COSMO_DATA (the shared/data folder:
matterport/connectivity, R2R, REVERIE, bert); without it they are skipped
with the same reason the Rust suite gives. `.ci/run` sets it."""

import os
from pathlib import Path

import pytest

REAL_DATA_REASON = "needs COSMO_DATA (real data)"


def _data_dir():
    d = os.environ.get("COSMO_DATA")
    return Path(d) if d else None


@pytest.fixture(scope="session")
def data():
    """The real-data folder, or skip."""
    d = _data_dir()
    if d is None or not d.is_dir():
        pytest.skip(REAL_DATA_REASON)
    return d


@pytest.fixture(scope="session")
def connectivity(data):
    """The 90 Matterport3D navigation graphs."""
    return data / "matterport" / "connectivity"


requires_data = pytest.mark.skipif(
    _data_dir() is None, reason=REAL_DATA_REASON
)
