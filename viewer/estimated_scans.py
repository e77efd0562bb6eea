"""Scans waiting for the robot's estimate of where they were taken, for the exports that
show a scan, or the odometry it carries, at that estimate (`viewer.foxglove`,
`viewer.ros2`). The robot estimates its scans in order: a scan older than the one just
estimated never will be (a held update, a scan it dropped) and is forgotten. A
supervisor's correction or approval estimates the last scan again, so the scan just
estimated stays until a later one is."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Generic, TypeVar

T = TypeVar("T")


@dataclass
class ScansAwaitingEstimate(Generic[T]):
    waiting: dict[int, T] = field(default_factory=dict)

    def add(self, scan: int, value: T) -> None:
        self.waiting[scan] = value

    def estimated(self, scan: int) -> T | None:
        """What was added for `scan`, now estimated (None: not seen); the older scans
        are forgotten."""
        for k in [k for k in self.waiting if k < scan]:
            del self.waiting[k]
        return self.waiting.get(scan)
