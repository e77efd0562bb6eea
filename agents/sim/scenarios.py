"""Scenarios: the paper's arena, a ~170 m building loop, a ~250 m loop of long bare
corridors (driven either way round), an office floor of small rooms, and the run
simulator.

``simulate(scenario, laser_range, seed)`` drives the robot along the scenario's
path and returns the scan events (odometry embedded) with the ground truth. The
world layout is fixed; ``seed`` only draws the odometry and range noise, so runs
with different seeds are repetitions of the same experiment.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from agents.grid.geometry import GridGeometry, geometry_of
from agents.robot.config import LASER_RANGE_SETS
from agents.robot.events import LaserScan
from agents.sim.carmen import format_flaser
from agents.sim.lidar import Lidar
from agents.sim.robot import DiffDrive, drive
from agents.sim.world import Obstacle, World, box, wall

FloatArray = NDArray[np.float64]

#: The shared grid of each world: every map of a session (robot, headset, merged,
#: global) uses it.
ARENA_GEOMETRY = {"x0": -2.0, "y0": -2.0, "delta": 0.05, "rows": 241, "cols": 801}
#: The loop's (the loop is driven along its path by the operator).
LOOP_GEOMETRY = {"x0": -3.0, "y0": -3.0, "delta": 0.05, "rows": 821, "cols": 1121}
#: The long corridors' (a 64 x 56 m loop).
CORRIDORS_GEOMETRY = {"x0": -3.0, "y0": -3.0, "delta": 0.05, "rows": 1241, "cols": 1401}
#: The office floor's (a 36 x 24 m corridor loop with rooms either side).
OFFICES_GEOMETRY = {"x0": -7.0, "y0": -7.0, "delta": 0.05, "rows": 761, "cols": 1001}

LIDAR_HEIGHT = 0.3
POOR_TEXTURE = 0.05


@dataclass(frozen=True)
class Scenario:
    name: str
    world: World
    path: FloatArray  # (K, 2) waypoints driven in order
    robot: DiffDrive
    scan_every: int = 2  # one scan every this many control steps
    regions: tuple[tuple[str, tuple[float, float, float, float]], ...] = ()


def arena() -> Scenario:
    """The paper's arena (Fig. "Blueprint of the testing arena").

    Region I (x 0..10): a room whose obstacles 1-5 lie outside the LiDAR plane
    (low boxes, a table top, a shelf, a hanging panel) plus pillars it can see;
    its exit to Region II is 0.4 m wide, too narrow for the robot. Region II
    (x 10..28): a long corridor with poorly textured walls. Region III (x 28..36):
    a room with two glass walls facing each other. The robot is driven in Region I.
    """
    o: list[Obstacle] = []
    # Region I outer walls, exit gap at y 3.8..4.2 in the east wall.
    o += [wall(0, 0, 10, 0), wall(0, 8, 10, 8), wall(0, 0, 0, 8), wall(10, 0, 10, 3.8),
          wall(10, 4.2, 10, 8)]
    o += [box(2.0, 5.5, 2.6, 6.1, name="pillar-a"), box(7.0, 1.8, 7.5, 2.3, name="pillar-b"),
          box(5.0, 7.0, 6.5, 7.9, name="cabinet")]
    o += [
        box(2.5, 1.5, 3.3, 2.2, z_max=0.15, name="1-low-box"),
        box(4.5, 4.0, 6.0, 4.8, z_min=0.70, z_max=0.75, name="2-table-top"),
        box(8.2, 5.5, 9.6, 6.0, z_min=0.5, z_max=2.0, name="3-shelf"),
        box(1.0, 3.5, 1.8, 4.3, z_max=0.2, name="4-low-platform"),
        box(6.5, 5.8, 7.3, 6.0, z_min=1.2, z_max=1.5, name="5-hanging-panel"),
    ]
    # Region II: corridor, poorly textured.
    o += [wall(10, 3.0, 28, 3.0, texture=POOR_TEXTURE),
          wall(10, 5.0, 28, 5.0, texture=POOR_TEXTURE)]
    # Region III: room with two facing glass walls.
    o += [wall(28, 0, 36, 0), wall(28, 8, 36, 8), wall(36, 0, 36, 8), wall(28, 0, 28, 3.0),
          wall(28, 5.0, 28, 8)]
    o += [wall(29.5, 2.0, 34.5, 2.0, material="glass", texture=0.0, name="glass-south"),
          wall(29.5, 6.0, 34.5, 6.0, material="glass", texture=0.0, name="glass-north")]
    path = np.array([[1.0, 1.0], [8.5, 1.0], [9.0, 4.0], [8.0, 7.0], [4.0, 6.5], [1.0, 7.0],
                     [0.8, 5.0], [3.5, 3.0], [6.5, 3.2], [8.5, 1.0], [1.0, 1.0]])
    regions = (("I", (0.0, 0.0, 10.0, 8.0)), ("II", (10.0, 3.0, 28.0, 5.0)),
               ("III", (28.0, 0.0, 36.0, 8.0)))
    return Scenario("arena", World(tuple(o), "arena"), path, DiffDrive(), regions=regions)


def loop() -> Scenario:
    """A building loop of about 170 m: corridors 2.4 m wide around a 50 x 35 m block.

    Door recesses, pillars and side rooms are placed by a fixed layout generator
    (layout seed 101, independent of the run seed); some stretches are bare, which
    is what makes short laser ranges fail (the paper's success rate).
    """
    rng = np.random.default_rng(101)
    o: list[Obstacle] = []
    w2 = 1.2
    corners = [(0.0, 0.0), (50.0, 0.0), (50.0, 35.0), (0.0, 35.0)]
    for i in range(4):
        (ax, ay), (bx, by) = corners[i], corners[(i + 1) % 4]
        d = np.array([bx - ax, by - ay])
        length = float(np.linalg.norm(d))
        u = d / length
        n = np.array([-u[1], u[0]])  # points into the block (counter-clockwise loop)
        for side, sign in (("inner", 1.0), ("outer", -1.0)):
            off = n * w2 * sign
            s = -w2 if side == "outer" else w2
            e = length + w2 if side == "outer" else length - w2
            # Split the wall with door recesses at random positions.
            cuts = []
            pos = s + 2.0
            while pos < e - 3.0:
                pos += float(rng.uniform(2.5, 9.0))
                if pos < e - 2.0 and rng.uniform() < 0.6:
                    cuts.append(pos)
            cur = s
            for c in cuts:
                width = float(rng.uniform(0.8, 1.4))
                depth = float(rng.uniform(0.3, 1.0)) * sign
                p0 = np.array([ax, ay]) + u * cur + off
                p1 = np.array([ax, ay]) + u * c + off
                o.append(wall(*p0, *p1))
                q0 = p1
                q1 = p1 + n * depth
                q2 = q1 + u * width
                q3 = q0 + u * width
                o += [wall(*q0, *q1), wall(*q1, *q2), wall(*q2, *q3)]
                cur = c + width
            p0 = np.array([ax, ay]) + u * cur + off
            p1 = np.array([ax, ay]) + u * e + off
            o.append(wall(*p0, *p1))
        # A few pillars / boxes along the corridor.
        for _ in range(int(rng.integers(2, 5))):
            t = float(rng.uniform(3.0, length - 3.0))
            sign = 1.0 if rng.uniform() < 0.5 else -1.0
            centre = np.array([ax, ay]) + u * t + n * sign * (w2 - 0.25)
            o.append(box(centre[0] - 0.15, centre[1] - 0.15, centre[0] + 0.15, centre[1] + 0.15))
    path = np.array([*corners, corners[0], (8.0, 0.0)])
    return Scenario("loop", World(tuple(o), "loop"), path, DiffDrive(), scan_every=2)


def _bare_wall(a: FloatArray, b: FloatArray, into: FloatArray, rng: np.random.Generator,
               depth_sign: float) -> list[Obstacle]:
    """A straight wall from ``a`` to ``b`` with a few door recesses (one per 12-30 m,
    each with probability 0.5), recessed away from the corridor (``into``, a unit
    vector, times ``depth_sign``): a wall that says almost nothing about the position
    along it."""
    length = float(np.linalg.norm(b - a))
    u = (b - a) / length
    out: list[Obstacle] = []
    cur = 0.0
    pos = 4.0
    while True:
        pos += float(rng.uniform(12.0, 30.0))
        if pos > length - 4.0:
            break
        if rng.uniform() >= 0.5:
            continue
        width = float(rng.uniform(0.9, 1.2))
        depth = float(rng.uniform(0.2, 0.5)) * depth_sign
        q0, q3 = a + u * pos, a + u * (pos + width)
        q1, q2 = q0 + into * depth, q3 + into * depth
        out += [wall(*(a + u * cur), *q0), wall(*q0, *q1), wall(*q1, *q2), wall(*q2, *q3)]
        cur = pos + width
    out.append(wall(*(a + u * cur), *b))
    return out


def corridors(clockwise: bool = False) -> Scenario:
    """A square loop of long corridors, 64 x 56 m (about 250 m driven), 2 m wide, with
    one cross corridor each way (at x = 28 and y = 24, so the loop is not symmetric);
    the walls are bare but for a door recess every 25-60 m or so (layout seed 202,
    independent of the run seed). Between the junctions and the corners a corridor
    runs 24-34 m with nothing but its side walls: a scan pins the robot across it,
    not along it (the long-corridor failure: along-track drift). The robot drives the
    outer loop once and 8 m on past the start: counter-clockwise, the blocks and the
    cross corridors on its left; ``clockwise`` drives the same loop the other way round
    (scenario ``corridors-cw``), so that a bias of the filter that follows the side the
    walls are on shows as the opposite sign (docs/results/slam-heading-drift.md)."""
    rng = np.random.default_rng(202)
    lx, ly, cx, cy, w = 64.0, 56.0, 28.0, 24.0, 1.0
    o: list[Obstacle] = []

    def side(x0: float, y0: float, x1: float, y1: float, into: tuple[float, float]) -> None:
        o.extend(_bare_wall(np.array([x0, y0]), np.array([x1, y1]), np.array(into), rng,
                            1.0))

    # The outer walls, recesses pointing outwards.
    side(-w, -w, lx + w, -w, (0.0, -1.0))
    side(lx + w, -w, lx + w, ly + w, (1.0, 0.0))
    side(lx + w, ly + w, -w, ly + w, (0.0, 1.0))
    side(-w, ly + w, -w, -w, (-1.0, 0.0))
    # Four solid blocks between the loop and the cross corridors; each face's recesses
    # point into its block.
    for bx0, bx1 in ((w, cx - w), (cx + w, lx - w)):
        for by0, by1 in ((w, cy - w), (cy + w, ly - w)):
            side(bx0, by0, bx1, by0, (0.0, 1.0))
            side(bx1, by0, bx1, by1, (-1.0, 0.0))
            side(bx1, by1, bx0, by1, (0.0, -1.0))
            side(bx0, by1, bx0, by0, (1.0, 0.0))
    if clockwise:
        corners = [(0.0, 0.0), (0.0, ly), (lx, ly), (lx, 0.0)]
        path = np.array([*corners, corners[0], (0.0, 8.0)])
    else:
        corners = [(0.0, 0.0), (lx, 0.0), (lx, ly), (0.0, ly)]
        path = np.array([*corners, corners[0], (8.0, 0.0)])
    return Scenario("corridors-cw" if clockwise else "corridors", World(tuple(o), "corridors"),
                    path, DiffDrive(), scan_every=2)


def corridors_clockwise() -> Scenario:
    """``corridors`` driven clockwise: the same walls on the other side of the robot, so
    that a cure for the corridors is judged on both (docs/results/slam-heading-drift.md)."""
    return corridors(clockwise=True)


#: ``offices``: the corridor's half width, the rooms' depth and width, the doors' width (m).
CORRIDOR_HALF_WIDTH = 1.0
ROOM_DEPTH = 4.0
ROOM_WIDTH = 4.0
DOOR_WIDTH = 1.0


def _room_row(a: FloatArray, u: FloatArray, side: FloatArray, length: float, inner: bool,
              rng: np.random.Generator) -> tuple[list[Obstacle], list[float]]:
    """One side of an ``offices`` leg from ``a`` along ``u`` (``side``: the unit normal
    towards this side): its corridor wall with a door per room, the rooms' partitions and
    back wall, and a cabinet at the back of about half the rooms. Returns the obstacles
    and where along the leg each door starts. An inner corridor wall stops at the inner
    corners, an outer one runs past them by the corridor's half width."""
    w = CORRIDOR_HALF_WIDTH

    def at(t: float, depth: float) -> FloatArray:
        return np.asarray(a + u * t + side * depth, dtype=np.float64)

    rooms = int((length - 10.0) // ROOM_WIDTH)
    first = 0.5 * (length - rooms * ROOM_WIDTH)
    out: list[Obstacle] = []
    doors: list[float] = []
    for k in range(rooms):
        t0 = first + k * ROOM_WIDTH
        doors.append(float(rng.uniform(t0 + 0.5, t0 + ROOM_WIDTH - 0.5 - DOOR_WIDTH)))
        for t in (t0, t0 + ROOM_WIDTH):  # the partitions
            out.append(wall(*at(t, w), *at(t, w + ROOM_DEPTH)))
        if rng.uniform() < 0.5:
            c = at(float(rng.uniform(t0 + 0.6, t0 + ROOM_WIDTH - 0.6)), w + ROOM_DEPTH - 0.5)
            out.append(box(c[0] - 0.3, c[1] - 0.3, c[0] + 0.3, c[1] + 0.3))
    cur = w if inner else -w
    for d0 in doors:
        out.append(wall(*at(cur, w), *at(d0, w)))
        cur = d0 + DOOR_WIDTH
    out.append(wall(*at(cur, w), *at(length - w if inner else length + w, w)))
    if rooms:  # the rooms' back wall
        out.append(wall(*at(first, w + ROOM_DEPTH), *at(first + rooms * ROOM_WIDTH,
                                                         w + ROOM_DEPTH)))
    return out, doors


def offices() -> Scenario:
    """An office floor of many small rooms: a corridor loop 2 m wide around a 36 x 24 m
    rectangle, with 4 x 4 m rooms on both sides of every leg (none within 5 m of a
    corner), each opening onto the corridor by a 1 m door at a random place, about half of
    them with a cabinet at the back (layout seed 303, independent of the run seed). The
    robot drives the loop counter-clockwise, looks into one room on each leg (through
    its door to the middle of the room and back out), and drives 8 m on past the start.
    A stand-in for the issue's "office building with many small rooms" kind of log,
    which no setting of the filter was chosen on."""
    rng = np.random.default_rng(303)
    lx, ly = 36.0, 24.0
    corners = [(0.0, 0.0), (lx, 0.0), (lx, ly), (0.0, ly)]
    o: list[Obstacle] = []
    path: list[tuple[float, float]] = [corners[0]]
    for i in range(4):
        a = np.array(corners[i])
        b = np.array(corners[(i + 1) % 4])
        length = float(np.linalg.norm(b - a))
        u = (b - a) / length
        n = np.array([-u[1], u[0]])  # into the block: the loop is counter-clockwise
        visit_side = 1.0 if i % 2 else -1.0  # the middle room, outside on legs 1 and 3
        for sign in (1.0, -1.0):
            walls, doors = _room_row(a, u, n * sign, length, inner=sign > 0, rng=rng)
            o += walls
            if sign == visit_side and doors:
                door = a + u * (doors[len(doors) // 2] + DOOR_WIDTH / 2)
                inside = door + n * sign * (CORRIDOR_HALF_WIDTH + ROOM_DEPTH / 2)
                path += [(float(door[0]), float(door[1])),
                         (float(inside[0]), float(inside[1])),
                         (float(door[0]), float(door[1]))]
        path.append((float(b[0]), float(b[1])))
    path.append((8.0, 0.0))
    return Scenario("offices", World(tuple(o), "offices"), np.array(path), DiffDrive(),
                    scan_every=2)


SCENARIOS: dict[str, Callable[[], Scenario]] = {"arena": arena, "loop": loop,
                                                "corridors": corridors,
                                                "corridors-cw": corridors_clockwise,
                                                "offices": offices}


def scenario(name: str) -> Scenario:
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; choose one of {', '.join(SCENARIOS)}")
    return SCENARIOS[name]()


@dataclass(frozen=True)
class SimRun:
    scenario: Scenario
    lidar: Lidar
    scans: list[LaserScan]
    ground_truth: FloatArray  # (len(scans), 3)

    @property
    def odometry_at_scans(self) -> FloatArray:
        return np.array([s.odom for s in self.scans])

    def subsampled(self, spacing: float, turn: float = 0.5) -> SimRun:
        """Only the scans at least ``spacing`` m or ``turn`` rad (true motion) from the
        last kept one, the first always kept: how corrected logs are thinned (one
        scan per filter update of the mapper that wrote them)."""
        keep = [0]
        for k in range(1, len(self.scans)):
            a, b = self.ground_truth[keep[-1]], self.ground_truth[k]
            dth = abs((b[2] - a[2] + np.pi) % (2 * np.pi) - np.pi)
            if np.hypot(b[0] - a[0], b[1] - a[1]) >= spacing or dth >= turn:
                keep.append(k)
        return SimRun(self.scenario, self.lidar, [self.scans[k] for k in keep],
                      self.ground_truth[keep])

    def carmen_lines(self, corrected: bool = True) -> list[str]:
        """The run as a CARMEN log: ``corrected`` writes truth in both pose fields."""
        out = []
        for s, gt in zip(self.scans, self.ground_truth, strict=True):
            odom = gt if corrected else s.odom
            out.append(format_flaser(s.ranges, gt, odom, s.stamp_ns / 1e9))
        return out


def simulate(sc: Scenario, laser_range: str = "C", seed: int = 0,
             max_scans: int | None = None, lidar: Lidar | None = None) -> SimRun:
    if laser_range not in LASER_RANGE_SETS:
        raise ValueError(f"unknown laser range set {laser_range!r}")
    lidar = lidar or Lidar.for_range_set(laser_range, mount_height=LIDAR_HEIGHT)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 5]))
    scan_rng = np.random.default_rng(np.random.SeedSequence([seed, 6]))
    scans: list[LaserScan] = []
    truth: list[FloatArray] = []
    for k, tick in enumerate(drive(sc.path, sc.robot, rng)):
        if k % sc.scan_every:
            continue
        ranges = lidar.scan(sc.world, tick.truth, scan_rng)
        scans.append(LaserScan(tick.stamp_ns, ranges, lidar.angles, tick.odom))
        truth.append(tick.truth)
        if max_scans is not None and len(scans) >= max_scans:
            break
    return SimRun(sc, lidar, scans, np.array(truth))


#: The shared grid of each scenario's world (``shared_geometry``).
WORLD_GEOMETRY = {"arena": ARENA_GEOMETRY, "loop": LOOP_GEOMETRY,
                  "corridors": CORRIDORS_GEOMETRY, "corridors-cw": CORRIDORS_GEOMETRY,
                  "offices": OFFICES_GEOMETRY}


def shared_geometry(world: str) -> GridGeometry:
    """The shared grid of the world of scenario `world` (``arena``, ``loop``,
    ``corridors``, ``corridors-cw`` or ``offices``; the loop's for any other) as a
    geometry."""
    return geometry_of({"geometry": WORLD_GEOMETRY.get(world, LOOP_GEOMETRY)})
