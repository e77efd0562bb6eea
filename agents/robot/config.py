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
    # Scan matching (GMapping: sigma, kernelSize, lstep, astep, iterations, lsigma, ogain).
    sigma: float = 0.05
    kernel_size: int = 1
    lstep: float = 0.05
    astep: float = 0.05
    iterations: int = 5
    lsigma: float = 0.075
    ogain: float = 3.0
    lskip: int = 0
    minimum_score: float = 0.0
    # The free-cell test (the point sqrt(2) cells before a beam's end must not be
    # occupied) in the hill climb's score too, not only in the weighting; see
    # scan_matcher and docs/slam.md for what each choice measures.
    climb_free_test: bool = True
    # With climb_free_test: weight each particle at the pose of that climb, then climb
    # again without the test and keep that pose (the test's pull backwards
    # removed from the pose, not from the weight); between full updates the scans are
    # matched without the test. See scan_matcher.match. On by default (docs/slam.md,
    # "Two-stage round"): half the error on the shared office log, the same loop grid over
    # six seeds, 20-24% slower; False is the single-stage filter of earlier rounds.
    unbiased_refine: bool = True
    # The second climb starts where the first did (the drawn pose and the odometry's
    # prediction, the better of the two kept), with the first's steps and every beam,
    # instead of from the first climb's end: its score is flat within a cell, so from
    # there it kept the pose the free-cell test had pulled back (about 2.5 cm per update
    # on the loop logs; the line refinement removed only part of it). On by default
    # (docs/slam.md, "Start round"): the loop stand-ins meet the ATE target in 54 of 54
    # runs instead of 51, the match costs one more full climb; False is the wide-normal
    # round's filter. refine_scale and refine_fixed_beams apply only without it.
    refine_from_start: bool = True
    # The second climb's first steps as a fraction of lstep / astep (a power of 1/2; it
    # halves them fewer times, to the same last step): cheaper when the first climb
    # has already found the pose to within a few centimetres.
    refine_scale: float = 0.25
    # The second climb (and the scans between full updates) with the symmetric
    # free-cell test instead of none.
    refine_symmetric: bool = False
    # The second climb scores only the beams that find an occupied cell where the first
    # one ended (correspondences fixed, as ICP fixes them): a beam that finds nothing
    # there cannot pull the pose towards a cell it reaches only by moving. On by default
    # (docs/slam.md, "Fixed-beam round"): the simulated loop logs close their loop in
    # 15 of 18 runs instead of 8; False is the motion-prior round's filter.
    refine_fixed_beams: bool = True
    # The climb also starts from the pose odometry alone predicts (the particle's pose
    # at the last full update moved by the odometry since), and the better of the two
    # matches is kept: the drawn pose can lie outside the one-cell kernel's capture
    # range (about +-0.1 m; GMapping's motion noise draws 0.1 m and 0.2 rad per metre).
    # See scan_matcher.match and docs/slam.md ("Motion-prior round").
    climb_from_odometry: bool = True
    # Each match's translation fused with its motion prior along the pose's own axes
    # (scan_matcher.fuse_motion_prior): along a direction the scan leaves flat the
    # odometry decides, not the drawn noise.
    fuse_motion_prior: bool = True
    # The motion prior of a full update (its mean: the odometry's start of the climb
    # and the fusion's prediction) starts from each particle's pose at the last scan
    # matched between full updates (rbpf.BETWEEN_MATCH_FRACTION), moved by the odometry
    # since that scan, with the motion model's sigma for that shorter motion: that
    # scan's match is information the prior from the last full update throws away. On
    # by default (docs/slam.md, "Between-scan prior round"); False is the fixed-beam
    # round's filter. No effect where no scan between updates is matched (scans
    # closer than half of linear_update and angular_update, as in the simulated
    # sessions), nor without the motion prior (climb_from_odometry and
    # fuse_motion_prior both off: nothing uses the prior's mean).
    prior_from_between: bool = True
    # Each match (full update and scan between) refined by Gauss-Newton, point to line
    # against its map along the scan's own surface normals, and fused with the motion
    # prior by that refinement's information instead of the parabola fitted to the
    # likelihood (scan_matcher.refine_lines, fuse_information; docs/slam.md, "Line
    # refinement round"). ``line_iterations`` steps (ten did better on the corridor
    # logs and far worse on the short-range loop grid: docs/slam.md); a beam's normal is
    # across the line through its neighbours' ends if its end is within
    # ``line_tolerance`` m of it, else through the two on one side; a beam with neither
    # pulls in both axes with ``line_point_weight``. The scan's
    # information is taken per its residuals' own spread, at least ``line_sigma_floor``
    # m (a laser's range noise, about a centimetre). A normal is first taken across
    # the line through the ends ``line_normal_span`` beams either side, if every end
    # between fits it (then shorter spans): 2 halves the tilt range noise gives a
    # two-neighbour normal, and a tilted normal lets the residual along a wall move
    # the pose along it; 1 is the line-refinement round's filter (3 did better on the
    # simulated logs and worse on the probes of the real one: docs/slam.md,
    # "Wide-normal round").
    line_refine: bool = True
    line_iterations: int = 5
    line_tolerance: float = 0.05
    line_point_weight: float = 0.3
    line_sigma_floor: float = 0.01
    line_normal_span: int = 2
    # The first full update after an unasked correction is matched as a held scan is
    # when the supervisor corrects it (rbpf.RBPF._resolve): the climbs within the
    # correction's ellipse, neither refined along the normals nor fused. The maps still
    # hold the last scans at the pose the supervisor overruled, and the refinement, as
    # precise as it is, pulls the corrected pose back onto them (docs/slam-jisa.md,
    # wide-normal round: JISA loop sessions 26/27 against 22/27). True refines and
    # fuses it like any other match (the line-refinement round's filter).
    refine_after_correction: bool = False
    # GMapping's free-cell test as its score loop does it: a kernel cell counts only if
    # the free point's cell moved by the same offset is not occupied (the nearest
    # passing cell is taken), in the climb and the likelihood alike; climb_free_test
    # False keeps it out of the climb. Needs kernel_size <= 1 (ParticleMaps keeps a
    # 3 x 3 occupancy mask per cell for it). See scan_matcher.
    symmetric_free_test: bool = False
    # Motion model (GMapping: srr, srt, str, stt).
    srr: float = 0.1
    srt: float = 0.2
    str: float = 0.1
    stt: float = 0.2
    # When to run the full update, and when to resample.
    linear_update: float = 1.0
    angular_update: float = 0.5
    resample_threshold: float = 0.5
    # Laser: beams longer than max_range are ignored, beams longer than max_urange
    # (usable range) clear free space up to max_urange but mark no hit.
    max_range: float = 80.0
    max_urange: float = 80.0
    # Map: resolution ``delta`` and the initial extent (it grows as needed).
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
                     "line_iterations", "line_point_weight"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be >= 0, got {value!r}")
        if not isinstance(self.line_normal_span, int):
            raise ValueError(f"line_normal_span must be a whole number of beams, got "
                             f"{self.line_normal_span!r}")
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


# The paper's laser range sets (Table "Experimentation sets"): read as GMapping's
# (maxUrange, maxRange) pairs.
LASER_RANGE_SETS: dict[str, tuple[float, float]] = {
    "A": (5.5, 6.1),
    "B": (7.5, 8.1),
    "C": (9.5, 10.1),
}
