"""The benchmark photographs shipped inside scikit-image, brought to the benchmark size.

The standard benchmark (Cho et al. 2010) uses 672x504 photographs cut into 432
pieces of 28 px. The scikit-image photographs have other sizes and aspect
ratios: each is centre-cropped to the aspect ratio of the target and resized
with area interpolation, so nothing is stretched.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.puzzle.errors import PuzzleInputError

#: Colour photographs available in the scikit-image wheel without a download.
SKIMAGE_PHOTOGRAPHS: tuple[str, ...] = (
    "astronaut",
    "chelsea",
    "coffee",
    "rocket",
    "stereo_motorcycle",
    "hubble_deep_field",
    "retina",
    "immunohistochemistry",
)

#: Benchmark size, (width, height).
BENCHMARK_SIZE = (672, 504)


def skimage_photograph(name: str) -> NDArray[np.uint8]:
    """The named scikit-image photograph at its native size (first view of stereo pairs)."""
    if name not in SKIMAGE_PHOTOGRAPHS:
        known = ", ".join(SKIMAGE_PHOTOGRAPHS)
        raise PuzzleInputError(f"unknown scikit-image photograph {name!r} (known: {known})")
    try:
        import skimage.data
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise PuzzleInputError(
            "scikit-image is not installed (pip install scikit-image)"
        ) from exc
    image = getattr(skimage.data, name)()
    if isinstance(image, tuple):
        image = image[0]
    return np.asarray(image, dtype=np.uint8)


def fit_to(image: NDArray[Any], width: int, height: int) -> NDArray[Any]:
    """Centre-crop ``image`` to the aspect ratio ``width:height`` and resize it to that size."""
    import cv2

    h, w = image.shape[:2]
    if min(h * width // height, w * height // width, h, w) < 1:
        raise PuzzleInputError(f"an image of {w}x{h} px is too small to crop to "
                               f"{width}:{height}")
    if w * height > h * width:
        new_w = h * width // height
        x0 = (w - new_w) // 2
        image = image[:, x0 : x0 + new_w]
    else:
        new_h = w * height // width
        y0 = (h - new_h) // 2
        image = image[y0 : y0 + new_h]
    return np.asarray(
        cv2.resize(np.ascontiguousarray(image), (width, height), interpolation=cv2.INTER_AREA)
    )


def fit_for_puzzle(image: NDArray[Any], width: int, height: int, piece_size: int
                   ) -> NDArray[Any]:
    """`fit_to` for an image to be cut into pieces of `piece_size` px: an image that
    does not make a puzzle at its own size (fewer than 2x2 pieces) is refused with the
    message the solver gives, rather than blown up into one."""
    from agents.puzzle.pieces import grid_shape

    h, w = image.shape[:2]
    grid_shape(h, w, piece_size)
    return fit_to(image, width, height)
