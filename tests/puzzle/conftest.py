"""Small puzzles from a textured photograph shipped with scikit-image."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

skimage_data = pytest.importorskip("skimage.data")


@pytest.fixture(scope="session")
def photo() -> NDArray[np.uint8]:
    """A 168x224 px textured crop of the astronaut photograph (6x8 pieces of 28 px)."""
    image = np.asarray(skimage_data.astronaut(), dtype=np.uint8)
    return np.ascontiguousarray(image[40:208, 150:374])
