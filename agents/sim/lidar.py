"""Simulated 2D LiDAR: the paper's laser range sets, range noise, max-range returns."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from agents.robot.config import LASER_RANGE_SETS
from agents.sim.world import World

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Lidar:
    """A planar scanner at ``mount_height``: beams over ``fov`` centred on the heading.

    A beam that hits nothing within ``max_range`` returns ``no_return`` (default
    exactly ``max_range``, a max-range reading; a SICK scanner at 80 m reports 81.91);
    others get Gaussian range noise of ``range_noise_std``. Beam angles follow the
    CARMEN/GMapping convention of ``carmen.beam_angles``: an even count steps
    ``fov / beams`` from ``-fov/2``, an odd count ``fov / (beams - 1)`` so that both
    ends are covered (361 beams: 0.5 degrees from -90 to +90).
    """

    beams: int = 180
    fov: float = math.pi
    max_range: float = 10.1
    range_noise_std: float = 0.01
    mount_height: float = 0.3
    no_return: float | None = None

    @staticmethod
    def for_range_set(name: str, **kw: float) -> Lidar:
        if name not in LASER_RANGE_SETS:
            raise ValueError(f"unknown laser range set {name!r}; choose one of "
                             f"{', '.join(LASER_RANGE_SETS)}")
        return Lidar(max_range=LASER_RANGE_SETS[name][1], **kw)  # type: ignore[arg-type]

    @property
    def angles(self) -> FloatArray:
        # GMapping/CARMEN convention: first beam at -fov/2, step fov/beams (even count),
        # fov/(beams - 1) for an odd count (first and last beam at the ends).
        step = self.fov / (self.beams if self.beams % 2 == 0 else self.beams - 1)
        return np.asarray(-self.fov / 2 + np.arange(self.beams) * step, dtype=np.float64)

    def scan(self, world: World, pose: FloatArray, rng: np.random.Generator) -> FloatArray:
        true = world.raycast(pose[:2], pose[2] + self.angles, self.max_range,
                             z=self.mount_height, see_glass=False)
        noisy = true + rng.standard_normal(self.beams) * self.range_noise_std
        hit = np.isfinite(true)
        miss = self.max_range if self.no_return is None else self.no_return
        return np.where(hit, np.clip(noisy, 0.01, self.max_range), miss)
