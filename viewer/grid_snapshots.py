"""The map deltas of a recording folded per layer, and when each layer's whole grid is
due to be sent to a viewer that draws grids, not deltas (the Foxglove and the ROS 2
exports): at every keyframe, between keyframes at most once every `every_ns` of
simulated time, and at the end for changes not yet sent."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bus_schema.slam import SlamMapDelta

#: A grid's geometry: (x0, y0, delta, rows, cols); cell (row, col) lies at
#: (x0 + col * delta, y0 + row * delta), row-major from the lower-left corner.
Geometry = tuple[float, float, float, int, int]


@dataclass
class GridLayer:
    geometry: Geometry
    grid: np.ndarray[Any, Any]
    stamp_ns: int
    sent_ns: int | None = None
    dirty: bool = True


@dataclass
class GridSnapshots:
    """Feed every map delta in recorded order to `fold`; it returns the layer when its
    grid is due now (marked sent). `finish` gives the layers with changes not sent."""

    every_ns: int = 1_000_000_000
    layers: dict[str, GridLayer] = field(default_factory=dict)

    def fold(self, stamp_ns: int, b: SlamMapDelta) -> GridLayer | None:
        layer = self.layers.get(b.layer)
        try:
            grid = b.fold_layer((layer.grid, layer.geometry) if layer else None)
        except ValueError:  # a delta that does not fit its grid: nothing to show
            return None
        if layer is None or layer.geometry != b.geometry:
            layer = self.layers[b.layer] = GridLayer(b.geometry, grid, stamp_ns,
                                                     layer.sent_ns if layer else None)
        layer.grid, layer.stamp_ns, layer.dirty = grid, stamp_ns, True
        if b.keyframe or layer.sent_ns is None or stamp_ns - layer.sent_ns >= self.every_ns:
            return self._sent(layer)
        return None

    def finish(self) -> list[tuple[str, GridLayer]]:
        """The layers (by name) with changes not sent yet, marked sent."""
        return [(name, self._sent(layer)) for name, layer in sorted(self.layers.items())
                if layer.dirty]

    @staticmethod
    def _sent(layer: GridLayer) -> GridLayer:
        layer.sent_ns, layer.dirty = layer.stamp_ns, False
        return layer
