"""`docs/pictures.py`, the command that writes the pictures of the docs: what is logic in
it (the fold of the maps, the maps' composition, the upright solution, reading the loop
grid's two file shapes, when a viewer page counts as drawn) and its refusal of bad
arguments. The pictures themselves are looked at, not tested; the sessions and browsers
they come from are tested elsewhere."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
from scipy import ndimage

from agents.grid.render import UNKNOWN_GREY
from agents.puzzle.pieces import make_puzzle
from bus_schema import Envelope
from bus_schema.slam import SlamMapDelta
from recorder.slam_fold import MapLayer, fold_maps, map_layers

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "docs" / "pictures.py"


def _load() -> ModuleType:
    spec = importlib.util.spec_from_file_location("pictures", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["pictures"] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


pictures = _load()
plots = sys.modules["plots"]


def _delta(layer: str, keyframe: bool, values: list[int], index: list[int] | None = None,
           rows: int = 2, cols: int = 3, x0: float = -1.0) -> Envelope:
    body = SlamMapDelta(layer, 0, keyframe, x0, 2.0, 0.5, rows, cols,  # type: ignore[arg-type]
                        np.array(index or [], np.int64), np.array(values, np.int8))
    return Envelope("s", "coordinator", 0, 1, body)


def test_each_layer_is_folded_to_its_last_delta_with_its_geometry(tmp_path: Path) -> None:
    events = [_delta("robot", True, [-1, 0, 100, -1, 0, 0]),
              _delta("global", True, [0] * 6),
              _delta("robot", False, [100], [0]),
              _delta("global", True, [-1] * 12, rows=3, cols=4, x0=-3.0)]  # a new geometry
    layers, pose = map_layers(events)
    assert pose is None and sorted(layers) == ["global", "robot"]
    assert layers["robot"].grid.tolist() == [[100, 0, 100], [-1, 0, 0]]
    assert (layers["robot"].x0, layers["robot"].y0, layers["robot"].delta) == (-1.0, 2.0, 0.5)
    assert layers["global"].grid.shape == (3, 4) and layers["global"].x0 == -3.0
    report = fold_maps(events, tmp_path)  # `jisa inspect --out` as it was
    assert report["robot"] == {"rows": 2, "cols": 3, "delta": 0.5, "x0": -1.0, "y0": 2.0,
                               "occupied": 2, "free": 3, "nav2": "map-robot.yaml"}
    assert (tmp_path / "map-robot.png").is_file() and (tmp_path / "map-global.png").is_file()


def _unknown_boxes(img: np.ndarray) -> list[tuple[slice, slice]]:
    """Bounding boxes of the large regions of the unknown grey: the maps (text has
    antialiased grey pixels too, in small specks)."""
    labels, _ = ndimage.label((img == UNKNOWN_GREY).all(axis=2))
    boxes = ndimage.find_objects(labels)
    return [b for b in boxes if (b[0].stop - b[0].start) * (b[1].stop - b[1].start) > 400]


def _layer(rows: int, cols: int) -> MapLayer:
    grid = np.full((rows, cols), -1, np.int8)
    grid[0, 0] = 100  # the south-west cell: drawn at the bottom left, north up
    return MapLayer(grid, 0.0, 0.0, 0.1)


def test_wide_maps_stack_one_below_the_other_at_whole_pixels_per_cell() -> None:
    layers = {name: _layer(10, 40) for name in ("global", "robot", "headset")}
    img = pictures.fused_map_figure(layers, width=1000)
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    boxes = _unknown_boxes(img)
    assert len(boxes) == 3
    scale = 1000 // 40
    for ys, xs in boxes:
        assert (ys.stop - ys.start, xs.stop - xs.start) == (10 * scale, 40 * scale)
        assert xs.start == boxes[0][1].start  # one column, robot above headset above global
        south_west = img[ys.stop - scale:ys.stop, xs.start:xs.start + scale]
        assert (south_west == 0).all()
        assert (img[ys.start:ys.start + scale, xs.start:xs.start + scale] == UNKNOWN_GREY).all()
    assert boxes[0][0].stop < boxes[1][0].start < boxes[1][0].stop < boxes[2][0].start
    assert img.shape[1] < 2 * 40 * scale


def test_maps_taller_than_wide_stand_side_by_side_and_need_a_robot_and_a_global_map() -> None:
    img = pictures.fused_map_figure({"robot": _layer(30, 20), "global": _layer(30, 20)},
                                    width=400)
    boxes = _unknown_boxes(img)
    assert len(boxes) == 2
    assert boxes[0][0].start == boxes[1][0].start and boxes[0][1].stop < boxes[1][1].start
    assert all(b[1].stop - b[1].start == 20 * (400 // 40) for b in boxes)
    with pytest.raises(pictures.PictureError, match="no global map"):
        pictures.fused_map_figure({"robot": _layer(3, 3)})


def test_the_solution_is_turned_the_way_the_photograph_stands() -> None:
    rng = np.random.default_rng(1)
    image = rng.integers(0, 256, (24, 32, 3)).astype(np.uint8)
    puzzle = make_puzzle(image, 8, seed=3)
    rows, cols = puzzle.rows, puzzle.cols
    grid = np.empty((rows, cols), np.int64)
    turns = np.empty((rows, cols), np.int64)
    for k, o in enumerate(puzzle.origin):  # the true solution, every piece turned upright
        grid[divmod(int(o), cols)] = k
        turns[divmod(int(o), cols)] = (-puzzle.turns[k]) % 4
    # as a solver may give it: the whole picture a half turn round
    rec = pictures.PuzzleRecord("puzzle1", "noise", rows, cols,
                                puzzle.pieces.astype(np.uint8), puzzle.origin, puzzle.turns,
                                np.rot90(grid, 2), (np.rot90(turns, 2) + 2) % 4)
    solved, direct = pictures.upright_solution(rec)
    assert direct == 1.0
    assert np.array_equal(solved, image)
    dealt = pictures.dealt_pieces(rec.pieces, rows, cols, gap=2)
    assert dealt.shape == (rows * 10 - 2, cols * 10 - 2, 3)
    assert np.array_equal(dealt[10:18, 0:8], rec.pieces[cols])  # piece k at row k // cols
    with pytest.raises(pictures.PictureError, match="did not solve"):
        pictures.upright_solution(pictures.PuzzleRecord("p", "n", rows, cols, rec.pieces))


def test_the_loop_grid_reads_both_benchmark_files_by_set_particles_and_seed() -> None:
    bench = [{"laser_range": "B", "particles": 50, "seed": 2, "ate_rmse_m": 0.1,
              "success": True}]
    sessions = [{"set": "A100", "seed": 1, "mode": "autonomous", "ate_rmse_m": 0.3},
                {"set": "A100", "seed": 1, "mode": "jisa", "ate_rmse_m": 0.2}]
    assert list(plots.grid_cells(bench)) == [("B", 50, 2)]
    assert plots.grid_cells(sessions) == {("A", 100, 1): sessions[1]}
    assert [plots.nice_step(s, 10) for s in (40.0, 12.0, 0.45, 0.0)] == [5.0, 2.0, 0.05, 1.0]


def test_a_viewer_page_counts_as_drawn_when_it_has_content_and_holds_still() -> None:
    loading = np.full((40, 40, 3), 30, np.uint8)
    drawn = np.zeros((40, 40, 3), np.uint8)
    drawn[:, 20:] = 255
    assert not pictures.has_drawn(loading, loading)
    assert not pictures.has_drawn(drawn, None)
    assert not pictures.has_drawn(drawn, loading)
    assert pictures.has_drawn(drawn, drawn.copy())


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(SCRIPT), *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=60, check=False)


@pytest.mark.parametrize(("args", "says"), [
    (["--out", "{file}"], "is not a directory"),
    (["--out", "{file}/below"], "cannot make it"),
    (["--only", "nope,loop-grid"], "unknown picture nope; known: fused-map,"),
    (["--session", "{dir}/missing.mcap"], "no such file"),
])
def test_bad_arguments_get_one_line_and_no_picture(tmp_path: Path, args: list[str],
                                                    says: str) -> None:
    a_file = tmp_path / "a-file"
    a_file.write_text("x")
    out = tmp_path / "img"
    argv = [a.format(file=a_file, dir=tmp_path) for a in args]
    if "--out" not in argv:
        argv += ["--out", str(out)]
    done = _run(*argv, "--only", "loop-grid") if "--only" not in argv else _run(*argv)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and says in lines[0], done.stderr
    assert not list(tmp_path.rglob("*.png"))


def test_a_plot_is_written_from_the_recorded_results(tmp_path: Path) -> None:
    done = _run("--out", str(tmp_path / "img"), "--only", "loop-grid")
    assert done.returncode == 0, done.stderr
    png = tmp_path / "img" / "loop-grid.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert str(png) in done.stdout
