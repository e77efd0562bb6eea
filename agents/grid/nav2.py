"""Maps in the ROS way: the ``map.pgm`` + ``map.yaml`` pair of nav2's ``map_server``.

The YAML names the image, its ``resolution`` (metres per cell), its ``origin``
``[x, y, yaw]`` (the world pose of the image's lower-left corner: exactly a
``GridGeometry``'s ``x0``, ``y0``; yaw 0), ``negate``, ``occupied_thresh`` and
``free_thresh``. The image is a binary PGM (P5) with map_server's trinary values, as
nav2's map_saver writes them: 0 occupied, 254 free, 205 unknown; its first row is the
map's top (the grid's last row: row index = y grows north, image rows grow down).

Reading follows map_server: a pixel's occupancy probability is ``(255 - v) / 255``
(``v / 255`` with ``negate: 1``); above ``occupied_thresh`` it is occupied, below
``free_thresh`` free, else unknown (mode ``trinary``, the default). Mode ``scale`` keeps
the values between the thresholds as ``99 * (p - free) / (occupied - free)``; mode
``raw`` takes the pixel value as the cell value (255 unknown).

Numbers are written with Python's shortest round-tripping repr, so that the YAML read
back gives the grid's geometry bit for bit.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from agents.grid.geometry import FREE, OCCUPIED, UNKNOWN, Grid, GridGeometry

#: map_saver's pixel values (negate 0) and its thresholds
OCCUPIED_PIXEL, FREE_PIXEL, UNKNOWN_PIXEL = 0, 254, 205
OCCUPIED_THRESH, FREE_THRESH = 0.65, 0.196
#: A cell at or above this value is occupied (as `occupancy_image` reads a grid).
OCCUPIED_AT = 50


class Nav2MapError(ValueError):
    """A map.yaml / image pair that does not read as a map."""


def map_pixels(grid: Grid) -> NDArray[np.uint8]:
    """The PGM's pixels of an occupancy grid (``-1`` unknown, ``0`` free, ``>= 50``
    occupied, anything else unknown), top row first."""
    img = np.full(grid.shape, UNKNOWN_PIXEL, np.uint8)
    img[grid == 0] = FREE_PIXEL
    img[grid >= OCCUPIED_AT] = OCCUPIED_PIXEL
    return np.ascontiguousarray(img[::-1])


def encode_pgm(pixels: NDArray[np.uint8]) -> bytes:
    """A binary (P5) PGM of 8-bit pixels, rows x cols, first row on top."""
    rows, cols = pixels.shape
    return f"P5\n{cols} {rows}\n255\n".encode("ascii") + np.ascontiguousarray(
        pixels, dtype=np.uint8).tobytes()


def decode_pgm(data: bytes, source: str = "<pgm>") -> NDArray[np.uint8]:
    """The pixels of a binary (P5) or plain (P2) PGM with 8-bit values."""
    fields: list[bytes] = []
    pos = 0
    # magic, width, height, maxval: whitespace separated, '#' comments to the line's end
    while len(fields) < 4:
        m = re.compile(rb"\s*(?:#[^\n]*\n\s*)*(\S+)").match(data, pos)
        if m is None:
            raise Nav2MapError(f"{source}: not a PGM image (its header ends early)")
        fields.append(m.group(1))
        pos = m.end()
    magic = fields[0]
    if magic not in (b"P5", b"P2"):
        raise Nav2MapError(f"{source}: not a PGM image (magic {magic[:8]!r}; P5 or P2)")
    try:
        cols, rows, maxval = (int(f) for f in fields[1:])
    except ValueError:
        raise Nav2MapError(f"{source}: not a PGM image (width, height, maxval)") from None
    if cols <= 0 or rows <= 0 or not 0 < maxval < 256:
        raise Nav2MapError(f"{source}: a {cols} x {rows} PGM with maxval {maxval} (8-bit "
                           "images only)")
    if magic == b"P5":
        body = data[pos + 1:pos + 1 + rows * cols]  # one whitespace byte after maxval
        if len(body) != rows * cols:
            raise Nav2MapError(f"{source}: the image ends early ({len(body)} of {rows * cols} "
                               "pixels)")
        px = np.frombuffer(body, dtype=np.uint8).reshape(rows, cols).astype(np.int64)
    else:
        values = data[pos:].split()
        if len(values) < rows * cols:
            raise Nav2MapError(f"{source}: the image ends early ({len(values)} of "
                               f"{rows * cols} pixels)")
        try:
            px = np.array([int(v) for v in values[:rows * cols]],
                          dtype=np.int64).reshape(rows, cols)
        except ValueError:
            raise Nav2MapError(f"{source}: a pixel is not a number") from None
    if maxval != 255:
        px = np.rint(np.minimum(px, maxval) * 255.0 / maxval).astype(np.int64)
    return np.clip(px, 0, 255).astype(np.uint8)


def _number(v: float) -> str:
    return repr(float(v))


def map_yaml(geometry: GridGeometry, image: str = "map.pgm") -> str:
    """The map.yaml of a grid of this geometry whose image is ``image``."""
    return (f"image: {image}\n"
            "mode: trinary\n"
            f"resolution: {_number(geometry.delta)}\n"
            f"origin: [{_number(geometry.x0)}, {_number(geometry.y0)}, 0.0]\n"
            "negate: 0\n"
            f"occupied_thresh: {OCCUPIED_THRESH}\n"
            f"free_thresh: {FREE_THRESH}\n")


def write_map(directory: str | Path, grid: Grid, geometry: GridGeometry,
              name: str = "map") -> tuple[Path, Path]:
    """Write ``NAME.pgm`` and ``NAME.yaml`` into ``directory`` (created if need be);
    returns their paths (yaml, pgm)."""
    if grid.shape != (geometry.rows, geometry.cols):
        raise ValueError(f"a {grid.shape[0]} x {grid.shape[1]} grid is not of its geometry "
                         f"({geometry.rows} x {geometry.cols})")
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    pgm, yml = d / f"{name}.pgm", d / f"{name}.yaml"
    pgm.write_bytes(encode_pgm(map_pixels(grid)))
    yml.write_text(map_yaml(geometry, pgm.name), encoding="utf-8")
    return yml, pgm


def parse_map_yaml(text: str, source: str = "<map.yaml>") -> dict[str, object]:
    """map.yaml's keys: a flat mapping of scalars and one flow list (``origin``), as
    map_server's files are; quoted strings and comments allowed."""
    out: dict[str, object] = {}
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.split(" #")[0].rstrip() if not raw.lstrip().startswith("#") else ""
        if not line.strip() or line.strip() == "---":
            continue
        key, colon, value = line.partition(":")
        if not colon or key != key.strip() or not key:
            raise Nav2MapError(f"{source}: line {number} is not 'key: value' ({raw.strip()!r})")
        value = value.strip()
        if value.startswith("["):
            if not value.endswith("]"):
                raise Nav2MapError(f"{source}: line {number}: an unclosed list")
            out[key] = [_scalar(v.strip(), source, number) for v in value[1:-1].split(",")
                        if v.strip()]
        else:
            out[key] = _scalar(value, source, number)
    return out


