"""`jisa inspect --out` for puzzle sessions: each puzzle's clusters at the chosen time as
PNG (the largest cluster, and all clusters side by side), and the solution if there is
one by then."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from bus_schema import Envelope
from bus_schema.puzzle import PuzzleClusters, PuzzleSolved, PuzzleTask

from .inspect import FOLDS


def _save_png(path: Path, rgb: np.ndarray[Any, Any]) -> None:
    import cv2

    img = rgb if rgb.ndim == 3 else rgb[:, :, None]
    if img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    if not cv2.imwrite(str(path), img):
        raise OSError(f"cannot write {path}")


def fold_puzzles(events: Iterable[Envelope], out: Path) -> dict[str, Any]:
    from agents.puzzle.render import cluster_layout, render_layout, solution_layout

    pieces: dict[str, np.ndarray[Any, Any]] = {}
    clusters: dict[str, PuzzleClusters] = {}
    solved: dict[str, PuzzleSolved] = {}
    for e in events:
        b = e.body
        if isinstance(b, PuzzleTask):
            pieces[b.target] = b.pieces
        elif isinstance(b, PuzzleClusters):
            clusters[e.source] = b
        elif isinstance(b, PuzzleSolved):
            solved[e.source] = b
    report: dict[str, Any] = {}
    for agent, snap in sorted(clusters.items()):
        p = pieces.get(agent)
        if p is None:
            continue
        ids, counts = np.unique(snap.layout[:, 0], return_counts=True)
        order = ids[np.argsort(-counts, kind="stable")]
        images = []
        for cid in order:
            images.append(render_layout(p.astype(np.float32),
                                        cluster_layout(snap.layout, int(cid))))
        _save_png(out / f"{agent}-largest-cluster.png", images[0])
        h = max(im.shape[0] for im in images[:12])
        strip = np.concatenate([np.pad(im, ((0, h - im.shape[0]), (0, 4), (0, 0)))
                                for im in images[:12]], axis=1)
        _save_png(out / f"{agent}-clusters.png", strip)
        row: dict[str, Any] = {"phase": snap.phase, "clusters": len(ids),
                               "completion": snap.completion, "merges": snap.merges}
        if agent in solved:
            s = solved[agent]
            _save_png(out / f"{agent}-solved.png",
                      render_layout(p.astype(np.float32), solution_layout(s.grid, s.turns)))
            row["solved"] = True
        report[agent] = row
    return report


FOLDS["puzzles"] = fold_puzzles
