from __future__ import annotations

import itertools
from collections.abc import Iterator
from pathlib import Path

import pytest

from .harness import BusHarness

_count = itertools.count()


@pytest.fixture
def bus(tmp_path: Path) -> Iterator[BusHarness]:
    h = BusHarness(tmp_path, f"t{next(_count)}")
    try:
        yield h
    finally:
        h.close()
