"""The clock source's rules for lockstep sessions, shared by the multi-process launcher
and the in-process runner so that both produce the same ticks."""

from __future__ import annotations


def next_tick(sim_ns: int, last_marker: int, tick_ns: int, end_ns: int, rate: float,
              every_tick: bool, next_due: int | None) -> int:
    """The next tick: one `tick_ns` on, or, when nobody needs every tick and the session
    runs as fast as it can (rate 0), straight to the earliest pending timer. Never at or
    before the last round marker, never past the end."""
    nxt = sim_ns + tick_ns
    if rate == 0 and not every_tick and next_due is not None and next_due > sim_ns:
        nxt = max(sim_ns + max(tick_ns // 1000, 1), next_due)
    return max(min(nxt, end_ns), last_marker + 1)
