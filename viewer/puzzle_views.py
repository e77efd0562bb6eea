"""The puzzle agents' views as JPEG images, for the exports that carry images (Foxglove,
ROS 2): the largest cluster of each agent's assembly (`/puzzle/<agent>/assembly`, at
every `puzzle.clusters`), the temporary merge under review with its two pieces boxed red
or the trim frame boxed blue (`/review`, at the agent's `help.request`), and the
solution (`/solved`). Drawn from the pieces of the agent's `puzzle.task`; nothing for an
agent whose task the recording does not hold."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agents.puzzle.render import cluster_layout, solution_layout, tile_layout
from bus_schema import Envelope
from bus_schema.events import HelpRequest
from bus_schema.puzzle import PuzzleClusters, PuzzleSolved, PuzzleTask
from bus_schema.tasks import MERGE_APPROVAL, TRIM_APPROVAL

#: (x, y, w, h, rgb) of a box drawn into a view.
Box = tuple[int, int, int, int, tuple[int, int, int]]


@dataclass(frozen=True)
class PuzzleView:
    """One view: its topic, time (simulated ns), the agent (its frame) and the JPEG."""

    topic: str
    stamp_ns: int
    frame: str
    jpeg: bytes


def jpeg(img: np.ndarray[Any, Any], boxes: Iterable[Box] = ()) -> bytes:
    """An RGB image as JPEG (quality 85), with boxes drawn into it."""
    import cv2

    bgr = np.ascontiguousarray(np.asarray(img, np.uint8)[..., ::-1])
    for x, y, w, h, rgb in boxes:
        cv2.rectangle(bgr, (x, y), (x + w - 1, y + h - 1), rgb[::-1], 2)
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, 85])
    assert ok
    return buf.tobytes()


@dataclass
class PuzzleViews:
    """The fold: feed every event in recorded order to `project`."""

    pieces: dict[str, np.ndarray[Any, Any]] = field(default_factory=dict)

    def project(self, e: Envelope) -> list[PuzzleView]:
        b = e.body
        if isinstance(b, PuzzleTask):
            self.pieces[b.target] = b.pieces
        elif isinstance(b, PuzzleClusters):
            return self._assembly(e, b)
        elif isinstance(b, HelpRequest) and e.source != "coordinator":
            return self._review(e.stamp_ns, b)
        elif isinstance(b, PuzzleSolved) and e.source in self.pieces:
            img = tile_layout(self.pieces[e.source], solution_layout(b.grid, b.turns))
            return [PuzzleView(f"/puzzle/{e.source}/solved", e.stamp_ns, e.source, jpeg(img))]
        return []

    def _assembly(self, e: Envelope, b: PuzzleClusters) -> list[PuzzleView]:
        pieces = self.pieces.get(e.source)
        if pieces is None or len(b.layout) == 0:
            return []
        main = cluster_layout(b.layout, int(np.argmax(np.bincount(b.layout[:, 0]))))
        return [PuzzleView(f"/puzzle/{e.source}/assembly", e.stamp_ns, e.source,
                           jpeg(tile_layout(pieces, main)))]

    def _review(self, stamp_ns: int, b: HelpRequest) -> list[PuzzleView]:
        pieces = self.pieces.get(b.requester)
        layout = b.arrays.get("layout")
        if pieces is None or layout is None:
            return []
        p = pieces.shape[1]
        boxes: list[Box] = []
        if b.task == MERGE_APPROVAL:
            where = b.payload.get("location", {})
            boxes = [(int(x) * p, int(y) * p, p, p, (255, 40, 40)) for y, x in where.values()]
        elif b.task == TRIM_APPROVAL:
            f = b.payload["frame"]
            boxes = [(f["x"] * p, f["y"] * p, f["width"] * p, f["height"] * p, (40, 200, 255))]
        img = tile_layout(pieces, layout.astype(np.int64))
        return [PuzzleView(f"/puzzle/{b.requester}/review", stamp_ns, b.requester,
                           jpeg(img, boxes))]
