"""SLAM entities of the viewer. The SLAM session's events (robot pose, particles,
N_eff, map deltas, the fused global map) register their projectors here as they land;
until then this contributes no view."""

from __future__ import annotations

from typing import Any


def views(state: Any) -> list[Any]:
    return []
