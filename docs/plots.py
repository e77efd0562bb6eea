"""The drawing behind `docs/pictures.py`: titled panels, stacks, a PNG writer that keeps
the files small, and the two plots drawn from recorded benchmark JSON files (ATE and
RPE per log; the loop grid). Pillow only (it comes with scikit-image and rerun-sdk):
its built-in scalable font, so a picture looks the same on every machine."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from PIL import Image, ImageDraw, ImageFont

from agents.robot.config import LASER_RANGE_SETS
from agents.robot.metrics import TARGET_ATE_M, TARGET_RPE10_M

RGB = tuple[int, int, int]
Picture = NDArray[np.uint8]
"""An RGB image, (H, W, 3) uint8."""

WHITE: RGB = (255, 255, 255)
BLACK: RGB = (0, 0, 0)
GREY: RGB = (110, 110, 110)
LIGHT: RGB = (225, 225, 225)
BLUE: RGB = (31, 119, 180)
ORANGE: RGB = (255, 127, 14)
RED: RGB = (214, 39, 40)


def font(size: int) -> ImageFont.FreeTypeFont | ImageFont.ImageFont:
    """Pillow's own font at `size` px (the bitmap one where Pillow has no FreeType)."""
    try:
        return ImageFont.load_default(size=size)
    except (TypeError, OSError, ImportError):
        return ImageFont.load_default()


def text_size(text: str, size: int) -> tuple[int, int]:
    left, top, right, bottom = font(size).getbbox(text)
    return int(right - left), int(bottom - top)


def canvas(height: int, width: int) -> tuple[Image.Image, ImageDraw.ImageDraw]:
    im = Image.new("RGB", (width, height), WHITE)
    return im, ImageDraw.Draw(im)


def titled(img: Picture, title: str, size: int = 18, pad: int = 8) -> Picture:
    """The image under a line of title, on white."""
    h = size + 2 * pad
    im, draw = canvas(h + img.shape[0], max(img.shape[1], text_size(title, size)[0] + 2 * pad))
    draw.text((pad, pad), title, fill=BLACK, font=font(size))
    im.paste(Image.fromarray(img), (0, h))
    return np.asarray(im, np.uint8).copy()


def stack(images: Sequence[Picture], axis: int, gap: int = 16) -> Picture:
    """Images one below the other (axis 0) or side by side (axis 1) on white, `gap` px
    apart, aligned to the top or the left."""
    if not images:
        raise ValueError("nothing to stack")
    along = sum(im.shape[axis] for im in images) + gap * (len(images) - 1)
    across = max(im.shape[1 - axis] for im in images)
    shape = (along, across, 3) if axis == 0 else (across, along, 3)
    out = np.full(shape, 255, np.uint8)
    at = 0
    for im in images:
        if axis == 0:
            out[at:at + im.shape[0], :im.shape[1]] = im
        else:
            out[:im.shape[0], at:at + im.shape[1]] = im
        at += im.shape[axis] + gap
    return out


def scaled(img: Picture, factor: float) -> Picture:
    """The image resized by `factor` (area-averaged), for photographs and screenshots."""
    h, w = img.shape[:2]
    size = (max(1, round(w * factor)), max(1, round(h * factor)))
    return np.asarray(Image.fromarray(img).resize(size, Image.Resampling.LANCZOS), np.uint8)


