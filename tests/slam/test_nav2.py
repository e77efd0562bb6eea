"""Maps in the ROS way: nav2 map_server's map.pgm + map.yaml, written and read back."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from agents.grid.geometry import GridGeometry
from agents.grid.nav2 import (
    Nav2MapError,
    decode_pgm,
    map_pixels,
    parse_map_yaml,
    read_map,
    write_map,
)
from bus_schema import Envelope
from bus_schema.slam import SlamMapDelta
from coordinator.cli.app import app
from recorder.slam_fold import fold_maps


def _grid(rows: int, cols: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.choice(np.array([-1, 0, 100], np.int8), size=(rows, cols))


@pytest.mark.parametrize("geometry", [
    GridGeometry(-12.35, 3.1, 0.05, 37, 53),
    GridGeometry(0.1 + 0.2, -1e-3, 0.025, 1, 9),
    GridGeometry(-100.0 / 3.0, 7.0 / 9.0, 0.1, 64, 1),
])
def test_write_and_read_back_the_geometry_and_cells_exactly(tmp_path: Path,
                                                           geometry: GridGeometry) -> None:
    grid = _grid(geometry.rows, geometry.cols)
    yml, pgm = write_map(tmp_path / "out", grid, geometry)
    assert (yml.name, pgm.name) == ("map.yaml", "map.pgm")
    back, g = read_map(yml)
    assert g == geometry  # origin and resolution bit for bit, rows and cols from the image
    assert back.dtype == np.int8 and np.array_equal(back, grid)
    meta = parse_map_yaml(yml.read_text())
    assert meta["origin"] == [geometry.x0, geometry.y0, 0.0]
    assert meta["resolution"] == geometry.delta
    assert (meta["image"], meta["mode"], meta["negate"]) == ("map.pgm", "trinary", 0)
    assert (meta["occupied_thresh"], meta["free_thresh"]) == (0.65, 0.196)


def test_the_image_is_map_servers_trinary_pgm_top_row_first(tmp_path: Path) -> None:
    # row 0 is the map's bottom (y0): it is the image's last row
    grid = np.array([[100, 0, -1], [0, 0, 0]], np.int8)
    _, pgm = write_map(tmp_path, grid, GridGeometry(0.0, 0.0, 0.05, 2, 3))
    data = pgm.read_bytes()
    assert data.startswith(b"P5\n3 2\n255\n")
    assert list(data[-6:]) == [254, 254, 254, 0, 254, 205]
    assert decode_pgm(data).tolist() == [[254, 254, 254], [0, 254, 205]]
    # cells between free and occupied (the filter's are -1, 0, 100) are unknown
    assert map_pixels(np.array([[49, 50, 7]], np.int8)).tolist() == [[205, 0, 205]]


def test_reads_a_map_saved_by_map_saver(tmp_path: Path) -> None:
    """A map.yaml as nav2's map_saver writes it (other key order, padded numbers) and a
    PGM with a comment in its header."""
    (tmp_path / "office.yaml").write_text(
        "image: office.pgm\nmode: trinary\nresolution: 0.050\n"
        "origin: [-10.000000, -5.250000, 0]\nnegate: 0\noccupied_thresh: 0.65\n"
        "free_thresh: 0.25  # a comment\n")
    pixels = np.array([[0, 100, 205], [254, 230, 180]], np.uint8)
    (tmp_path / "office.pgm").write_bytes(b"P5\n# CREATOR: map_saver\n3 2\n255\n"
                                          + pixels.tobytes())
    grid, g = read_map(tmp_path / "office.yaml")
    assert g == GridGeometry(-10.0, -5.25, 0.05, 2, 3)
    # p = (255 - v) / 255 against this file's thresholds (0.65, 0.25): 0 -> 1.0 occupied,
    # 100 -> 0.61 unknown, 205 -> 0.196 free, 254 -> 0.004 free, 230 -> 0.098 free,
    # 180 -> 0.29 unknown; the bottom row first
    assert grid.tolist() == [[0, 0, -1], [100, -1, 0]]
    # negate: the pixel value itself is the probability
    (tmp_path / "neg.yaml").write_text((tmp_path / "office.yaml").read_text().replace(
        "negate: 0", "negate: 1"))
    assert read_map(tmp_path / "neg.yaml")[0].tolist() == [[100, 100, 100], [0, -1, 100]]


@pytest.mark.parametrize(("yaml", "message"), [
    ("image: m.pgm\nresolution: 0.05\norigin: [0, 0]\n", "origin must be [x, y, yaw]"),
    ("image: m.pgm\nresolution: -1\norigin: [0, 0, 0]\n", "resolution must be positive"),
    ("image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0.5]\n", "rotated map"),
    ("image: m.png\nresolution: 0.05\norigin: [0, 0, 0]\n", "only PGM images"),
    ("resolution: 0.05\norigin: [0, 0, 0]\n", "no image"),
    ("image: m.pgm\nresolution 0.05\n", "is not 'key: value'"),
])
def test_a_bad_map_yaml_is_named(tmp_path: Path, yaml: str, message: str) -> None:
    (tmp_path / "m.pgm").write_bytes(b"P5\n1 1\n255\n\x00")
    (tmp_path / "m.yaml").write_text(yaml)
    with pytest.raises(Nav2MapError, match=message.replace("[", r"\[").replace("]", r"\]")):
        read_map(tmp_path / "m.yaml")


def test_a_short_image_is_refused() -> None:
    with pytest.raises(Nav2MapError, match="ends early"):
        decode_pgm(b"P5\n4 4\n255\n\x00\x00")


def test_slam_run_writes_the_robots_map_for_map_server(tmp_path: Path) -> None:
    out = tmp_path / "maps"
    res = CliRunner().invoke(app, ["slam", "run", "--scenario", "arena", "--particles", "3",
                                   "--max-scans", "8", "--map-out", str(out)])
    assert res.exit_code == 0, res.output
    grid, g = read_map(out / "map.yaml")
    assert (grid == 100).any() and (grid == 0).any() and (grid == -1).any()
    assert g.delta == 0.05 and grid.shape == (g.rows, g.cols)


def test_a_map_out_that_is_a_file_is_refused_before_the_run(tmp_path: Path) -> None:
    f = tmp_path / "f"
    f.write_text("x")
    res = CliRunner().invoke(app, ["slam", "run", "--scenario", "arena", "--map-out", str(f)])
    assert res.exit_code == 2 and "exists and is not a directory" in res.stderr


def _delta(layer: str, x0: float, grid: np.ndarray) -> Envelope:
    rows, cols = grid.shape
    body = SlamMapDelta(layer, 0, True, x0, -2.5, 0.05, rows, cols,  # type: ignore[arg-type]
                        np.zeros(0, np.int64), grid.reshape(-1))
    return Envelope("s", "coordinator", 0, 1, body)


def test_inspect_out_writes_each_layer_for_map_server(tmp_path: Path) -> None:
    """`jisa inspect --out`: the robot's, the headset's and the global map each as a
    map.pgm + map.yaml pair, read back to the same cells and geometry."""
    grids = {"robot": _grid(7, 11, 1), "headset": _grid(5, 4, 2), "global": _grid(9, 12, 3)}
    grids["global"][0, 0] = 70  # a fused cell between free and occupied: occupied
    grids["global"][0, 1] = 20  # below OCCUPIED_AT: unknown, as the PNG shows it
    events = [_delta(name, -1.0 - i, g) for i, (name, g) in enumerate(grids.items())]
    report = fold_maps(events, tmp_path)
    for i, (name, g) in enumerate(grids.items()):
        assert report[name]["nav2"] == f"map-{name}.yaml"
        back, geometry = read_map(tmp_path / f"map-{name}.yaml")
        assert geometry == GridGeometry(-1.0 - i, -2.5, 0.05, *g.shape)
        want = np.where(g >= 50, 100, np.where(g == 0, 0, -1))
        assert np.array_equal(back, want), name
