"""GMapping parameters, with GMapping's defaults (Grisetti, Stachniss, Burgard 2007).

Names follow GMapping's own (snake_case of ``linearUpdate``, ``resampleThreshold``,
...), so a value read off a GMapping configuration carries over unchanged.
"""

from __future__ import annotations

import builtins
import math
from dataclasses import dataclass, fields, replace
from typing import Any


@dataclass(frozen=True)
class SlamConfig:
    """Every tunable of the Rao-Blackwellized particle filter.

    Units: metres, radians. ``sigma`` and ``lsigma`` are GMapping's: the score of a
    beam is ``exp(-d**2 / sigma)`` and its log-likelihood ``-d**2 / lsigma`` with
    ``d`` the distance (m) from the beam end to the nearest hit in the kernel.
    """

    particles: int = 30
    # Scan matching: GMapping's sigma, kernelSize, lstep, astep, iterations, lsigma,
    # ogain, lskip, minimumScore, with its defaults.
    sigma: float = 0.05
    kernel_size: int = 1
    lstep: float = 0.05
    astep: float = 0.05
    iterations: int = 5
    lsigma: float = 0.075
    ogain: float = 3.0
    lskip: int = 0
    minimum_score: float = 0.0
    # The measurements behind the values below: docs/results/NAME.md, NAME in parentheses.
    # The free-cell test (the point sqrt(2) cells before a beam's end must not be
    # occupied) also in the climb's score: it pulls the climb back, but without it
    # short-range scans drift in bare corridors (slam-office-logs).
    climb_free_test: bool = True
    # Weight each particle at the climb with the free-cell test, keep the pose of a
    # second climb without it: the test's pull stays out of the pose (slam-two-stage).
    unbiased_refine: bool = True
    # The second climb starts where the first did, with its steps and every beam: from
    # the first's end its flat score keeps the pulled-back pose (slam-start-round).
    refine_from_start: bool = True
    # Without refine_from_start: the second climb's first steps as a fraction of
    # lstep / astep (a power of 1/2), as the first has nearly found the pose.
    refine_scale: float = 0.25
    # The second climb (and the scans between updates) with the symmetric free-cell
    # test instead of none: measured, not kept (slam-free-test-variants).
    refine_symmetric: bool = False
    # Without refine_from_start: the second climb scores only the beams found where the
    # first ended, so unmatched beams cannot drag the pose (slam-fixed-beams).
    refine_fixed_beams: bool = True
    # The climb also starts from the odometry's prediction: GMapping's motion noise draws
    # particles past the one-cell kernel's +-0.1 m capture range (slam-motion-prior).
    climb_from_odometry: bool = True
    # Each match's translation fused with the motion prior (GMapping's Gaussian proposal
    # on two axes): where the scan leaves an axis flat, the odometry decides.
    fuse_motion_prior: bool = True
    # A full update's motion prior from the last scan matched between updates, which
    # has already measured part of the odometry's error (slam-between-scan-prior).
    prior_from_between: bool = True
    # Each match refined point to line along the scan's own normals and fused by that
    # refinement's information: the climbs' score ripples along walls (slam-line-refinement).
    line_refine: bool = True
    # Gauss-Newton steps; more cost the short-range loop grid its loop closures.
    line_iterations: int = 5
    # m: every end between must lie this close to the line a normal is taken across.
    line_tolerance: float = 0.05
    # The pull, in both axes, of a beam with no normal (an isolated return).
    line_point_weight: float = 0.3
    # m: the least residual spread the refinement's information assumes (range noise).
    line_sigma_floor: float = 0.01
    # Beams either side of the longest normal line tried first: 2 halves the tilt range
    # noise gives a normal through the two neighbours (slam-wide-normals).
    line_normal_span: int = 2
    # Along a direction where the refinement's information is below this fraction of the
    # strongest direction's (a long corridor: across, not along), the fusion takes the
    # motion prior alone; 0 trusts the information in every direction (slam-corridors).
    degenerate_ratio: float = 0.0
    # Along the refinement's weakest direction, a correlative search over the motion
    # prior's window with the beams that face that direction gives the scan's
    # information there, in place of the refinement's (whose side-wall normals, tilted by
    # range noise, claim millimetres along a corridor); takes precedence over
    # degenerate_ratio. Long corridors 1.07 -> 0.11 m ATE, Freiburg +1.2 mm
    # (slam-corridors-round-two; the default since slam-weak-search-default).
    weak_search: bool = True
    # degrees: the hill climbs (both of them, but not the line refinement, the search or
    # the weight) score one beam per this much of the scan's angle; 0: every beam. 1.0
    # makes Freiburg's full updates x1.44 faster at about +2 mm ATE alone, but its JISA
    # sessions lose their gain over the robot alone: measured, off by default
    # (slam-climb-beams). The climbs' scores then sum fewer beams, which a nonzero
    # minimum_score would have to allow for.
    climb_beam_spacing: float = 0.0
    # cells: a beam that meets its surface at a grazing angle clears free space only up
    # to this many cells times the cotangent of that angle before its end (from the
    # scan's own normals), not through the wall cells it runs along, and the free-cell
    # test looks that much further back; 0: every beam clears up to its end, as GMapping
    # does. It removes the corridors' pull, but not their drift (slam-grazing).
    graze_margin: float = 0.0
    # False: the first full update after an unasked correction is matched by the climbs
    # alone, as the maps still hold the overruled pose (slam-wide-normals).
    refine_after_correction: bool = False
    # A held correction (an answer that changes the pose): True keeps each particle's
    # match inside the correction's 99% ellipse (the rule before; False: the climbs
    # from the draws go where the map fits, measured better on the loop grid's held-out
    # seeds and no worse on the real log), and ``correction_prior_ratio`` weights them
    # by the likelihood times the prior's ratio at the matched and the drawn pose (False:
    # the likelihood alone; both False: harmless answers on the real log, less of the
    # loop grid's gain) (slam-jisa-real-log-held-out).
    correction_gate: bool = False
    correction_prior_ratio: bool = True
    # An unasked correction (robot.correct_pose): True keeps each particle's match at the
    # first full update after it inside the correction's 99% ellipse (moved by the
    # odometry since); False lets the climbs go where the map fits, as a held
    # correction's do by default (slam-jisa-real-log-held-out).
    unasked_gate: bool = True
    # GMapping's free-cell test per kernel offset, in climb and weight: measured, not
    # kept; needs kernel_size <= 1 (slam-free-test-variants).
    symmetric_free_test: bool = False
    # Motion model: GMapping's srr, srt, str, stt, with its defaults.
    srr: float = 0.1
    srt: float = 0.2
    str: float = 0.1
    stt: float = 0.2
    # When to run the full update, and when to resample: GMapping's linearUpdate,
    # angularUpdate, resampleThreshold, with its defaults.
    linear_update: float = 1.0
    angular_update: float = 0.5
    resample_threshold: float = 0.5
    # Laser, GMapping's maxRange / maxUrange: longer beams are ignored / clear free
    # space up to max_urange but mark no hit.
    max_range: float = 80.0
    max_urange: float = 80.0
    # Map: GMapping's resolution ``delta``; the initial extent (it grows as needed).
    delta: float = 0.05
    xmin: float = -10.0
    ymin: float = -10.0
    xmax: float = 10.0
    ymax: float = 10.0
    # Log-odds occupancy update (ours: GMapping counts hits/visits instead).
    l_occ: float = 0.85
    l_free: float = -0.4
    l_min: float = -4.0
    l_max: float = 4.0
    # A cell with log-odds above this counts as occupied for matching and maps.
    occ_threshold: float = 0.0
    # Map deltas: a full keyframe every ``keyframe_every`` deltas.
    keyframe_every: int = 10

    def __post_init__(self) -> None:
        def positive(name: str) -> None:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")

        for name in (
            "particles", "sigma", "lstep", "astep", "lsigma", "ogain", "linear_update",
            "angular_update", "max_range", "max_urange", "delta", "l_occ", "l_max",
            "keyframe_every", "line_tolerance", "line_sigma_floor", "line_normal_span",
        ):
            positive(name)
        for name in ("srr", "srt", "str", "stt", "kernel_size", "lskip", "iterations",
                     "line_iterations", "line_point_weight", "degenerate_ratio",
                     "climb_beam_spacing", "graze_margin"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be >= 0, got {value!r}")
        if not isinstance(self.line_normal_span, int):
            raise ValueError(f"line_normal_span must be a whole number of beams, got "
                             f"{self.line_normal_span!r}")
        if self.degenerate_ratio > 0 and self.weak_search:
            raise ValueError("degenerate_ratio needs weak_search off: the search along the "
                             "weak direction replaces that threshold (weak_search=false, "
                             "--no-weak-search)")
        if not 0.0 <= self.resample_threshold <= 1.0:
            raise ValueError("resample_threshold must be in [0, 1]")
        if self.l_free >= 0 or self.l_min >= 0:
            raise ValueError("l_free and l_min must be negative")
        if not (math.isfinite(self.occ_threshold) and self.occ_threshold >= 0):
            # Below 0 unknown space (log-odds 0) would count as occupied.
            raise ValueError("occ_threshold must be >= 0")
        if not (0.0 < self.refine_scale <= 1.0
                and math.log2(self.refine_scale) == round(math.log2(self.refine_scale))):
            raise ValueError("refine_scale must be a power of 1/2 in (0, 1]")
        if (self.symmetric_free_test or self.refine_symmetric) and self.kernel_size > 1:
            raise ValueError("symmetric_free_test needs kernel_size <= 1")
        if self.xmin >= self.xmax or self.ymin >= self.ymax:
            raise ValueError("map extent must have xmin < xmax and ymin < ymax")

    def replace(self, **changes: Any) -> SlamConfig:
        return replace(self, **changes)

    def refine_steps(self) -> SlamConfig:
        """The second climb's steps (``unbiased_refine``): ``refine_scale`` of lstep and
        astep, halved that many times fewer, so it ends on the same last step."""
        halvings = round(-math.log2(self.refine_scale))
        if not halvings:
            return self
        return self.replace(lstep=self.lstep * self.refine_scale,
                            astep=self.astep * self.refine_scale,
                            iterations=max(self.iterations - halvings, 0))

    def to_dict(self) -> dict[builtins.str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


#: SlamConfig fields the robot agent sets itself (its grid, laser range and particle
#: count), not through its config's ``filter``.
AGENT_OWN_FIELDS = frozenset({"particles", "max_urange", "max_range", "delta", "xmin",
                              "ymin", "xmax", "ymax"})

# The paper's laser range sets (Table "Experimentation sets"): read as GMapping's
# (maxUrange, maxRange) pairs.
LASER_RANGE_SETS: dict[str, tuple[float, float]] = {
    "A": (5.5, 6.1),
    "B": (7.5, 8.1),
    "C": (9.5, 10.1),
}
