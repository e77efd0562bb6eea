"""The pictures of the README and of docs/, each written by this command (docs/img/).

    python docs/pictures.py                                 # all of them, about 3 min
    python docs/pictures.py --only ate-per-log,loop-grid    # the plots only, a second
    python docs/pictures.py --session runs/ID/session.mcap --only fused-map,solved-puzzle
    make pictures

fused-map, solved-puzzle and rerun-view come from one recording of the default session
(`jisa launch`: scenario full, seed 0), run in a temporary folder unless --session
names one. console is another session of the same scenario with the browser console as
its supervisor (`jisa launch --supervisor console`), photographed by headless Chromium
once about 20 simulated seconds have passed; the session is then ended. rerun-view is
the recording turned into a Rerun file (`jisa view`), served by Rerun's web viewer
(`rerun --serve-web`) and photographed by headless Chromium with software WebGL once it
has drawn. ate-per-log and loop-grid are drawn from the benchmark JSON files in
benchmarks/results/ (docs/plots.py; the pages that show them name the commands that
wrote the files). Headless Chromium is the system's (/usr/bin/chromium, as the console
tests use it) driven by playwright.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import urllib.parse
import urllib.request
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
for _path in (HERE, ROOT):  # this checkout's packages, and plots.py beside this file
    if str(_path) not in sys.path:
        sys.path.insert(0, str(_path))

from plots import (  # noqa: E402
    BLACK,
    GREY,
    LOG_FILES,
    Picture,
    ate_per_log,
    canvas,
    font,
    loop_grid,
    nice_step,
    save_png,
    scaled,
    stack,
    titled,
)

from agents.grid.render import occupancy_image  # noqa: E402
from coordinator.session.processes import cli_command, free_port  # noqa: E402
from recorder.slam_fold import MapLayer  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"
CHROMIUM = "/usr/bin/chromium"
#: Size that a picture should stay under (the README loads them all).
MAX_BYTES = 300_000
SEED = 0


class PictureError(Exception):
    """A picture could not be made: one line that says why."""


# -- the maps ------------------------------------------------------------------------

LAYER_TITLES = {
    "robot": "the robot's own map (its RBPF SLAM, from its LiDAR)",
    "headset": "the headset's map (from its depth camera)",
    "global": "the fused global map (the JISA coordinator: robot + headset + supervisor)",
}


def map_panel(layer: MapLayer, title: str, scale: int) -> Picture:
    """One occupancy grid north up at `scale` px per cell, its axes in metres of the
    session's world frame, under `title`."""
    rows, cols = layer.grid.shape
    grey = np.kron(occupancy_image(layer.grid)[::-1], np.ones((scale, scale), np.uint8))
    left, bottom, right = 44, 30, 12
    h, w = rows * scale, cols * scale
    im, draw = canvas(h + bottom + 8, left + w + right)
    im.paste(Image.fromarray(np.repeat(grey[:, :, None], 3, axis=2)), (left, 8))
    small = font(12)
    width_m, height_m = cols * layer.delta, rows * layer.delta
    step = nice_step(max(width_m, height_m), 12)
    x = np.ceil(layer.x0 / step) * step
    while x <= layer.x0 + width_m + 1e-9:
        px = left + (x - layer.x0) / layer.delta * scale
        draw.line([(px, 8 + h), (px, 8 + h + 5)], fill=BLACK)
        draw.text((px, 8 + h + 7), f"{x + 0.0:g}", fill=BLACK, font=small, anchor="ma")
        x += step
    y = np.ceil(layer.y0 / step) * step
    while y <= layer.y0 + height_m + 1e-9:
        py = 8 + h - (y - layer.y0) / layer.delta * scale
        draw.line([(left - 6, py), (left - 1, py)], fill=BLACK)  # beside the map, not on it
        draw.text((left - 7, py), f"{y + 0.0:g}", fill=BLACK, font=small, anchor="rm")
        y += step
    draw.text((left + w, 8 + h + 7), "m", fill=GREY, font=small, anchor="ra")
    return titled(np.asarray(im, np.uint8).copy(), title, size=15, pad=6)


