"""Where the shared laser logs live: ``../shared/data/slam`` next to the checkout,
or the directory named by ``JISA_SLAM_DATA``."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[2]
FREIBURG = "freiburg-101-corrected.log.gz"


def slam_data_dir() -> Path:
    override = os.environ.get("JISA_SLAM_DATA")
    return Path(override) if override else REPO_ROOT.parent / "shared" / "data" / "slam"


def shared_freiburg() -> Path:
    """The shared Freiburg log; the calling test is skipped where it is not."""
    path = slam_data_dir() / FREIBURG
    if not path.exists():
        pytest.skip(f"shared laser log {FREIBURG} not found in {slam_data_dir()} "
                    "(set JISA_SLAM_DATA to its directory)")
    return path


@pytest.fixture
def freiburg_log() -> Path:
    return shared_freiburg()
