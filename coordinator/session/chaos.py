"""Killing a running session's processes on purpose, to show it survives them: the
chaos test of restarts and the restart benchmark.

Kills are placed by the session's progress, not by wall time (a fast session would end
before a timed kill, a slow one would take it at start-up): each victim is killed with
SIGKILL once it has published a drawn fraction of the events it published in an
uninterrupted run of the same seed (the recorder: once the session has that fraction of
all events). One kill per process: the next kill of the same victim waits for its
successor.
"""

from __future__ import annotations

import random
import signal
import threading
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field

from bus_schema import Envelope
from coordinator.session.launcher import Launcher
from recorder.node import RECORDER_ID


@dataclass
class Chaos:
    launcher: Launcher
    plan: list[tuple[str, int]]
    """(victim, the progress at which it is killed), in order of progress."""
    killed: Counter[str] = field(default_factory=Counter)
    kills: list[dict[str, float | str]] = field(default_factory=list)
    """Each kill: the victim and the wall time of the session when it was sent."""

    @classmethod
    def drawn(cls, launcher: Launcher, baseline: Sequence[Envelope],
              victims: dict[str, int], seed: int, span: tuple[float, float] = (0.1, 0.7)
              ) -> Chaos:
        """`victims`: how many kills each; their points drawn uniformly in `span` of the
        uninterrupted run's progress (`baseline`, its recorded events)."""
        rng = random.Random(seed)
        counts = Counter(e.source for e in baseline)
        plan = []
        for name, kills in victims.items():
            n = len(baseline) if name == RECORDER_ID else counts[name]
            plan += [(name, int(n * f)) for f in sorted(rng.uniform(*span)
                                                         for _ in range(kills))]
        return cls(launcher, sorted(plan, key=lambda p: p[1]))

    def start(self) -> Chaos:
        threading.Thread(target=self._run, daemon=True, name="chaos").start()
        return self

    def _progress(self, name: str) -> int:
        w = self.launcher.watch
        return w.events if name == RECORDER_ID else w.seen_from(name)

    def _ended(self) -> bool:
        return bool(self.launcher.watch.by_kind.get("session.end", 0))

    def _run(self) -> None:
        w = self.launcher.watch
        t0 = time.monotonic()
        for name, at in self.plan:
            while self._progress(name) < at or not w.by_kind.get("clock", 0):
                if self._ended():
                    return
                time.sleep(0.001)
            if self._ended():
                return
            child = next(c for c in self.launcher.children if c.name == name)
            if child.proc is None or child.poll() is not None:
                continue
            child.proc.send_signal(signal.SIGKILL)
            self.killed[name] += 1
            self.kills.append({"victim": name, "wall_s": round(time.monotonic() - t0, 3)})
            while child in self.launcher.children and not self._ended():
                time.sleep(0.001)
