"""The simulated world: a floor plan of extruded obstacles, ray-cast by sensors.

Each ``Obstacle`` is a polygon footprint extruded over a height range
``[z_min, z_max]`` with a material (``opaque`` or ``glass``) and a surface
``texture`` in [0, 1] (how feature-rich it looks to a camera: the headset's
tracking uses it). Sensors ask the world different questions:

- a 2D LiDAR at mounting height ``z`` sees the opaque obstacles whose height
  range contains ``z`` (``raycast(..., z=z)``): it misses what is above or below
  its plane and every glass pane;
- a depth sensor (the headset, next issue) ray-casts in 3D (``raycast_3d``): it
  sees vertical faces and the top/bottom faces at every height, but no glass.

The world is pure data and pure functions: no randomness, no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from agents.grid.geometry import GridGeometry
from agents.grid.rays import trace_rays

FloatArray = NDArray[np.float64]
Material = Literal["opaque", "glass"]


@dataclass(frozen=True)
class Obstacle:
    polygon: tuple[tuple[float, float], ...]  # footprint, counter-clockwise or not, open
    z_min: float = 0.0
    z_max: float = 2.5
    material: Material = "opaque"
    texture: float = 0.8
    name: str = ""

    def __post_init__(self) -> None:
        if len(self.polygon) < 2:
            raise ValueError("an obstacle needs at least two vertices")
        if not self.z_min < self.z_max:
            raise ValueError("z_min must be below z_max")
        if self.material not in ("opaque", "glass"):
            raise ValueError(f"unknown material {self.material!r}")

    def edges(self) -> FloatArray:
        p = np.asarray(self.polygon, dtype=np.float64)
        if len(p) == 2:
            return p[None, :, :]
        return np.stack([p, np.roll(p, -1, axis=0)], axis=1)


def box(x0: float, y0: float, x1: float, y1: float, **kw: object) -> Obstacle:
    return Obstacle(((x0, y0), (x1, y0), (x1, y1), (x0, y1)), **kw)  # type: ignore[arg-type]


def wall(x0: float, y0: float, x1: float, y1: float, thickness: float = 0.1,
         **kw: object) -> Obstacle:
    """A straight wall of some thickness, centred on the segment."""
    d = np.array([x1 - x0, y1 - y0])
    n = np.array([-d[1], d[0]]) / np.linalg.norm(d) * thickness / 2
    pts = ((x0 + n[0], y0 + n[1]), (x1 + n[0], y1 + n[1]), (x1 - n[0], y1 - n[1]),
           (x0 - n[0], y0 - n[1]))
    return Obstacle(pts, **kw)  # type: ignore[arg-type]


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    return np.asarray(a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0])


@dataclass(frozen=True)
class World:
    obstacles: tuple[Obstacle, ...]
    name: str = "world"
    _seg: FloatArray = field(init=False, repr=False)
    _seg_obstacle: NDArray[np.int64] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        segs, owner = [], []
        for i, ob in enumerate(self.obstacles):
            e = ob.edges()
            segs.append(e)
            owner.extend([i] * len(e))
        object.__setattr__(self, "_seg", np.concatenate(segs) if segs else np.zeros((0, 2, 2)))
        object.__setattr__(self, "_seg_obstacle", np.asarray(owner, dtype=np.int64))

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        p = self._seg.reshape(-1, 2)
        return float(p[:, 0].min()), float(p[:, 1].min()), float(p[:, 0].max()), float(
            p[:, 1].max())

    def _select(self, z: float | None, see_glass: bool) -> NDArray[np.bool_]:
        zmin = np.array([o.z_min for o in self.obstacles])
        zmax = np.array([o.z_max for o in self.obstacles])
        glass = np.array([o.material == "glass" for o in self.obstacles])
        ok = np.ones(len(self.obstacles), dtype=bool) if see_glass else ~glass
        if z is not None:
            ok &= (zmin <= z) & (z <= zmax)
        return ok[self._seg_obstacle]

    def raycast(self, origin: FloatArray, angles: FloatArray, max_range: float,
                z: float | None = None, see_glass: bool = False) -> FloatArray:
        """Distance along each planar ray to the first visible face; inf if none in range.

        ``z``: the sensor's height (only obstacles spanning it are seen); None sees
        obstacles of every height (a plan view).
        """
        o = np.asarray(origin, dtype=np.float64)[:2]
        seg = self._seg[self._select(z, see_glass)]
        # Only faces that can be within range.
        lo = seg.min(axis=1)
        hi = seg.max(axis=1)
        near = np.all(lo <= o + max_range, axis=1) & np.all(hi >= o - max_range, axis=1)
        seg = seg[near]
        u = np.stack([np.cos(angles), np.sin(angles)], axis=1)
        return self._first_hit(o, u, seg, max_range)

    @staticmethod
    def _first_hit(o: FloatArray, u: FloatArray, seg: FloatArray, max_range: float) -> FloatArray:
        if len(seg) == 0:
            return np.full(len(u), np.inf)
        a = seg[None, :, 0, :]
        e = seg[None, :, 1, :] - a
        ao = a - o
        den = _cross(u[:, None, :], e)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = _cross(ao, e) / den
            s = _cross(ao, u[:, None, :]) / den
        ok = (np.abs(den) > 1e-12) & (t > 1e-9) & (s >= 0) & (s <= 1) & (t <= max_range)
        t = np.where(ok, t, np.inf)
        return np.asarray(t.min(axis=1))

    def raycast_3d(self, origin: FloatArray, directions: FloatArray, max_range: float,
                   see_glass: bool = False) -> FloatArray:
        """Distance along 3D rays (B, 3) to the first obstacle face (sides, tops, bottoms).

        For a height-aware sensor such as the headset's depth camera. Returns inf when
        nothing is hit within ``max_range``. The floor is not an obstacle.
        """
        o = np.asarray(origin, dtype=np.float64)
        d = np.asarray(directions, dtype=np.float64)
        d = d / np.linalg.norm(d, axis=1, keepdims=True)
        best = np.full(len(d), np.inf)
        h = d[:, :2]
        for i, ob in enumerate(self.obstacles):
            if ob.material == "glass" and not see_glass:
                continue
            seg = self._seg[self._seg_obstacle == i]
            # Side faces: planar intersection with the un-normalised horizontal part.
            a = seg[None, :, 0, :]
            e = seg[None, :, 1, :] - a
            ao = a - o[:2]
            den = _cross(h[:, None, :], e)
            with np.errstate(divide="ignore", invalid="ignore"):
                t = _cross(ao, e) / den
                s = _cross(ao, h[:, None, :]) / den
                z = o[2] + t * d[:, None, 2]
            ok = ((np.abs(den) > 1e-12) & (t > 1e-9) & (s >= 0) & (s <= 1)
                  & (z >= ob.z_min) & (z <= ob.z_max))
            best = np.minimum(best, np.where(ok, t, np.inf).min(axis=1))
            # Top and bottom faces (closed footprints only).
            if len(ob.polygon) >= 3:
                poly = np.asarray(ob.polygon)
                for zc in (ob.z_min, ob.z_max):
                    with np.errstate(divide="ignore", invalid="ignore"):
                        tc = (zc - o[2]) / d[:, 2]
                    pts = o[:2] + np.where(np.isfinite(tc), tc, 0.0)[:, None] * h
                    inside = _point_in_polygon(pts, poly) & np.isfinite(tc) & (tc > 1e-9)
                    best = np.minimum(best, np.where(inside, tc, np.inf))
        return np.where(best <= max_range, best, np.inf)

    def truth_grid(self, delta: float = 0.05, margin: float = 1.0, z: float | None = None,
                   see_glass: bool = True) -> tuple[NDArray[np.bool_], GridGeometry]:
        """Occupied cells of the obstacle faces (plan view), in the world frame, on a grid
        covering the world with ``margin`` to spare (`faces_in` on that grid).

        Default: every obstacle at every height, glass included (the true floor plan).
        ``z`` / ``see_glass=False`` give what a LiDAR at height ``z`` can see.
        """
        x0, y0, x1, y1 = self.bounds
        g = GridGeometry.covering(x0 - margin, y0 - margin, x1 + margin, y1 + margin, delta)
        return self.faces_in(g, z, see_glass), g

    def faces_in(self, g: GridGeometry, z: float | None = None, see_glass: bool = True
                 ) -> NDArray[np.bool_]:
        """The cells of grid ``g`` an obstacle face crosses (faces outside ``g`` are cut
        off); ``z`` and ``see_glass`` as in `truth_grid`."""
        grid = np.zeros((g.rows, g.cols), dtype=bool)
        seg = self._seg[self._select(z, see_glass)]
        if len(seg):
            start = g.to_cells(seg[:, 0, :])
            end = g.to_cells(seg[:, 1, :])
            cols, rows, _ = trace_rays(start, end)
            cols, rows = np.r_[cols, end[:, 0]], np.r_[rows, end[:, 1]]
            ok = (rows >= 0) & (rows < g.rows) & (cols >= 0) & (cols < g.cols)
            grid[rows[ok], cols[ok]] = True
        return grid


def _point_in_polygon(pts: FloatArray, poly: FloatArray) -> NDArray[np.bool_]:
    """Even-odd rule, vectorised over points."""
    a = poly
    b = np.roll(poly, -1, axis=0)
    px, py = pts[:, 0:1], pts[:, 1:2]
    crosses = (a[None, :, 1] > py) != (b[None, :, 1] > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        xi = a[None, :, 0] + (py - a[None, :, 1]) * (b[None, :, 0] - a[None, :, 0]) / (
            b[None, :, 1] - a[None, :, 1])
    return np.asarray((np.sum(crosses & (px < xi), axis=1) % 2) == 1)
