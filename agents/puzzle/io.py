"""Reading and writing images (OpenCV). The only module of the puzzle agent that touches files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from agents.puzzle.errors import PuzzleInputError


def load_image(path: str | Path) -> NDArray[np.generic]:
    """Read PNG/JPEG/TIFF/... as RGB or grey, 8 or 16 bit per channel, channels last."""
    import cv2

    p = Path(path)
    if not p.is_file():
        raise PuzzleInputError(f"{p}: no such file")
    data = np.fromfile(p, dtype=np.uint8)
    image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if image is None:
        raise PuzzleInputError(f"{p}: not an image that can be read (PNG, JPEG, TIFF, ...)")
    if image.dtype not in (np.uint8, np.uint16, np.float32):
        raise PuzzleInputError(f"{p}: unsupported pixel type {image.dtype}")
    if image.ndim == 3 and image.shape[2] == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    elif image.ndim == 3 and image.shape[2] == 4:
        image = cv2.cvtColor(image, cv2.COLOR_BGRA2RGB)
    elif image.ndim not in (2, 3):
        raise PuzzleInputError(f"{p}: unsupported image layout {image.shape}")
    return np.asarray(image)


def save_image(path: str | Path, rgb: NDArray[np.uint8]) -> None:
    """Write a uint8 RGB image; the format follows the file extension."""
    import cv2

    p = Path(path)
    try:
        ok = cv2.imwrite(str(p), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    except cv2.error:
        ok = False
    if not ok:
        raise PuzzleInputError(f"{p}: cannot write the image (check the directory and extension)")
