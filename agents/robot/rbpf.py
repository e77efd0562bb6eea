"""The Rao-Blackwellized particle filter (GMapping style) as a reducer.

Theory of operation
-------------------
``RBPF.step(event)`` consumes one input event and returns the output events it
causes; that is the whole interface (DESIGN.md rule 1). The filter never reads a
clock (time is the event's ``stamp_ns``), draws randomness only from its own
``numpy.random.Generator`` seeded from ``seed``, and does no I/O: the same seed
and the same events give the same outputs and the same maps, bit for bit.

Inputs:
- ``LaserScan``: ranges + beam angles + the odometry pose at that scan. Every scan
  propagates the particles with the motion model (paper: pose propagation). Once
  the robot has travelled ``linear_update`` or turned ``angular_update`` since the
  last full update, the full update runs: scan matching of every particle in its
  own map (the climbs, with ``line_refine`` refined along the scan's own surface
  normals, then fused with the motion prior: ``_finish_match``), importance
  weighting with the scan likelihood, N_eff, low-variance
  resampling when ``N_eff < resample_threshold * N``, and the map update.
- ``Odometry``: an odometry pose between scans (propagation only).
- ``PoseCorrection``: a pose given by the supervisor, uncertain: each particle's
  pose is drawn from ``N(mu, Sigma)`` and the weights are reset. With nothing held
  (an unasked correction) the first particle, the best of equals, takes ``mu`` itself
  (the pose published until the next full update is the supervisor's); the last
  scan is already in every map, at the position the supervisor overrules, so the
  scan matching and weighting of the paper's SC handler run at the next full
  update, on a fresh scan, with every match gated to the correction's 99% ellipse
  (moved by the odometry since).
- Held updates (JISA pose SC): a ``LaserScan`` with ``ask_below`` > 0 whose full
  update leaves ``N_eff / N`` below it stops before resampling: its scan is in no
  map yet and its trajectory nodes are provisional. A ``PoseApproval`` lets the
  update go on as it stood (resampling, the scan into the maps). A
  ``PoseCorrection`` while held is the paper's augmented pose in full: every
  particle drawn from ``N(mu, Sigma)``, scan-matched on the held scan in its own
  map (which that scan is not in; with ``correction_gate`` a match may not leave the
  correction's 99% ellipse), weighted on it times the prior's ratio at the matched
  and the drawn pose (``correction_prior_ratio``), resampled; the held nodes take
  the new poses and only then is the scan drawn into the maps (``_resolve``). A full
  update that falls due while one is held lets it go on first.

Outputs: one ``PoseEstimate`` per scan / correction (the best particle at a full
update; the weighted mean and covariance of the particle cloud; ``n_eff``) and,
after every map update, one ``MapDelta`` of the best particle's occupancy map (the
cells that changed since the previous delta; a full keyframe every
``keyframe_every`` deltas, whenever the grid grows, and whenever the best particle
changes).

Between full updates every particle's pose at the scan is its pose at the last
full update moved by the odometry since (GMapping's map->odom correction, per
particle); a scan at least ``BETWEEN_MATCH_FRACTION`` of the update distance or
angle away from the previous scan is not redundant and is scan-matched too, for
every particle in its own map (no weighting, no map update); with
``prior_from_between`` the next full update's motion prior starts from those
matched poses (``_motion_prior``). The published pose is the best particle's.
The particles themselves keep diffusing with the motion model for the next
proposal.

Trajectory tree (GMapping's ``TNode``): each scan adds one node per particle
(that pose) pointing at the particle's previous node; resampling re-points
``node_of``. ``trajectory()`` walks the best particle's nodes back: its own path
through resampling, consistent with its map, which is the SLAM result to judge.

Weights follow GMapping: each particle accumulates the log-likelihood of its
scans; normalised weights are ``exp((l_i - max l) / (ogain * N))``; resampling
resets them. ``n_eff = 1 / sum(w_i**2)`` on the normalised weights.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from agents.grid.geometry import GridGeometry
from agents.robot.config import SlamConfig
from agents.robot.events import (
    LaserScan,
    MapDelta,
    Odometry,
    Output,
    PoseApproval,
    PoseCorrection,
    PoseEstimate,
    as_pose,
)
from agents.robot.motion_model import (
    compose,
    draw_from_motion,
    motion_sigma,
    relative_motion,
    wrap_angle,
)
from agents.robot.particle_maps import ParticleMaps, occupancy_from_logodds
from agents.robot.scan_matcher import (
    Beams,
    KernelField,
    degeneracy,
    fuse_information,
    fuse_motion_prior,
    graze_margins,
    likelihood,
    match,
    optimize,
    refine_lines_spread,
    weak_search,
)

FloatArray = NDArray[np.float64]

# A scan between full updates is scan-matched (not only dead-reckoned) when it is at
# least this fraction of linear_update / angular_update away from the previous scan.
BETWEEN_MATCH_FRACTION = 0.5


#: Chi-square (3 dof, 99%) gate on the squared Mahalanobis distance of a matched pose
#: from the supervisor's: beyond it the first full update after an unasked correction,
#: and a held correction with ``correction_gate``, keep the drawn pose.
GATE_CHI2 = 11.34


def mahalanobis2(poses: FloatArray, mu: FloatArray, sigma: FloatArray) -> FloatArray:
    """Squared Mahalanobis distance of poses (N, 3) from ``mu`` under ``sigma`` (the
    heading difference wrapped; a singular ``sigma`` by its pseudo-inverse)."""
    d = poses - mu[None, :]
    d[:, 2] = wrap_angle(d[:, 2])
    return np.asarray(np.einsum("ni,ij,nj->n", d, np.linalg.pinv(sigma), d), dtype=np.float64)


def n_eff(weights: FloatArray) -> float:
    """Effective sample size ``1 / sum(w_i^2)`` of normalised weights (paper eq. N_eff)."""
    w = np.asarray(weights, dtype=np.float64)
    total = w.sum()
    if not (total > 0 and np.all(w >= 0)):
        raise ValueError("weights must be non-negative with a positive sum")
    w = w / total
    return float(1.0 / np.sum(w * w))



def draw_scan(maps: ParticleMaps, scan: LaserScan, poses: FloatArray, cfg: SlamConfig
              ) -> None:
    """Draw ``scan`` into the map of every particle ``i`` from ``poses[i]`` (the map
    update: the grid grows to cover the beams, each beam clears the cells it passes
    and marks its end unless it is longer than ``max_urange``; beams longer than
    ``max_range`` or invalid are left out). With ``graze_margin`` a beam that meets its
    surface at a grazing angle stops clearing short of it (``graze_margins``)."""
    r = scan.ranges
    use = (r > 0) & (r <= cfg.max_range) & np.isfinite(r)
    r, a = r[use], scan.angles[use]
    hit = r < cfg.max_urange
    r = np.minimum(r, cfg.max_urange)
    p = poses
    ang = p[:, 2:3] + a[None, :]
    ex = p[:, 0:1] + r[None, :] * np.cos(ang)
    ey = p[:, 1:2] + r[None, :] * np.sin(ang)
    xmin = min(float(ex.min(initial=np.inf)), float(p[:, 0].min()))
    ymin = min(float(ey.min(initial=np.inf)), float(p[:, 1].min()))
    xmax = max(float(ex.max(initial=-np.inf)), float(p[:, 0].max()))
    ymax = max(float(ey.max(initial=-np.inf)), float(p[:, 1].max()))
    maps.ensure_contains(xmin, ymin, xmax, ymax)
    g = maps.geometry
    start = g.to_cells(p[:, :2])
    end = g.to_cells(np.stack([ex, ey], axis=-1))
    is_hit = np.broadcast_to(hit[None, :], ex.shape)
    free_end = None
    if cfg.graze_margin > 0:
        # from the beams that hit only, as Beams.from_scan takes them for the free test:
        # the clipped ends of longer beams are no surface to take a normal across
        rf = r.copy()
        rf[hit] -= graze_margins(r[hit], a[hit], cfg)
        if np.any(rf < r):
            free_end = g.to_cells(np.stack([p[:, 0:1] + rf[None, :] * np.cos(ang),
                                            p[:, 1:2] + rf[None, :] * np.sin(ang)], axis=-1))
    maps.integrate(start, end, is_hit, cfg.l_occ, cfg.l_free, cfg.l_min, cfg.l_max,
                   np.stack([ex, ey], axis=-1), free_end)


@dataclass
class _Held:
    """A full update held for the supervisor (see the module docstring)."""

    scan: LaserScan
    beams: Beams
    #: node ids (one per particle, in the particle order at the hold) recorded from
    #: the held scan on, each with the odometry since the held scan
    nodes: list[tuple[NDArray[np.int64], FloatArray]]


@dataclass
class _Memory:
    last_odom: FloatArray | None = None
    moved_linear: float = 0.0
    moved_angular: float = 0.0
    last_beams: Beams | None = None
    last_map: NDArray[np.int8] | None = None
    last_geometry: GridGeometry | None = None
    last_best: int = -1
    deltas: int = 0
    scans: int = 0
    updates: int = 0
    resamples: int = 0
    maps_shared: int = 0  # duplicated particles whose maps now share tiles
    update_odom: FloatArray | None = None  # odometry at the last full update (or correction)
    between_matched: int = 0  # scans between full updates that were scan-matched
    last_scan_odom: FloatArray | None = None
    scan_step: FloatArray = field(default_factory=lambda: np.zeros(3))  # odometry since then
    extra: dict[str, float] = field(default_factory=dict)
    held: _Held | None = None
    holds: int = 0
    #: an unasked correction with nothing held: (mu, Sigma, odometry then), the
    #: prior of the next full update's scan matching
    prior: tuple[FloatArray, FloatArray, FloatArray] | None = None
    #: every particle's pose at the last scan matched between full updates, and the
    #: odometry then (``SlamConfig.prior_from_between``); None since the last full
    #: update, hold or correction
    between: tuple[FloatArray, FloatArray] | None = None
    #: ``scan_matcher.degeneracy`` of the last refined match (None before one)
    match_degeneracy: float | None = None


class RBPF:
    """GMapping-style RBPF; see the module docstring for the event contract."""

    def __init__(self, config: SlamConfig | None = None, seed: int = 0,
                 initial_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        self.config = config or SlamConfig()
        cfg = self.config
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        start = as_pose(initial_pose, "initial_pose")
        n = cfg.particles
        self.poses = np.repeat(start[None, :], n, axis=0)
        self.log_weights = np.zeros(n)  # reset on resampling (GMapping ``weight``)
        self.weight_sums = np.zeros(n)  # kept through resampling (GMapping ``weightSum``)
        self.n_eff = float(n)
        geometry = GridGeometry.covering(start[0] + cfg.xmin, start[1] + cfg.ymin,
                                         start[0] + cfg.xmax, start[1] + cfg.ymax, cfg.delta)
        self.maps = ParticleMaps(n, geometry, cfg.kernel_size, cfg.occ_threshold,
                                 neighbour_mask=cfg.symmetric_free_test
                                 or cfg.refine_symmetric)
        self.memory = _Memory()
        # Trajectory tree (GMapping's TNode): one node per particle per scan, with its
        # parent; resampling only re-points ``node_of``. ``update_poses`` are the
        # particles' poses at the last full update, from which the nodes of scans
        # in between follow by odometry.
        self.update_poses = self.poses.copy()
        self.node_of = np.full(n, -1, dtype=np.int64)
        self._node_pose = np.zeros((0, 3))
        self._node_parent = np.zeros(0, dtype=np.int64)
        self._nodes = 0

    # ----------------------------------------------------------------- queries
    @property
    def best(self) -> int:
        return int(np.argmax(self.weight_sums))

    @property
    def scans(self) -> int:
        return self.memory.scans

    @property
    def updates(self) -> int:
        return self.memory.updates

    def weights(self) -> FloatArray:
        gain = 1.0 / (self.config.ogain * len(self.log_weights))
        w = np.exp(gain * (self.log_weights - self.log_weights.max()))
        return np.asarray(w / w.sum(), dtype=np.float64)

    def trajectory(self, particle: int | None = None) -> FloatArray:
        """(scans, 3) pose of ``particle`` (default: the best) at every scan so far.

        This is the particle's own history through resampling (GMapping's trajectory
        tree): the path that its map was built from, and the SLAM result to judge.
        """
        node = int(self.node_of[self.best if particle is None else particle])
        out = np.empty((self.memory.scans, 3))
        k = self.memory.scans - 1
        while node >= 0:
            out[k] = self._node_pose[node]
            node = int(self._node_parent[node])
            k -= 1
        assert k == -1
        return out

    def _record(self, poses: FloatArray) -> None:
        n = len(poses)
        if self._nodes + n > len(self._node_pose):
            cap = max(2 * len(self._node_pose), self._nodes + n, 1024)
            grown = np.zeros((cap, 3))
            grown[: self._nodes] = self._node_pose[: self._nodes]
            parent = np.full(cap, -1, dtype=np.int64)
            parent[: self._nodes] = self._node_parent[: self._nodes]
            self._node_pose, self._node_parent = grown, parent
        ids = np.arange(self._nodes, self._nodes + n, dtype=np.int64)
        self._node_pose[ids] = poses
        self._node_parent[ids] = self.node_of
        self.node_of = ids
        self._nodes += n

    def best_occupancy(self) -> NDArray[np.int8]:
        return self.maps.occupancy(self.best, self.config.occ_threshold)

    def digest(self) -> str:
        """Cheap stable digest of the state: best pose, weights, best particle's map."""
        h = hashlib.blake2b(digest_size=16)
        h.update(self.poses[self.best].tobytes())
        h.update(self.log_weights.tobytes())
        h.update(self.maps.logodds(self.best).tobytes())
        return h.hexdigest()

    @property
    def held(self) -> bool:
        """A full update is held for the supervisor."""
        return self.memory.held is not None

    def estimate(self, stamp_ns: int, updated: bool, resampled: bool,
                 corrected: bool = False, held: bool = False) -> PoseEstimate:
        w = self.weights()
        p = self.poses
        mean_th = float(np.arctan2((w * np.sin(p[:, 2])).sum(), (w * np.cos(p[:, 2])).sum()))
        mean = np.array([(w * p[:, 0]).sum(), (w * p[:, 1]).sum(), mean_th])
        d = p - mean
        d[:, 2] = wrap_angle(d[:, 2])
        cov = (d * w[:, None]).T @ d
        if updated or corrected or self.node_of[self.best] < 0:
            best = p[self.best].copy()
        else:
            # Between full updates: the best particle's pose at this scan in its
            # trajectory (its pose at the last full update moved by the odometry since,
            # then scan-matched in its map); the particles themselves keep diffusing
            # with the motion model for the next proposal.
            best = self._node_pose[self.node_of[self.best]].copy()
        return PoseEstimate(stamp_ns, best, mean, cov, self.n_eff, updated, resampled,
                            corrected, held)

    # ------------------------------------------------------------------ reducer
    def step(self, event: LaserScan | Odometry | PoseCorrection | PoseApproval
             ) -> list[Output]:
        if isinstance(event, LaserScan):
            return self._scan(event)
        if isinstance(event, Odometry):
            self._propagate(event.pose)
            return []
        if isinstance(event, PoseCorrection):
            if self.memory.held is not None:
                return self._resolve(event.stamp_ns, event)
            return self._correct(event)
        if isinstance(event, PoseApproval):
            return self._resolve(event.stamp_ns, None)
        raise TypeError(f"RBPF cannot consume {type(event).__name__}")

    def _propagate(self, odom: FloatArray) -> None:
        m, cfg = self.memory, self.config
        if m.last_odom is not None:
            d = relative_motion(m.last_odom, odom)
            if np.any(d != 0):
                self.poses = draw_from_motion(self.poses, m.last_odom, odom, cfg.srr, cfg.srt,
                                              cfg.str, cfg.stt, self.rng)
            m.moved_linear += float(np.hypot(d[0], d[1]))
            m.moved_angular += abs(float(d[2]))
        m.last_odom = odom

    def _scan(self, scan: LaserScan) -> list[Output]:
        m, cfg = self.memory, self.config
        first = m.scans == 0
        self._propagate(scan.odom)
        if m.last_scan_odom is not None:
            m.scan_step = relative_motion(m.last_scan_odom, scan.odom)
        m.last_scan_odom = scan.odom
        m.scans += 1
        due = m.moved_linear >= cfg.linear_update or m.moved_angular >= cfg.angular_update
        if not first and not due:
            since = self._since_update()
            between = compose(self.update_poses, since)
            self._record(self._check_odometry(between, since, scan))
            if m.held is not None:
                m.held.nodes.append((self.node_of.copy(), since))
            return [self.estimate(scan.stamp_ns, False, False)]
        # A full update falls due while one is held: that one goes on as it stood.
        released = self._resolve(scan.stamp_ns, None) if m.held is not None else []
        m.moved_linear = m.moved_angular = 0.0
        beams = Beams.from_scan(scan.ranges, scan.angles, cfg)
        resampled = False
        if not first and len(beams.hit_xy) > 0:
            m.updates += 1
            field_ = self._field(self.poses, beams)
            predicted, since = self._motion_prior()
            matched, score, judged = match(
                field_, self.poses, beams, cfg, predicted if cfg.climb_from_odometry else None)
            accept = score > cfg.minimum_score
            if m.prior is None or cfg.refine_after_correction:
                matched = self._finish_match(field_, matched, beams, predicted, since)
            if m.prior is not None:
                # The first scan after an unasked correction: matched within the
                # correction's ellipse (moved by the odometry since; with
                # ``unasked_gate``), and weighted afresh (the old weights judged the
                # overruled poses).
                mu, sigma, odom = m.prior
                m.prior = None
                assert m.last_odom is not None
                if cfg.unasked_gate:
                    mu_now = compose(mu, relative_motion(odom, m.last_odom))
                    accept &= mahalanobis2(matched, mu_now, sigma) <= GATE_CHI2
                self.log_weights = np.zeros(cfg.particles)
                self.weight_sums = np.zeros(cfg.particles)
            self.poses[accept] = matched[accept]
            if judged is not None:
                judged = np.where(accept[:, None], judged, self.poses)
            _, ll = likelihood(field_, self.poses if judged is None else judged, beams)
            self.log_weights += ll
            self.weight_sums += ll
            if scan.ask_below > 0 and n_eff(self.weights()) < scan.ask_below * cfg.particles:
                return released + self._hold(scan, beams)
            resampled = self._weigh_and_resample()
        m.last_beams = beams
        self.update_poses, m.update_odom = self.poses.copy(), m.last_odom
        m.between = None
        self._record(self.poses)
        self._register(scan)
        return [*released, self.estimate(scan.stamp_ns, True, resampled),
                self._map_delta(scan.stamp_ns)]

    def _hold(self, scan: LaserScan, beams: Beams) -> list[Output]:
        """Stop a full update before resampling and the map update (``ask_below``)."""
        m = self.memory
        self.n_eff = n_eff(self.weights())
        m.last_beams = beams
        self.update_poses, m.update_odom = self.poses.copy(), m.last_odom
        m.between = None
        self._record(self.poses)
        m.held = _Held(scan, beams, [(self.node_of.copy(), np.zeros(3))])
        m.holds += 1
        return [self.estimate(scan.stamp_ns, True, False, held=True)]

    def _resolve(self, stamp_ns: int, correction: PoseCorrection | None) -> list[Output]:
        """Finish the held full update: as it stood (``correction`` None: approval) or
        from the supervisor's pose (drawn, scan-matched, weighted on the held scan)."""
        m, cfg = self.memory, self.config
        h = m.held
        if h is None:
            return []
        m.held = None
        assert m.update_odom is not None and m.last_odom is not None
        if correction is not None:
            drawn = self._draw(correction)
            field_ = self._field(drawn, h.beams)
            before = (mahalanobis2(drawn, correction.mu, correction.sigma)
                      if cfg.correction_prior_ratio else None)
            matched, score, judged = match(field_, drawn, h.beams, cfg)
            # The draws start the climbs, which go where each particle's map fits the
            # held scan near the supervisor's pose. With ``correction_gate`` a climb may
            # not leave the correction's ellipse (what the supervisor has just said is
            # wrong); measured, that holds the answer against maps whose frame has
            # drifted from the supervisor's, and costs more than it saves.
            accept = score > cfg.minimum_score
            if cfg.correction_gate:
                accept &= mahalanobis2(matched, correction.mu, correction.sigma) <= GATE_CHI2
            drawn[accept] = matched[accept]
            if judged is not None:
                judged = np.where(accept[:, None], judged, drawn)
            _, ll = likelihood(field_, drawn if judged is None else judged, h.beams)
            # Importance weight of the target p(z | x, m) N(x; mu, Sigma) under the
            # proposal "draw, then match": the scan likelihood times the prior's ratio
            # at the matched and the drawn pose, so a particle whose map agrees with
            # the supervisor's pose (it matched near its draw) is preferred over one
            # that had to climb away from it. The prior is a calibrated density, not
            # a scan likelihood: it enters unsmoothed (the weights divide the log
            # weights by ogain * N, GMapping's guard against over-confident scans).
            if before is not None:
                ll = ll - 0.5 * cfg.ogain * cfg.particles * (
                    mahalanobis2(drawn, correction.mu, correction.sigma) - before)
            # The old weights judged poses the supervisor has just overruled.
            self.log_weights = ll.copy()
            self.weight_sums = ll.copy()
            # The provisional nodes since the held scan take the new poses.
            for ids, since in h.nodes:
                self._node_pose[ids] = compose(drawn, since)
            self.update_poses = drawn
            m.between = None
            self.poses = compose(drawn, relative_motion(m.update_odom, m.last_odom))
            self.n_eff = n_eff(self.weights())
        resampled = self._weigh_and_resample()
        self._register(h.scan, self.update_poses)
        return [self.estimate(stamp_ns, True, resampled, corrected=correction is not None),
                self._map_delta(stamp_ns)]

    def _draw(self, event: PoseCorrection) -> FloatArray:
        """Every particle's pose drawn from N(mu, Sigma)."""
        # Cholesky of a PSD matrix that may be singular: eigen-decomposition instead.
        vals, vecs = np.linalg.eigh(event.sigma)
        root = vecs * np.sqrt(np.clip(vals, 0.0, None))
        poses = event.mu[None, :] + self.rng.standard_normal((self.config.particles, 3)) @ root.T
        poses[:, 2] = wrap_angle(poses[:, 2])
        return np.asarray(poses, dtype=np.float64)

    def _correct(self, event: PoseCorrection) -> list[Output]:
        """A correction with nothing held: every particle drawn from N(mu, Sigma), the
        weights reset (they judged the poses the supervisor has just overruled). The
        last scan is already in every map, at the overruled pose, so it cannot test
        the draws; the next full update, on a fresh scan, matches them within the
        correction's ellipse (``prior``) and weights them."""
        m, cfg = self.memory, self.config
        self.poses = self._draw(event)
        # With every weight equal the best particle is the first: it takes the
        # supervisor's pose itself, so that the pose published until the next full
        # update is the correction, not one random draw from its uncertainty.
        self.poses[0] = event.mu
        m.prior = (event.mu, event.sigma,
                   m.last_odom if m.last_odom is not None else np.zeros(3))
        self.log_weights = np.zeros(cfg.particles)
        self.weight_sums = np.zeros(cfg.particles)
        self.n_eff = float(cfg.particles)
        self.update_poses, m.update_odom = self.poses.copy(), m.last_odom
        m.between = None
        return [self.estimate(event.stamp_ns, False, False, corrected=True)]

    # ----------------------------------------------------------------- helpers
    def _check_odometry(self, between: FloatArray, since: FloatArray, scan: LaserScan
                        ) -> FloatArray:
        """Poses at a scan between full updates: odometry, scan-corrected if far apart.

        ``between`` (N, 3) is every particle's pose at the last full update moved by
        the odometry since (``since``; GMapping's map->odom correction). GMapping skips such
        scans because they nearly repeat the previous one; that holds when scans
        come much closer together than ``linear_update`` / ``angular_update``. When
        this scan is at least ``BETWEEN_MATCH_FRACTION`` of either away from the
        previous scan (logs recorded at about the update distance), it is not
        redundant: every particle is scan-matched in its own map (no weighting, no
        map update), as the trajectory of whichever particle ends up best needs it,
        and (``prior_from_between``) the next full update's motion prior starts from
        the matched poses when every particle's match was accepted.
        """
        m, cfg = self.memory, self.config
        step = m.scan_step
        if not (np.hypot(step[0], step[1]) >= BETWEEN_MATCH_FRACTION * cfg.linear_update
                or abs(step[2]) >= BETWEEN_MATCH_FRACTION * cfg.angular_update):
            return between
        beams = Beams.from_scan(scan.ranges, scan.angles, cfg)
        if len(beams.hit_xy) == 0:
            return between
        field_ = KernelField.of(self.maps, cfg)
        if cfg.unbiased_refine:
            field_ = field_.for_refine(cfg)  # no weight here: only the pose counts
        matched, score = optimize(field_, between, beams, cfg)
        matched = self._finish_match(field_, matched, beams, between, since)
        accept = score > cfg.minimum_score
        between[accept] = matched[accept]
        m.between_matched += 1
        assert m.last_odom is not None
        # A rejected match leaves that pose the odometry's: no scan measured it, so
        # the next prior must not take it with the shorter motion's sigma.
        m.between = (between.copy(), m.last_odom) if accept.all() else None
        return between

    def _motion_prior(self) -> tuple[FloatArray, FloatArray]:
        """(mean, odometry it is moved by) of a full update's motion prior: every
        particle's pose at the last full update moved by the odometry since, or with
        ``prior_from_between`` its pose at the last scan matched since then, moved by
        the odometry since that scan. Not after an unasked correction (``prior``):
        the scans between were matched in maps that still hold the last scan at the
        pose the supervisor overruled, and the correction is the prior then."""
        m = self.memory
        if self.config.prior_from_between and m.between is not None and m.prior is None:
            assert m.last_odom is not None
            poses, odom = m.between
            since = relative_motion(odom, m.last_odom)
            return compose(poses, since), since
        since = self._since_update()
        return compose(self.update_poses, since), since

    def _since_update(self) -> FloatArray:
        """The odometry since the last full update (or correction), in its frame."""
        m = self.memory
        assert m.update_odom is not None and m.last_odom is not None
        return relative_motion(m.update_odom, m.last_odom)

    def _finish_match(self, field_: KernelField, matched: FloatArray, beams: Beams,
                      predicted: FloatArray, since: FloatArray) -> FloatArray:
        """The climbs' ``matched`` poses refined along the scan's normals
        (``line_refine``) and fused with the motion prior N(predicted, the motion
        model's sigma for the odometry ``since``: since the last full update, or since
        the scan between that ``predicted`` starts from) (``fuse_motion_prior``): by
        the refinement's information (``fuse_information``; with ``weak_search`` that
        information along its weakest direction from a search along it,
        ``scan_matcher.weak_search``), or without the refinement by the likelihood's
        parabola."""
        cfg = self.config
        info = None
        if cfg.line_refine:
            matched, info, variance = refine_lines_spread(field_, matched, beams, cfg)
            self.memory.match_degeneracy = degeneracy(info)
        if not cfg.fuse_motion_prior:
            return matched
        sigma = np.broadcast_to(
            motion_sigma(since, cfg.srr, cfg.srt, cfg.str, cfg.stt)[:2], (len(matched), 2))
        if info is not None and cfg.weak_search:
            return weak_search(field_, matched, info, variance, predicted,
                               np.ascontiguousarray(sigma), beams, cfg)
        if info is not None:
            return fuse_information(matched, info, predicted, sigma, cfg.degenerate_ratio)
        return fuse_motion_prior(field_, matched, predicted, sigma, beams, cfg.delta)

    def _field(self, poses: FloatArray, beams: Beams) -> KernelField:
        return KernelField.of(self.maps, self.config)

    def _weigh_and_resample(self) -> bool:
        cfg, m = self.config, self.memory
        w = self.weights()
        n = len(w)
        self.n_eff = n_eff(w)
        if self.n_eff >= cfg.resample_threshold * n:
            return False
        # Low-variance (systematic) resampling.
        positions = (self.rng.uniform(0.0, 1.0 / n) + np.arange(n) / n)
        idx = np.minimum(np.searchsorted(np.cumsum(w), positions), n - 1).astype(np.int64)
        self.poses = self.poses[idx]
        self.update_poses = self.update_poses[idx]
        if m.between is not None:
            m.between = (m.between[0][idx], m.between[1])
        self.node_of = self.node_of[idx]
        self.weight_sums = self.weight_sums[idx]
        self.log_weights = np.zeros(n)
        m.maps_shared += self.maps.resample(idx)
        m.resamples += 1
        return True

    def _register(self, scan: LaserScan, poses: FloatArray | None = None) -> None:
        """Draw ``scan`` into every particle's map from ``poses`` (default: now)."""
        draw_scan(self.maps, scan, self.poses if poses is None else poses, self.config)

    def _map_delta(self, stamp_ns: int) -> MapDelta:
        m, cfg = self.memory, self.config
        best = self.best
        occ = self.maps.occupancy(best, cfg.occ_threshold)
        g = self.maps.geometry
        keyframe = (m.last_map is None or m.last_geometry != g
                    or m.deltas % cfg.keyframe_every == 0)
        if keyframe:
            delta = MapDelta(stamp_ns, m.deltas, True, g, np.zeros(0, dtype=np.int64),
                             occ.reshape(-1).copy())
        else:
            assert m.last_map is not None
            index = np.flatnonzero(occ.reshape(-1) != m.last_map.reshape(-1)).astype(np.int64)
            delta = MapDelta(stamp_ns, m.deltas, False, g, index, occ.reshape(-1)[index].copy())
        m.last_map, m.last_geometry, m.last_best = occ, g, best
        m.deltas += 1
        return delta


__all__ = [
    "RBPF",
    "LaserScan",
    "MapDelta",
    "Odometry",
    "Output",
    "PoseApproval",
    "PoseCorrection",
    "PoseEstimate",
    "draw_scan",
    "n_eff",
    "occupancy_from_logodds",
]
