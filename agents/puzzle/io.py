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
    if p.is_dir():
        raise PuzzleInputError(f"{p} is a directory, not an image")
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
    check_writable_image(p)
    try:
        ok = cv2.imwrite(str(p), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    except cv2.error:
        ok = False
    if not ok:
        raise PuzzleInputError(f"{p}: cannot write the image (check the directory and extension)")


def check_writable_image(path: str | Path) -> None:
    """Say precisely why an image cannot be written there, before any work is done."""
    import cv2

    p = Path(path)
    if p.is_dir():
        raise PuzzleInputError(f"{p}: cannot write the image: it is a directory")
    if not p.parent.is_dir():
        raise PuzzleInputError(f"{p}: cannot write the image: no such directory {p.parent}")
    if not cv2.haveImageWriter(str(p)):
        raise PuzzleInputError(f"{p}: cannot write the image: no image format for the "
                               f"extension {p.suffix or '(none)'} (use .png or .jpg)")