def save_png(path: Path, img: Picture, colours: int | None = None) -> int:
    """Write `img` as PNG; with `colours`, as a palette image of that many colours (a
    screenshot or photograph shrinks to about a third). Returns the file's size."""
    im = Image.fromarray(img)
    if colours is not None:
        im = im.quantize(colours, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    im.save(path, optimize=True)
    return path.stat().st_size


def nice_step(span: float, most: int) -> float:
    """The smallest of 1, 2 and 5 times a power of ten that divides `span` into at most
    `most` steps."""
    if span <= 0:
        return 1.0
    base = 10.0 ** math.floor(math.log10(span / most))
    for m in (1.0, 2.0, 5.0, 10.0):
        if span / (m * base) <= most:
            return m * base
    return 10 * base


def _ticks(lo: float, hi: float, most: int = 6) -> list[float]:
    step = nice_step(hi - lo, most)
    first = math.ceil(lo / step - 1e-9) * step
    return [round(first + k * step, 10) for k in range(int((hi - first) / step + 1e-9) + 1)]


def _label(v: float) -> str:
    return f"{v:g}"


# -- ATE and RPE per log ------------------------------------------------------------

#: The runs of the current SLAM default on the corrected logs (docs/slam.md, "Results").
#: The default filter's runs per log (docs/results/slam-weak-search-default.md): noise
#: seeds 0-2, 3-5, then 6-11 and 12-17 of the stand-ins and Freiburg.
LOG_FILES = ("slam-corridors2-calibration.json", "slam-corridors2-held-out.json",
             "slam-logs-weak-search-6-11.json", "slam-corridors2-freiburg-6-11.json",
             "slam-logs-weak-search-12-17.json", "slam-corridors-seeds-6-11.json")


def runs_per_log(files: Sequence[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    """Every run of the benchmark files, by log, in the order the logs first appear."""
    out: dict[str, list[dict[str, Any]]] = {}
    for data in files:
        for run in data["runs"]:
            out.setdefault(str(run["log"]), []).append(run)
    return out


def _bar_panel(per_log: dict[str, list[dict[str, Any]]], key: str, title: str,
               target: float) -> Picture:
    """Mean of `key` per log as a bar, each run as a dot, the target as a dashed line."""
    w, h, left, right, top, bottom = 680, 380, 64, 40, 40, 70
    hi = max([target, *(r[key] for runs in per_log.values() for r in runs)]) * 1.12
    im, draw = canvas(h, w)
    small, mid = font(13), font(15)

    def fy(v: float) -> float:
        return h - bottom - (h - top - bottom) * v / hi

    for v in _ticks(0.0, hi):
        draw.line([(left, fy(v)), (w - right, fy(v))], fill=LIGHT)
        draw.text((left - 6, fy(v)), _label(v), fill=BLACK, font=small, anchor="rm")
    slot = (w - left - right) / len(per_log)
    for k, (log, runs) in enumerate(per_log.items()):
        values = [float(r[key]) for r in runs]
        cx = left + slot * (k + 0.5)
        mean = float(np.mean(values))
        draw.rectangle([cx - slot * 0.3, fy(mean), cx + slot * 0.3, fy(0.0)],
                       fill=(174, 199, 232), outline=BLUE)
        draw.text((cx + slot * 0.32, fy(mean)), f"{mean:.3f}", fill=BLUE, font=font(11),
                  anchor="lm")
        for j, v in enumerate(values):  # the runs spread across the bar, in seed order
            dx = slot * 0.5 * ((j + 0.5) / len(values) - 0.5)
            draw.ellipse([cx + dx - 2.5, fy(v) - 2.5, cx + dx + 2.5, fy(v) + 2.5], fill=BLUE)
        draw.text((cx, h - bottom + 8), log, fill=BLACK, font=small, anchor="ma")
        draw.text((cx, h - bottom + 26), f"{len(values)} runs", fill=GREY, font=small,
                  anchor="ma")
    for x0 in range(left, w - right, 10):
        draw.line([(x0, fy(target)), (min(x0 + 5, w - right), fy(target))], fill=RED, width=2)
    draw.text((w - right - 4, fy(target) - 4), f"target {target:g} m", fill=RED, font=small,
              anchor="rb")
    draw.line([(left, top), (left, fy(0.0)), (w - right, fy(0.0))], fill=BLACK)
    draw.text((left, 12), title, fill=BLACK, font=mid)
    return np.asarray(im, np.uint8).copy()


def ate_per_log(files: Sequence[dict[str, Any]]) -> Picture:
    """ATE and RPE10 per log of the `benchmarks/slam_logs.py` runs, with the targets."""
    per_log = runs_per_log(files)
    panels = [_bar_panel(per_log, "ate_rmse_m", "ATE RMSE (m), per log", TARGET_ATE_M),
              _bar_panel(per_log, "rpe10_trans_m", "RPE over 10 scans, translation (m)",
                         TARGET_RPE10_M)]
    caption = ("bars: mean over the noise seeds (its value beside); dots: each seed; 30 "
               "particles, default odometry noise; freiburg is the real log, the others "
               "simulated stand-ins")
    return titled(stack(panels, axis=1), caption, size=14)


# -- the loop grid ------------------------------------------------------------------

SETS = ("A", "B", "C")
PARTICLES = (5, 50, 100)
SEEDS = (0, 1, 2)
#: The colour scale of the ATE: green at 0, through yellow, red at ATE_TOP m and above.
ATE_TOP_M = 0.45


def ate_colour(ate: float) -> RGB:
    t = min(max(ate / ATE_TOP_M, 0.0), 1.0)
    stops = ((0.0, (26, 152, 80)), (0.5, (254, 224, 139)), (1.0, (215, 48, 39)))
    for (t0, c0), (t1, c1) in itertools.pairwise(stops):
        if t <= t1:
            f = (t - t0) / (t1 - t0)
            return tuple(round(a + (b - a) * f) for a, b in zip(c0, c1, strict=True))  # type: ignore[return-value]
    return stops[-1][1]


def grid_cells(runs: Sequence[dict[str, Any]]) -> dict[tuple[str, int, int], dict[str, Any]]:
    """The loop grid's runs by (range set, particles, seed), from either file: `jisa
    bench slam` names the set `laser_range` and the count `particles`; the session
    benchmark names both in `set` (`A5`) and has one run per mode (JISA kept)."""
    out: dict[tuple[str, int, int], dict[str, Any]] = {}
    for r in runs:
        if "laser_range" in r:
            out[(str(r["laser_range"]), int(r["particles"]), int(r["seed"]))] = r
        elif r.get("mode", "jisa") == "jisa":
            out[(str(r["set"])[0], int(str(r["set"])[1:]), int(r["seed"]))] = r
    return out


def _grid_panel(cells: dict[tuple[str, int, int], dict[str, Any]], title: str) -> Picture:
    cw, ch, left, top, gap = 62, 50, 78, 64, 10
    w = left + len(PARTICLES) * (len(SEEDS) * cw + gap) + 6
    h = top + len(SETS) * ch + 10
    im, draw = canvas(h, w)
    small, mid = font(13), font(15)
    done = sum(1 for c in cells.values() if c["success"])
    draw.text((4, 8), f"{title}: success {done}/{len(cells)}", fill=BLACK, font=mid)
    for i, s in enumerate(SETS):
        draw.text((left - 8, top + ch * (i + 0.5) - 8), f"set {s}", fill=BLACK, font=small,
                  anchor="rm")
        draw.text((left - 8, top + ch * (i + 0.5) + 8), f"{LASER_RANGE_SETS[s][1]:g} m",
                  fill=GREY, font=font(11), anchor="rm")
    for j, n in enumerate(PARTICLES):
        x = left + j * (len(SEEDS) * cw + gap)
        draw.text((x + len(SEEDS) * cw / 2, top - 28), f"{n} particles", fill=BLACK,
                  font=small, anchor="ma")
        for k, seed in enumerate(SEEDS):
            draw.text((x + cw * (k + 0.5), top - 12), f"seed {seed}", fill=GREY, font=font(11),
                      anchor="ma")
            for i, s in enumerate(SETS):
                run = cells.get((s, n, seed))
                box = [x + cw * k + 1, top + ch * i + 1, x + cw * (k + 1) - 1,
                       top + ch * (i + 1) - 1]
                if run is None:
                    draw.rectangle(box, outline=LIGHT)
                    continue
                draw.rectangle(box, fill=ate_colour(float(run["ate_rmse_m"])))
                draw.text((box[0] + cw / 2 - 1, box[1] + 6), f"{run['ate_rmse_m']:.2f} m",
                          fill=BLACK, font=small, anchor="ma")
                if not run["success"]:  # the revisit test failed: the map overlays itself
                    draw.rectangle(box, outline=BLACK, width=3)
                    draw.text((box[0] + cw / 2 - 1, box[1] + 26), "overlay", fill=BLACK,
                              font=font(11), anchor="ma")
    return np.asarray(im, np.uint8).copy()


def _colour_bar() -> Picture:
    w, h, left = 900, 66, 20
    im, draw = canvas(h, w)
    small = font(12)
    bar = 340
    for x in range(bar):
        draw.line([(left + x, 6), (left + x, 22)], fill=ate_colour(ATE_TOP_M * x / bar))
    for v in _ticks(0.0, ATE_TOP_M, 5):
        draw.text((left + bar * v / ATE_TOP_M, 26), _label(v), fill=BLACK, font=small,
                  anchor="ma")
    draw.text((left + bar + 10, 8), "ATE RMSE (m)", fill=BLACK, font=small)
    draw.rectangle([left, 46, left + 14, 60], outline=BLACK, width=3)
    draw.text((left + 20, 46), "thick outline, \"overlay\": revisit test failed (an area "
              "drawn twice); sets A, B, C: the paper's laser ranges (their longest reading)",
              fill=BLACK, font=small)
    return np.asarray(im, np.uint8).copy()


def loop_grid(alone: Sequence[dict[str, Any]], jisa: Sequence[dict[str, Any]]) -> Picture:
    """The paper's loop grid (range sets A-C x 5/50/100 particles x seeds 0-2), each run
    coloured by its ATE: the filter alone, and the JISA sessions."""
    panels = [_grid_panel(grid_cells(alone), "the robot alone (jisa bench slam)"),
              _grid_panel(grid_cells(jisa), "JISA sessions (benchmarks/slam_jisa.py)")]
    return stack([stack(panels, axis=1, gap=24), _colour_bar()], axis=0, gap=4)
