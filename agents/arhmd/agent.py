"""The AR-HMD agent as a reducer (paper: "AR-HMD Map Builder").

Theory of operation. The headset is carried by the supervisor; its pose comes with the
world's `slam.truth` (its own visual-inertial tracking, exact while it tracks, in the
robot's map frame: the transform between the frames is known). While the map builder
is switched on (intervention `headset.mapper`, off at the start) every pose update
ray-casts the world's 3D mesh (`World.raycast_3d`: every height, no glass) within a
window of `range_m` around the headset, over `azimuths` x `elevations` rays from eye
height, and updates its own log-odds occupancy grid of the shared geometry: the cell
of an obstacle hit gains `l_occ`, the cell where a ray meets the floor gains `l_free`
(the floor is visible there; cells a ray only passes over are left alone, since it
passes above whatever is low). Every `publish_every` updates the changed cells go out
as `slam.map_delta` (layer `headset`), with a keyframe every `keyframe_every` deltas.

SC event (tracking). Where the surfaces within `feature_radius_m` are poorly
textured (mean texture below `texture_threshold`), each update loses tracking with
probability `loss_p`; the headset then stops mapping and sends a `help.request`
(task `hmd_relocalize`, strategy `wait`). Any answer resumes it (an `edit` carries
the pose the supervisor gives; the headset re-anchors there); after that it cannot
lose tracking for `grace_s` seconds.
"""

from __future__ import annotations

import hashlib
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.grid.deltas import next_delta
from agents.grid.geometry import GridGeometry, geometry_of
from agents.sim.scenarios import scenario
from agents.sim.world import World
from bus_schema import Envelope, Event, key_expr
from bus_schema.events import (
    Error,
    HelpRequest,
    HelpResponse,
    HelpTimeout,
    Intervention,
    routed_to_agents,
)
from bus_schema.interventions import HeadsetMapper
from bus_schema.slam import SlamTruth
from bus_schema.tasks import HMD_RELOCALIZE

FloatArray = NDArray[np.float64]


@dataclass
class HeadsetState:
    agent_id: str
    world: World
    geometry: GridGeometry
    rng: np.random.Generator
    directions: FloatArray
    range_m: float
    eye_height: float
    l_occ: int
    l_free: int
    publish_every: int
    keyframe_every: int
    texture_threshold: float
    feature_radius: float
    loss_p: float
    grace_ns: int
    segments: FloatArray
    seg_texture: FloatArray
    logodds: NDArray[np.int16]
    #: per ray, constant while the headset is worn: its horizontal share and the slant
    #: range at which it meets the floor from eye height (inf for a ray that does not)
    horizontal: FloatArray
    t_floor: FloatArray
    mapper_on: bool = False
    tracking: bool = True
    pending: str | None = None
    requests: int = 0
    updates: int = 0
    seq: int = 0
    grace_until_ns: int = 0
    published: NDArray[np.int8] | None = None
    last_pose: FloatArray | None = None
    counts: Counter[str] = field(default_factory=Counter)


def _error(env: Envelope, reason: str) -> Error:
    return Error(stage="reducer", error_type="HeadsetRejected", reason=reason,
                 rejected_key=env.key, rejected_id=env.id)


def ray_directions(azimuths: int, elevations_deg: Sequence[float]) -> FloatArray:
    a = np.arange(azimuths) * (2 * np.pi / azimuths)
    e = np.radians(np.asarray(elevations_deg, dtype=np.float64))
    aa, ee = np.meshgrid(a, e)
    return np.stack([np.cos(ee) * np.cos(aa), np.cos(ee) * np.sin(aa), np.sin(ee)],
                    axis=-1).reshape(-1, 3)


def floor_ranges(directions: FloatArray, eye_height: float) -> FloatArray:
    """Slant range at which each ray from eye height meets the floor (inf: never)."""
    with np.errstate(divide="ignore"):
        return np.where(directions[:, 2] < 0, -eye_height / directions[:, 2], np.inf)


def _segment_distance(p: FloatArray, seg: FloatArray) -> FloatArray:
    a, b = seg[:, 0], seg[:, 1]
    ab = b - a
    t = np.clip(((p - a) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-12), 0.0, 1.0)
    return np.asarray(np.hypot(*(a + t[:, None] * ab - p).T))