def fused_map_figure(layers: Mapping[str, MapLayer], width: int = 1000) -> Picture:
    """The robot's own map, the headset's (if any) and the fused global map, each titled,
    in one picture: one below the other for maps wider than tall, else side by side.
    Each is drawn at the largest whole number of pixels per cell that keeps it within
    `width` px (one at least)."""
    missing = [n for n in ("robot", "global") if n not in layers]
    if missing:
        raise PictureError(f"the recording has no {' and no '.join(missing)} map")
    names = [n for n in ("robot", "headset", "global") if n in layers]
    rows = max(layers[n].grid.shape[0] for n in names)
    cols = max(layers[n].grid.shape[1] for n in names)
    wide = cols > 1.5 * rows
    scale = max(1, width // (cols if wide else cols * len(names)))
    panels = [map_panel(layers[n], LAYER_TITLES[n], scale) for n in names]
    legend = "unknown grey, free white, occupied black; the coordinator's frame, metres"
    return titled(stack(panels, axis=0 if wide else 1), legend, size=13, pad=6)


# -- the puzzle ------------------------------------------------------------------------

@dataclass
class PuzzleRecord:
    """What a recording holds of one puzzle: its dealt pieces, the truth and the solution."""

    agent: str
    name: str
    rows: int
    cols: int
    pieces: np.ndarray[Any, Any]
    origin: np.ndarray[Any, Any] | None = None
    piece_turns: np.ndarray[Any, Any] | None = None
    grid: np.ndarray[Any, Any] | None = None
    turns: np.ndarray[Any, Any] | None = None


def puzzles_of(events: Sequence[Any]) -> dict[str, PuzzleRecord]:
    from bus_schema.puzzle import PuzzleSolved, PuzzleTask, PuzzleTruth

    out: dict[str, PuzzleRecord] = {}
    for e in events:
        b = e.body
        if isinstance(b, PuzzleTask):
            out[b.target] = PuzzleRecord(b.target, b.name, b.rows, b.cols, b.pieces)
        elif isinstance(b, PuzzleTruth) and b.target in out:
            out[b.target].origin, out[b.target].piece_turns = b.origin, b.turns
        elif isinstance(b, PuzzleSolved) and e.source in out:
            out[e.source].grid, out[e.source].turns = b.grid, b.turns
    return out


def dealt_pieces(pieces: np.ndarray[Any, Any], rows: int, cols: int, gap: int = 2) -> Picture:
    """The pieces in the order and turn they were dealt, `gap` px of white between."""
    p = pieces.shape[1]
    out = np.full((rows * (p + gap) - gap, cols * (p + gap) - gap, 3), 255, np.uint8)
    for k in range(min(len(pieces), rows * cols)):
        y, x = divmod(k, cols)
        piece = pieces[k] if pieces.shape[3] == 3 else np.repeat(pieces[k], 3, axis=2)
        out[y * (p + gap):y * (p + gap) + p, x * (p + gap):x * (p + gap) + p] = piece
    return out


def upright_solution(rec: PuzzleRecord) -> tuple[Picture, float | None]:
    """The solution as an image, turned the way the photograph stands when the truth is
    recorded (the solver knows the picture only up to a quarter turn), and the share of
    pieces in place then (None without the truth)."""
    from agents.puzzle.metrics import accuracy, best_rotation, to_placement
    from agents.puzzle.render import render_layout, solution_layout

    if rec.grid is None or rec.turns is None:
        raise PictureError(f"{rec.agent} did not solve its puzzle in the recording")
    solved = render_layout(rec.pieces.astype(np.float32), solution_layout(rec.grid, rec.turns))
    if rec.origin is None or rec.piece_turns is None:
        return solved, None
    piece, q = to_placement(rec.grid, rec.turns, rec.origin, rec.piece_turns)
    # accuracy() is judged up to the same global turn that best_rotation() finds.
    return (np.ascontiguousarray(np.rot90(solved, best_rotation(piece, q))),
            accuracy(piece, q).direct)


def solved_puzzle_figure(rec: PuzzleRecord, factor: float = 0.6) -> Picture:
    """The dealt pieces next to the solution (upright), both scaled by `factor`."""
    solved, direct = upright_solution(rec)
    title = f"solved: {rec.name}"
    if direct is not None:
        title += f", {100 * direct:.1f} % of the pieces in place"
    left = titled(scaled(dealt_pieces(rec.pieces, rec.rows, rec.cols), factor),
                  f"{len(rec.pieces)} pieces as dealt to {rec.agent} (shuffled, turned)",
                  size=15, pad=6)
    right = titled(scaled(solved, factor), title, size=15, pad=6)
    return stack([left, right], axis=1, gap=20)


# -- sessions and browsers ---------------------------------------------------------------

def _env() -> dict[str, str]:
    """The environment of a `jisa` process: this checkout's packages first."""
    return {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}


def _jisa(args: Sequence[str], log: Path, timeout_s: float) -> None:
    """`jisa ARGS` of this checkout, to the end; its output to `log`."""
    env = _env()
    with log.open("w") as out:
        try:
            done = subprocess.run(cli_command(*args), cwd=ROOT, env=env, stdout=out,
                                  stderr=subprocess.STDOUT, timeout=timeout_s, check=False)
        except subprocess.TimeoutExpired as exc:
            raise PictureError(f"jisa {args[0]} took over {timeout_s:.0f} s (log: {log})"
                               ) from exc
    if done.returncode != 0:
        raise PictureError(f"jisa {args[0]} failed with exit {done.returncode} (log: {log})")


@dataclass
class Sources:
    """The inputs that pictures share, each made once on first use."""

    work: Path
    session: Path | None = None
    _events: list[Any] | None = field(default=None, repr=False)

    def recording(self) -> Path:
        if self.session is None:
            out = self.work / "session"
            print(f"running the default session (jisa launch -o {out} --seed {SEED})",
                  file=sys.stderr, flush=True)
            _jisa(["launch", "-o", str(out), "--seed", str(SEED)], self.work / "launch.log",
                  timeout_s=600)
            self.session = out / "session.mcap"
        return self.session

    def events(self) -> list[Any]:
        if self._events is None:
            from recorder.reader import read_envelopes

            self._events = read_envelopes(self.recording())
        return self._events


def _chromium() -> str:
    found = shutil.which("chromium") or (CHROMIUM if Path(CHROMIUM).exists() else None)
    if found is None:
        raise PictureError("no system Chromium (Debian packages chromium, chromium-driver)")
    return found


@contextlib.contextmanager
def _browser(extra: Sequence[str] = ()) -> Iterator[Any]:
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as exc:
        raise PictureError("playwright is not installed (pip install -e '.[dev]')") from exc
    args = ["--no-sandbox", "--no-first-run", "--disable-background-networking",
            "--disable-component-update", "--disable-sync", *extra]
    from playwright.sync_api import Error as BrowserError

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=_chromium(), headless=True, args=args)
        try:
            yield browser
        except BrowserError as exc:
            raise PictureError(f"the browser: {str(exc).splitlines()[0]}") from exc
        finally:
            browser.close()


