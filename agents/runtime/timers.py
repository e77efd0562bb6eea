"""Timers in simulation time (DESIGN.md rule 4): the reducer asks with `timer.set`, the
shell fires `timer.fired` once a `clock` event reaches the due time. Pure bookkeeping,
no clock reads, so it is tested with plain numbers."""

from __future__ import annotations

import heapq
from dataclasses import dataclass, field


@dataclass(order=True)
class _Entry:
    due_ns: int
    order: int
    timer_id: str = field(compare=False)
    purpose: str = field(compare=False)


class TimerTable:
    def __init__(self) -> None:
        self._heap: list[_Entry] = []
        self._live: dict[str, _Entry] = {}
        self._order = 0

    def set(self, timer_id: str, due_ns: int, purpose: str = "") -> None:
        """Setting an existing id re-arms it (the old due time is forgotten)."""
        self.cancel(timer_id)
        entry = _Entry(due_ns, self._order, timer_id, purpose)
        self._order += 1
        self._live[timer_id] = entry
        heapq.heappush(self._heap, entry)

    def cancel(self, timer_id: str) -> None:
        self._live.pop(timer_id, None)

    def due(self, now_ns: int) -> list[tuple[str, int, str]]:
        """Pop every live timer with due time <= now, in (due, set order) order."""
        fired = []
        while self._heap and self._heap[0].due_ns <= now_ns:
            entry = heapq.heappop(self._heap)
            if self._live.get(entry.timer_id) is entry:
                del self._live[entry.timer_id]
                fired.append((entry.timer_id, entry.due_ns, entry.purpose))
        return fired

    def next_due(self) -> int | None:
        while self._heap and self._live.get(self._heap[0].timer_id) is not self._heap[0]:
            heapq.heappop(self._heap)
        return self._heap[0].due_ns if self._heap else None

    def __len__(self) -> int:
        return len(self._live)