class HeadsetAgent:
    kind = "arhmd"
    wants_clock = False

    def init(self, agent_id: str, config: Mapping[str, Any], seed: int) -> HeadsetState:
        world = scenario(str(config.get("scenario", "arena"))).world
        g = geometry_of(config)
        segs, tex = [], []
        for ob in world.obstacles:
            if ob.material == "glass":
                continue  # glass is invisible to the headset's cameras
            e = ob.edges()
            segs.append(e)
            tex += [ob.texture] * len(e)
        elevations = config.get("elevations_deg", (-70, -60, -50, -42, -35, -29, -24, -20,
                                                   -16, -12, -8, -4, 0, 6, 14))
        directions = ray_directions(int(config.get("azimuths", 120)), elevations)
        eye_height = float(config.get("eye_height", 1.6))
        return HeadsetState(
            agent_id=agent_id, world=world, geometry=g, rng=np.random.default_rng(seed),
            directions=directions, range_m=float(config.get("range_m", 4.0)),
            eye_height=eye_height,
            l_occ=round(float(config.get("l_occ", 0.85)) * 100),
            l_free=round(float(config.get("l_free", -0.4)) * 100),
            publish_every=int(config.get("publish_every", 5)),
            keyframe_every=int(config.get("keyframe_every", 10)),
            texture_threshold=float(config.get("texture_threshold", 0.2)),
            feature_radius=float(config.get("feature_radius_m", 2.5)),
            loss_p=float(config.get("loss_p", 0.05)),
            grace_ns=int(float(config.get("grace_s", 4.0)) * 1e9),
            segments=np.concatenate(segs), seg_texture=np.asarray(tex, dtype=np.float64),
            logodds=np.zeros((g.rows, g.cols), dtype=np.int16),
            horizontal=np.hypot(directions[:, 0], directions[:, 1]),
            t_floor=floor_ranges(directions, eye_height),
            mapper_on=bool(config.get("mapper_on", False)))

    def subscriptions(
        self, session: str, agent_id: str, config: Mapping[str, Any]
    ) -> Sequence[str]:
        return (key_expr(session, "*", SlamTruth.STREAM),
                *routed_to_agents(session))

    def digest(self, state: HeadsetState) -> str:
        h = hashlib.sha256(state.logodds.tobytes())
        h.update(f"{state.mapper_on}:{state.tracking}:{state.pending}:{state.updates}".encode())
        return h.hexdigest()[:16]

    def occupancy(self, state: HeadsetState) -> NDArray[np.int8]:
        lo = state.logodds
        return np.where(lo > 0, 100, np.where(lo < 0, 0, -1)).astype(np.int8)

    # ------------------------------------------------------------ dispatch

    def step(self, state: HeadsetState, env: Envelope) -> tuple[HeadsetState, Sequence[Event]]:
        b = env.body
        if isinstance(b, SlamTruth):
            return state, self._pose(state, env, np.asarray(b.headset, dtype=np.float64))
        if isinstance(b, Intervention):
            if b.target != state.agent_id:
                return state, ()
            if not isinstance(b.body, HeadsetMapper):
                return state, [_error(env, f"a headset takes no {type(b.body).TYPE}")]
            state.mapper_on = bool(b.body.on)
            state.last_pose = None
            state.counts["mapper_on" if b.body.on else "mapper_off"] += 1
            return state, self._publish(state) if not b.body.on else ()
        if isinstance(b, HelpResponse | HelpTimeout):
            if b.request_id != state.pending:
                if b.request_id.startswith(f"{state.agent_id}-"):
                    return state, [_error(env, f"no open request {b.request_id!r}")]
                return state, ()
            state.pending = None
            state.tracking = True
            state.last_pose = None
            state.grace_until_ns = env.stamp_ns + state.grace_ns
            state.counts["relocalized"] += 1
            return state, ()
        return state, ()

    def _pose(self, state: HeadsetState, env: Envelope, pose: FloatArray) -> list[Event]:
        if not state.mapper_on or not state.tracking:
            return []
        if state.last_pose is not None and np.array_equal(pose, state.last_pose):
            return []  # standing still: the same rays again would only saturate cells
        state.last_pose = pose
        if env.stamp_ns >= state.grace_until_ns and self._feature_poor(state, pose) and \
                state.rng.random() < state.loss_p:
            return self._lost(state, pose)
        self._integrate(state, pose)
        state.updates += 1
        if state.updates % state.publish_every == 0:
            return self._publish(state)
        return []

    def _feature_poor(self, state: HeadsetState, pose: FloatArray) -> bool:
        d = _segment_distance(pose[:2], state.segments)
        near = d <= state.feature_radius
        return bool(near.any() and state.seg_texture[near].mean() < state.texture_threshold)

    def _lost(self, state: HeadsetState, pose: FloatArray) -> list[Event]:
        state.tracking = False
        state.requests += 1
        state.pending = f"{state.agent_id}-{state.requests}"
        state.counts["tracking_lost"] += 1
        return [*self._publish(state), HelpRequest(
            request_id=state.pending, requester=state.agent_id, task=HMD_RELOCALIZE,
            sc_metric="tracking", sc_value=0.0, sc_threshold=1.0,
            no_response_strategy="wait", timeout_ns=0, blocking=False,
            payload={"last_pose": [round(float(v), 6) for v in pose]})]

    def _integrate(self, state: HeadsetState, pose: FloatArray) -> None:
        g, d = state.geometry, state.directions
        origin = np.array([pose[0], pose[1], state.eye_height])
        t = state.world.raycast_3d(origin, d, state.range_m / 0.5)  # slant range
        horiz, t_floor = state.horizontal, state.t_floor
        hit = np.isfinite(t) & (t < t_floor) & (t * horiz <= state.range_m)
        floor = ~hit & np.isfinite(t_floor) & (t_floor * horiz <= state.range_m)
        lo = state.logodds
        for mask, tt, gain in ((hit, t, state.l_occ), (floor, t_floor, state.l_free)):
            if not mask.any():
                continue
            pts = origin[None, :2] + (tt[mask, None] * d[mask, :2])
            cells = g.to_cells(pts)
            c, r = cells[:, 0], cells[:, 1]
            ok = (r >= 0) & (r < g.rows) & (c >= 0) & (c < g.cols)
            flat = np.unique(r[ok] * g.cols + c[ok])  # one update per cell per scan
            view = lo.reshape(-1)
            view[flat] = np.clip(view[flat].astype(np.int32) + gain, -400, 400)

    def _publish(self, state: HeadsetState) -> list[Event]:
        occ = self.occupancy(state)
        ev = next_delta("headset", state.seq, state.keyframe_every, state.geometry,
                        state.published, occ)
        if ev is None:
            return []
        state.published = occ
        state.seq += 1
        return [ev]