def _stop(proc: subprocess.Popen[bytes], timeout_s: float = 30, group: bool = False) -> None:
    """SIGTERM (a session ends cleanly on it, as on Ctrl-C), SIGKILL if it has not ended
    in time. With `group`, to the process group the process leads: the `rerun` command
    is a Python wrapper whose viewer binary is its child."""

    def send(sig: int) -> bool:
        try:
            if group:
                os.killpg(proc.pid, sig)
            elif proc.poll() is None:
                proc.send_signal(sig)
            return True
        except ProcessLookupError:
            return False

    if not send(signal.SIGTERM):
        return
    try:
        proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        send(signal.SIGKILL)
        proc.wait()
    if group:
        deadline = time.monotonic() + timeout_s
        while send(0) and time.monotonic() < deadline:
            time.sleep(0.1)  # the group's other members, still ending
        send(signal.SIGKILL)


def _png_array(data: bytes) -> Picture:
    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"), np.uint8).copy()


def console_screenshot(work: Path, at_s: float = 20.0, timeout_s: float = 120) -> Picture:
    """The console of a live default session (`--supervisor console`) in a 1600 x 1250
    window once the page shows the map, both puzzles and a pending request at `at_s`
    simulated seconds or later, the puzzles' views zoomed out a step; the session is
    ended after."""
    from agents.supervisor.console.server import read_url_from_log

    out = work / "console-session"
    print(f"running a console session (jisa launch --supervisor console -o {out})",
          file=sys.stderr, flush=True)
    with (work / "console-launch.log").open("wb") as log:
        proc = subprocess.Popen(cli_command("launch", "--supervisor", "console", "-o",
                                            str(out), "--seed", str(SEED)),
                                cwd=ROOT, env=_env(), stdout=log, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 60
        url = None
        while url is None and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)
            url = read_url_from_log(out / "logs" / "supervisor.log")
        if url is None:
            raise PictureError(f"the console printed no URL (log: {work}/console-launch.log)")
        with _browser(["--disable-gpu"]) as browser:
            page = browser.new_page(viewport={"width": 1600, "height": 1250})
            page.goto(url)
            page.wait_for_function("() => document.querySelectorAll('.puzzle').length >= 2",
                                   timeout=timeout_s * 1000)
            # Each puzzle's view a step smaller (the view only, no event is sent), so both
            # fit side by side; clicked from the page, which does not scroll it.
            page.evaluate("document.querySelectorAll('.puzzle button.zoomout')"
                          ".forEach(b => b.click())")
            page.wait_for_function(
                "(t) => parseFloat(document.getElementById('now').textContent) >= t"
                " && document.querySelector('.request.head')"
                " && window.jisaMapStats.keyframes > 0", arg=at_s, timeout=timeout_s * 1000)
            page.wait_for_timeout(500)  # the map's and the pieces' last frame
            return _png_array(page.screenshot())
    finally:
        _stop(proc)


