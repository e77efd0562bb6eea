from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray
from typer.testing import CliRunner

from agents.puzzle.metrics import accuracy
from coordinator.cli.puzzle import app

runner = CliRunner()


@pytest.fixture()
def photo_png(tmp_path: Path, photo: NDArray[np.uint8]) -> Path:
    path = tmp_path / "photo.png"
    cv2.imwrite(str(path), cv2.cvtColor(photo, cv2.COLOR_RGB2BGR))
    return path


def test_solve_writes_json_that_can_be_rescored(photo_png: Path, tmp_path: Path) -> None:
    out_json, out_png = tmp_path / "r.json", tmp_path / "solved.png"
    result = runner.invoke(
        app,
        ["solve", str(photo_png), "--seed", "3", "--json", str(out_json), "--out", str(out_png),
         "--resize", "none"],
    )
    assert result.exit_code == 0, result.output
    data = json.loads(out_json.read_text())
    for key in ("direct", "neighbor", "perfect", "pieces", "rows", "cols", "seconds", "placement"):
        assert key in data
    assert (data["rows"], data["cols"], data["pieces"]) == (6, 8, 48)
    cells = np.array(data["placement"], dtype=np.int64)
    assert cells.shape == (6, 8, 2)
    acc = accuracy(cells[:, :, 0], cells[:, :, 1])
    assert (acc.direct, acc.neighbor, acc.perfect) == (data["direct"], data["neighbor"], True)
    solved = cv2.imread(str(out_png))
    assert solved.shape == (168, 224, 3)


def test_a_cropped_image_warns_on_stderr(tmp_path: Path, photo: NDArray[np.uint8]) -> None:
    path = tmp_path / "odd.png"
    cv2.imwrite(str(path), photo[:100, :130])
    result = runner.invoke(app, ["solve", str(path), "--piece-size", "20", "--resize", "none"])
    assert result.exit_code == 0
    assert "cropped to 120x100" in result.stderr


@pytest.mark.parametrize(
    ("make", "args", "message"),
    [
        ("missing", [], "no such file"),
        ("text", [], "not an image"),
        ("photo", ["--piece-size", "1"], "at least 2 px"),
        ("tiny", [], "at least 2x2 pieces"),
        ("photo", ["--resize", "big"], "--resize"),
        ("photo", ["--seed", "-1"], "non-negative"),
        ("photo", ["--out", "solved.unknown-format"], "cannot write the image"),
        ("photo", ["--out", "solved.txt"], "no image format for the extension .txt"),
        ("photo", ["--out", "solved.dir"], "it is a directory"),
        ("photo", ["--out", "solved.none/x.png"], "no such directory"),
        ("dir", [], "is a directory, not an image"),
    ],
)
def test_bad_input_gives_a_message_and_non_zero_exit(
    tmp_path: Path, photo_png: Path, make: str, args: list[str], message: str
) -> None:
    paths = {
        "missing": tmp_path / "nope.png",
        "text": tmp_path / "notes.png",
        "photo": photo_png,
        "tiny": tmp_path / "tiny.png",
        "dir": tmp_path / "images",
    }
    paths["dir"].mkdir()
    (tmp_path / "solved.dir").mkdir()
    paths["text"].write_text("not a picture")
    cv2.imwrite(str(paths["tiny"]), np.zeros((30, 80, 3), dtype=np.uint8))
    args = [str(tmp_path / a) if a.startswith("solved.") else a for a in args]
    result = runner.invoke(app, ["solve", str(paths[make]), *args])
    assert result.exit_code == 2
    assert message in result.stderr
    assert "Traceback" not in result.output


def test_bench_prints_a_table_and_writes_the_summary(photo_png: Path, tmp_path: Path) -> None:
    from coordinator.cli.app import app as main_app

    out = tmp_path / "bench.json"
    result = runner.invoke(
        main_app, ["bench", "puzzle", str(photo_png), "--seeds", "2", "--json", str(out),
                   "--resize", "none"]
    )
    assert result.exit_code == 0, result.output
    assert "mean" in result.stdout
    data = json.loads(out.read_text())
    assert [(r["image"], r["seed"], r["mode"]) for r in data["results"]] == [
        (str(photo_png), 0, "autonomous"),
        (str(photo_png), 1, "autonomous"),
    ]
    summary = data["summary"]["autonomous"]
    assert summary["perfect"] == 2 and summary["direct"] == 1.0
    for key in ("neighbor", "seconds"):
        assert key in summary


def test_bench_rejects_an_unknown_mode(photo_png: Path) -> None:
    from coordinator.cli.app import app as main_app

    result = runner.invoke(main_app, ["bench", "puzzle", str(photo_png), "--mode", "shrug"])
    assert result.exit_code == 2
    assert "unknown mode" in result.stderr
    assert "jisa" in result.stderr  # the modes that exist are listed


def test_sixteen_bit_and_grey_files_are_read(tmp_path: Path, photo: NDArray[np.uint8]) -> None:
    deep = tmp_path / "deep.tif"
    cv2.imwrite(str(deep), cv2.cvtColor(photo, cv2.COLOR_RGB2BGR).astype(np.uint16) * 257)
    result = runner.invoke(app, ["solve", str(deep), "--seed", "1", "--resize", "none"])
    assert result.exit_code == 0, result.output
    assert "48 pieces (6x8)" in result.stdout and "perfect True" in result.stdout
    grey = tmp_path / "grey.jpg"
    cv2.imwrite(str(grey), cv2.cvtColor(photo, cv2.COLOR_RGB2GRAY))
    result = runner.invoke(app, ["solve", str(grey), "--resize", "none"])
    assert result.exit_code == 0 and "48 pieces (6x8)" in result.stdout


def test_a_puzzle_too_big_for_memory_is_refused(tmp_path: Path) -> None:
    big = tmp_path / "big.png"
    cv2.imwrite(str(big), np.zeros((2000, 2000), dtype=np.uint8))
    result = runner.invoke(app, ["solve", str(big), "--piece-size", "2"])  # a million pieces
    assert result.exit_code == 2
    assert "GiB" in result.stderr


def test_a_file_is_fitted_as_sessions_fit_it_and_solved_in_its_own_orientation(
        tmp_path: Path) -> None:
    """The same photograph as a file and as skimage:NAME makes the same 432-piece puzzle
    (sessions fit files to 672x504 too), and --out writes the solution the way the
    photograph stands, whatever quarter turn the solver's own picture has."""
    from agents.puzzle.images import fit_to, skimage_photograph

    photo = skimage_photograph("astronaut")
    path = tmp_path / "astronaut.png"
    cv2.imwrite(str(path), cv2.cvtColor(photo, cv2.COLOR_RGB2BGR))
    out = tmp_path / "solved.png"
    result = runner.invoke(app, ["solve", str(path), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "432 pieces (18x24)" in result.stdout
    assert "in the photograph's orientation" in result.stdout
    fitted = fit_to(photo, 672, 504).astype(np.float64)
    solved = cv2.cvtColor(cv2.imread(str(out)), cv2.COLOR_BGR2RGB).astype(np.float64)
    assert solved.shape == fitted.shape
    upright = float(np.abs(solved - fitted).mean())
    assert upright < 10 and upright < float(np.abs(np.rot90(solved, 2) - fitted).mean()) / 4
    same = runner.invoke(app, ["solve", "skimage:astronaut"])

    def figures(line: str) -> str:  # "NAME: 432 pieces ..., perfect X, T s" minus NAME, T
        return line.rsplit(":", 1)[1].rsplit(",", 1)[0]

    assert figures(same.stdout.splitlines()[0]) == figures(result.stdout.splitlines()[0])