def _scalar(value: str, source: str, number: int) -> object:
    if len(value) >= 2 and value[0] == value[-1] and value[0] in "'\"":
        return value[1:-1]
    try:
        return int(value)
    except ValueError:
        pass
    try:
        return float(value)
    except ValueError:
        return value


def _float(meta: dict[str, object], key: str, source: str, default: float | None = None
           ) -> float:
    v = meta.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise Nav2MapError(f"{source}: {key} must be a number, got {v!r}")
    return float(v)


def read_map(yaml_path: str | Path) -> tuple[Grid, GridGeometry]:
    """A map_server map.yaml and its image -> occupancy grid (``-1`` / ``0`` / ``100``,
    row 0 = the map's bottom) and its geometry."""
    yml = Path(yaml_path)
    src = str(yml)
    meta = parse_map_yaml(yml.read_text(encoding="utf-8"), src)
    image = meta.get("image")
    if not isinstance(image, str) or not image:
        raise Nav2MapError(f"{src}: no image")
    delta = _float(meta, "resolution", src)
    if delta <= 0:
        raise Nav2MapError(f"{src}: resolution must be positive, got {delta}")
    origin = meta.get("origin")
    if not isinstance(origin, list) or len(origin) != 3:
        raise Nav2MapError(f"{src}: origin must be [x, y, yaw], got {origin!r}")
    x0, y0, yaw = (_float({"origin": v}, "origin", src) for v in origin)
    if yaw != 0:
        raise Nav2MapError(f"{src}: a rotated map (origin yaw {yaw}) is not supported")
    negate = int(_float(meta, "negate", src, 0))
    occ_t = _float(meta, "occupied_thresh", src, OCCUPIED_THRESH)
    free_t = _float(meta, "free_thresh", src, FREE_THRESH)
    mode = meta.get("mode", "trinary")
    if mode not in ("trinary", "scale", "raw"):
        raise Nav2MapError(f"{src}: mode must be trinary, scale or raw, got {mode!r}")
    img_path = Path(image) if Path(image).is_absolute() else yml.parent / image
    if img_path.suffix.lower() not in (".pgm", ".pnm"):
        raise Nav2MapError(f"{src}: image {image}: only PGM images are read")
    px = decode_pgm(img_path.read_bytes(), str(img_path))[::-1]
    rows, cols = px.shape
    geometry = GridGeometry(x0, y0, delta, rows, cols)
    if mode == "raw":
        grid = np.where(px == 255, UNKNOWN, np.minimum(px, 100)).astype(np.int8)
        return grid, geometry
    p = (px.astype(np.float64) if negate else 255.0 - px.astype(np.float64)) / 255.0
    grid = np.full(px.shape, UNKNOWN, dtype=np.int8)
    if mode == "scale":
        mid = (p >= free_t) & (p <= occ_t)
        scaled = 99.0 * (p - free_t) / max(occ_t - free_t, 1e-12)
        grid[mid] = np.rint(scaled[mid]).astype(np.int8)
    grid[p > occ_t] = OCCUPIED
    grid[p < free_t] = FREE
    return grid, geometry