def _serve_rerun(rrd: Path, log: Path) -> tuple[subprocess.Popen[bytes], str]:
    """Rerun's web viewer serving `rrd` on loopback; the process and the page's URL."""
    rerun = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which(
        "rerun")
    if rerun is None:
        raise PictureError("no rerun command (it comes with rerun-sdk)")
    web, grpc = free_port(), free_port()
    with log.open("wb") as out:
        proc = subprocess.Popen([rerun, str(rrd), "--serve-web", "--bind", "127.0.0.1",
                                 "--web-viewer-port", str(web), "--port", str(grpc)],
                                stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
    page = f"http://127.0.0.1:{web}"
    deadline = time.monotonic() + 30
    while True:
        try:
            urllib.request.urlopen(page, timeout=2).close()
            break
        except OSError as exc:
            if proc.poll() is not None or time.monotonic() > deadline:
                _stop(proc, group=True)
                raise PictureError(f"rerun's web viewer did not come up (log: {log})") from exc
            time.sleep(0.3)
    proxy = urllib.parse.quote(f"rerun+http://127.0.0.1:{grpc}/proxy", safe="")
    return proc, f"{page}/?url={proxy}"


def has_drawn(shot: Picture, previous: Picture | None, min_std: float = 40.0) -> bool:
    """A viewer page is drawn when it is not a plain loading screen (its pixels spread
    out: standard deviation at least `min_std` grey levels; the loading screen's is about
    25) and it did not change since the previous shot."""
    return (float(shot.std()) >= min_std and previous is not None
            and previous.shape == shot.shape
            and float(np.abs(shot.astype(np.int16) - previous).mean()) < 0.5)


def rerun_screenshot(src: Sources, timeout_s: float = 120) -> Picture:
    """The recording in Rerun's web viewer (its saved blueprint), 1400 x 900."""
    rrd = src.work / "session.rrd"
    _jisa(["view", str(src.recording()), "-o", str(rrd)], src.work / "view.log", 300)
    proc, url = _serve_rerun(rrd, src.work / "rerun.log")
    try:
        # No GPU here: WebGL through SwiftShader, Chromium's software renderer.
        with _browser(["--use-gl=angle", "--use-angle=swiftshader",
                       "--enable-unsafe-swiftshader"]) as browser:
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.goto(url)
            previous: Picture | None = None
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:
                page.wait_for_timeout(2000)
                shot = _png_array(page.screenshot())
                if has_drawn(shot, previous):
                    return shot
                previous = shot
            raise PictureError(f"rerun's web viewer drew nothing in {timeout_s:.0f} s")
    finally:
        _stop(proc, group=True)


# -- the pictures ------------------------------------------------------------------------

def _json(name: str) -> Any:
    return json.loads((RESULTS / name).read_text())


def _first_solved(src: Sources) -> PuzzleRecord:
    recs = puzzles_of(src.events())
    solved = [r for _, r in sorted(recs.items()) if r.grid is not None]
    if not solved:
        raise PictureError(f"no solved puzzle in {src.recording()}")
    return solved[0]


@dataclass(frozen=True)
class PictureSpec:
    make: Callable[[Sources], Picture]
    colours: int | None  # a palette of so many colours, for photographs and screenshots


def _fused_map(src: Sources) -> Picture:
    from recorder.slam_fold import map_layers

    return fused_map_figure(map_layers(src.events())[0])


PICTURES: dict[str, PictureSpec] = {
    "fused-map": PictureSpec(_fused_map, None),
    "solved-puzzle": PictureSpec(lambda s: solved_puzzle_figure(_first_solved(s)), 256),
    "console": PictureSpec(lambda s: scaled(console_screenshot(s.work), 0.8), 256),
    "rerun-view": PictureSpec(lambda s: scaled(rerun_screenshot(s), 0.8), 256),
    "ate-per-log": PictureSpec(lambda s: ate_per_log([_json(f) for f in LOG_FILES]), None),
    "loop-grid": PictureSpec(lambda s: loop_grid(
        _json("slam-bench-grid-weak-search.json")["runs"],
        _json("slam-jisa-loop-variant-no-gate.json")), None),
}


def check_out(out: Path) -> Path:
    """The output folder, made if missing; PictureError if it cannot be one."""
    if out.exists() and not out.is_dir():
        raise PictureError(f"--out {out} is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise PictureError(f"--out {out}: cannot make it ({exc.strerror})") from exc
    if not os.access(out, os.W_OK):
        raise PictureError(f"--out {out}: not writable")
    return out


def chosen(only: str | None) -> list[str]:
    if only is None:
        return list(PICTURES)
    names = [n.strip() for n in only.split(",") if n.strip()]
    unknown = [n for n in names if n not in PICTURES]
    if unknown or not names:
        raise PictureError(f"--only: unknown picture {', '.join(unknown) or repr(only)}; "
                           f"known: {', '.join(PICTURES)}")
    return names


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "img",
                    help="folder of the PNG files (default docs/img)")
    ap.add_argument("--only", default=None,
                    help=f"comma-separated pictures to make (default all: {', '.join(PICTURES)})")
    ap.add_argument("--session", type=Path, default=None,
                    help="take fused-map, solved-puzzle and rerun-view from this recording "
                         "instead of running the default session")
    args = ap.parse_args(argv)
    try:
        out = check_out(args.out)
        names = chosen(args.only)
        if args.session is not None and not args.session.is_file():
            raise PictureError(f"--session {args.session}: no such file")
        with tempfile.TemporaryDirectory(prefix="jisa-pictures-") as tmp:
            src = Sources(Path(tmp), args.session)
            for name in names:
                start = time.monotonic()
                spec = PICTURES[name]
                path = out / f"{name}.png"
                size = save_png(path, spec.make(src), spec.colours)
                note = f" (over {MAX_BYTES // 1000} KB)" if size > MAX_BYTES else ""
                print(f"{path}: {size / 1000:.0f} KB{note}, {time.monotonic() - start:.1f} s",
                      flush=True)
    except PictureError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
