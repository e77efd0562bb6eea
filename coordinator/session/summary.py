"""The one shape of a session's `summary.json`, whatever the scenario: the session's own
keys at the top level (`SESSION_KEYS`), and each application's figures in a block of
its own under the application's name (`puzzle`, `slam`, `load`), listed in
`applications`. The blocks are folds of the recording (the scenario's `summarize`); the
summary is written beside the recording, never into it. docs/summary.md describes every
key.

`reason` says the same thing in every scenario:

- `done`: the scenario's work is finished (every event of its `done_when` was seen; a
  scenario without one, such as `load`, whose work is to run its simulated duration,
  when that duration has run);
- `time_limit`: the simulated duration (the scenario's or `--sim-seconds`) ran out
  before the work was done; the session itself ended cleanly;
- anything else: why the session failed or stopped (`ok` is then false), e.g.
  `interrupted (SIGINT/SIGTERM)`, `start failed: ...`, `robot exited with code 1: ...`,
  `1 invalid event(s) quarantined`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from bus_schema import Envelope
from coordinator.session.plan import Scenario

DONE = "done"
TIME_LIMIT = "time_limit"
CLOCK_RAN_OUT = "completed"
"""What the clock's drive (and the recorded `session.end`) says when the simulated
duration ran to its end; the summary turns it into `done` or `time_limit`."""

SESSION_KEYS = (
    "session", "scenario", "seed", "ok", "reason", "applications", "sim_seconds",
    "wall_seconds", "mcap", "mcap_complete", "recording_problems", "events_recorded",
    "events_by_kind", "requests_open_at_end", "restarts", "agents", "recorder",
)
"""The top-level keys of every summary.json, in the order they are written."""


def end_reason(reason: str, scenario: Scenario) -> str:
    """The reason of a session's end in the summary's words (see the module's doc)."""
    if reason == CLOCK_RAN_OUT:
        return TIME_LIMIT if scenario.done_when else DONE
    return reason


def application_summaries(scenario: Scenario, events: Sequence[Envelope]
                          ) -> dict[str, dict[str, Any]]:
    """Each application's block: its fold of the recorded events. A fold that fails
    gives `{"summary_error": ...}` in its block, so that one application's bug loses
    neither the session's figures nor the other applications'."""
    blocks: dict[str, dict[str, Any]] = {}
    listed = list(events)
    for name, fold in scenario.summarize.items():
        try:
            blocks[name] = fold(listed)
        except Exception as exc:  # reported in the summary, see above
            blocks[name] = {"summary_error": f"{type(exc).__name__}: {exc}"}
    return blocks


def session_summary(session: dict[str, Any], blocks: dict[str, dict[str, Any]]
                    ) -> dict[str, Any]:
    """The summary: `session` must hold exactly `SESSION_KEYS` but `applications`;
    then one block per application, in the scenario's order."""
    missing = set(SESSION_KEYS) - {"applications"} - set(session)
    extra = set(session) - set(SESSION_KEYS)
    if missing or extra:
        raise ValueError(f"session keys: missing {sorted(missing)}, unexpected {sorted(extra)}")
    clash = set(blocks) & set(SESSION_KEYS)
    if clash:
        raise ValueError(f"application name(s) {sorted(clash)} clash with session keys")
    top = {**session, "applications": list(blocks)}
    return {**{k: top[k] for k in SESSION_KEYS}, **blocks}
