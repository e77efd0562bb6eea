"""Restarting the processes of a lockstep session that die (DESIGN.md rule 8): which may
be restarted, waiting for the rest of the session to be idle in the round, the resume
point an agent rebuilds from, and carrying the recording on with a new recorder. The
contract is docs/reliability.md; the launcher (`launcher.py`) mixes this in."""

from __future__ import annotations

import contextlib
import json
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from agents.runtime.ports import OutputPort
from agents.runtime.resume import ResumePoint
from bus_schema.events import AgentRestarted
from coordinator.session.plan import Scenario
from coordinator.session.processes import Child, stop_all
from coordinator.session.watch import BusWatch
from recorder.continuation import write_backfill
from recorder.node import RECORDER_ID

log = logging.getLogger(__name__)

NOT_REBUILT = frozenset({"console"})
"""Agent kinds whose outputs do not follow from their recorded inputs alone."""
SETTLE_S = 0.3
"""A dead agent's last events still on the wire land within this (wall seconds)."""


def _first_argv(child: Child, restart_flag: str) -> list[str]:
    """The command line the launcher first gave `child`: without what restarts added
    (which begins with `restart_flag`)."""
    argv = child.argv
    return argv[:argv.index(restart_flag)] if restart_flag in argv else list(argv)


class Restarts:
    """The launcher's restarts. What it uses of the launcher is declared here."""

    scenario: Scenario
    watch: BusWatch
    children: list[Child]
    agent_children: list[Child]
    restart_budget: int
    restarts: dict[str, list[dict[str, Any]]]
    mcap_path: Path
    out_dir: Path
    recordings_aside: list[Path]
    backfills: list[Path]
    start_timeout_s: float

    def _dead(self) -> list[Child]:
        return [c for c in self.children if c.poll() is not None]

    def _cannot_restart(self, dead: Child) -> str | None:
        if dead.name == RECORDER_ID and self._recorder_error():
            return dead.describe_death()  # it stopped writing (a full disk): no use
        kind = next((a.kind for a in self.scenario.agents if a.agent_id == dead.name), "")
        if kind in NOT_REBUILT:
            # What the person clicked is no recorded input of it: it cannot be rebuilt.
            head, _, tail = dead.describe_death().partition("\n")
            return f"{head.rstrip(':')} (a {kind} supervisor is not restarted: its " \
                "person's actions are not inputs it could be rebuilt from)" + \
                (f":\n{tail}" if tail else "")
        done = len(self.restarts.get(dead.name, []))
        if dead.name in {RECORDER_ID, *(a.agent_id for a in self.scenario.agents)} and \
                self.scenario.lockstep and done < self.restart_budget:
            return None
        if not (self.restart_budget and done >= self.restart_budget):
            return dead.describe_death()
        head, _, tail = dead.describe_death().partition("\n")
        return f"{head.rstrip(':')} (restart budget of {self.restart_budget} spent)" + \
            (f":\n{tail}" if tail else "")

    def _restart(self, dead: list[Child], marker_ns: int, rnd: int, port: OutputPort
                 ) -> str | None:
        """Restart the agents whose processes died in the round marked `marker_ns`, or
        say why the session ends instead. Once the others are idle in this round and the
        dead processes' last events have landed, each new process is told what the
        launcher saw (`ResumePoint`) and rebuilds from the recording (DESIGN.md rule 8);
        the round goes on when they report in."""
        names = [a.agent_id for a in self.scenario.agents]
        down: dict[str, Child] = {}
        said = time.monotonic()
        while True:
            for c in dead:
                if (why := self._cannot_restart(c)) is not None:
                    return why
                down[c.name] = c
            # Not waited for: the dead, and the ones still rebuilding from an earlier
            # restart (one may wait for a recording only a restarted recorder will write).
            with self.watch.lock:
                up = [a for a in names if a not in down and a in self.watch.syncs]
            if self.watch.quiescent(up, marker_ns, rnd):
                break
            if time.monotonic() - said > 10:
                said = time.monotonic()
                log.warning("restarting %s: waiting for %s", ", ".join(down),
                            self.watch.waiting_for(up, marker_ns, rnd))
            time.sleep(0.001)
            dead = [c for c in self._dead() if c.name not in down]
        seen = {n: self.watch.seen_from(n) for n in down}
        since = time.monotonic()
        while time.monotonic() - since < SETTLE_S:  # what was in flight when they died
            time.sleep(0.01)
            now = {n: self.watch.seen_from(n) for n in down}
            if now != seen:
                seen, since = now, time.monotonic()
        # The recorder first: the agents rebuild from what it writes.
        for name, c in sorted(down.items(), key=lambda nc: nc[0] != RECORDER_ID):
            why = self._start_again(c, seen[name], marker_ns, rnd, port)
            if why is not None:
                return why
        return None

    def _start_again(self, dead: Child, seen: int, marker_ns: int, rnd: int,
                     port: OutputPort) -> str | None:
        name = dead.name
        attempt = len(self.restarts.get(name, [])) + 1
        reason = dead.describe_death().splitlines()[0].rstrip(":")
        if name == RECORDER_ID:
            return self._restart_recorder(dead, attempt, reason, marker_ns, port)
        if seen == 0:
            return f"{reason} before its first event: nothing to rebuild from"
        point = ResumePoint(self.mcap_path, seen, self.watch.expectations([name]).get(name, {}),
                            marker_ns, rnd, attempt=attempt)
        where = dead.log_path.with_name(f"{name}.resume-{attempt}.json")
        try:
            where.write_text(json.dumps(point.to_json(), indent=2))
        except OSError as exc:
            return f"{reason}; cannot restart it: cannot write {where}: {exc.strerror or exc}"
        port.emit(AgentRestarted(name, attempt, self.restart_budget, reason, seen), marker_ns)
        self.restarts.setdefault(name, []).append(
            {"attempt": attempt, "at_sim_s": marker_ns / 1e9, "reason": reason,
             "from_seq": seen})
        new = Child(name, [*_first_argv(dead, "--resume"), "--resume", str(where)],
                    dead.log_path.with_name(f"{name}.restart-{attempt}.log"), env=dead.env)
        self.children[self.children.index(dead)] = new
        self.agent_children[self.agent_children.index(dead)] = new
        with self.watch.lock:
            # The dead process's last sync must not pass for the new one's: the round
            # waits until the new process has rebuilt and says where it is.
            self.watch.syncs.pop(name, None)
        log.warning("%s: restarting it (%d of %d); it rebuilds from the recording and goes "
                    "on from output %d", reason, attempt, self.restart_budget, seen)
        new.start()
        return None

    def _recorder_error(self) -> str:
        """Why the recorder stopped writing, as it said in its statistics ("" if not)."""
        try:
            stats = json.loads((self.out_dir / "recorder-stats.json").read_text())
        except (OSError, ValueError):
            return ""
        return str(stats.get("error", "")) if isinstance(stats, dict) else ""

    def _restart_recorder(self, dead: Child, attempt: int, reason: str, marker_ns: int,
                          port: OutputPort) -> str | None:
        """A new recorder writes `session.mcap` again: the dead one's file (moved aside,
        with those of earlier restarts) first, then the events the launcher kept that it
        had not flushed (`recorder.continuation`). The session is idle meanwhile. One
        that dies before it has carried the recording on is tried again (each try counts
        against the budget); the file moved aside stays the recording until one has."""
        while True:
            why, died = self._try_recorder(dead, attempt, reason, marker_ns, port)
            if why is None:
                return None
            self.restarts.setdefault(RECORDER_ID, []).append(
                {"attempt": attempt, "at_sim_s": marker_ns / 1e9, "reason": reason,
                 "failed": why.splitlines()[0]})
            if not died or attempt >= self.restart_budget:
                return f"{reason}; the restarted recorder failed: {why}"
            dead = next(c for c in self.children if c.name == RECORDER_ID)
            attempt, reason = attempt + 1, why.splitlines()[0].rstrip(":")

    def _try_recorder(self, dead: Child, attempt: int, reason: str, marker_ns: int,
                      port: OutputPort) -> tuple[str | None, bool]:
        """None, or why the new recorder did not carry the recording on and whether it
        died (rather than said nothing in time)."""
        logs = dead.log_path.parent
        aside = logs / f"session.recorder-{attempt}.mcap"
        backfill = logs / f"recorder.backfill-{attempt}.msgpack"
        try:
            if self.mcap_path.exists():
                self.mcap_path.replace(aside)
        except OSError as exc:
            return f"cannot move {self.mcap_path} aside: {exc.strerror or exc}", False
        self.recordings_aside.append(aside)
        self.backfills.append(backfill)
        carried = [a for p in self.recordings_aside if p.exists()
                   for a in ("--previous", str(p))]
        new = Child(RECORDER_ID, [*_first_argv(dead, "--previous"), *carried, "--backfill",
                                  str(backfill)],
                    dead.log_path.with_name(f"{RECORDER_ID}.restart-{attempt}.log"),
                    env=dead.env)
        self.children[self.children.index(dead)] = new
        with self.watch.lock:
            starts = self.watch.recorder_starts
            self.watch.prune = False
        new.start()
        # Once it listens, what it lacks is what was kept until then; once it has
        # carried the old file and that on (its next word), the session goes on.
        kept = 0
        why = self._wait_recorder(new, lambda w: w.recorder_starts > starts)
        if why is None:
            try:
                kept = write_backfill(backfill, self.watch.take_unflushed())
            except OSError as exc:
                why = f"cannot write {backfill}: {exc.strerror or exc}"
        if why is None:
            why = self._wait_recorder(new, lambda w: w.recorder_acks > 0)
        if why is None:
            with self.watch.lock:
                self.watch.prune = True  # taken on: its next word lets go of what it holds
        if why is not None:
            # It never carried the recording on: the file moved aside is the recording.
            died = new.poll() is not None
            stop_all([new], timeout_s=5.0)
            with contextlib.suppress(OSError):
                aside.replace(self.mcap_path)
            self.recordings_aside.remove(aside)
            return why, died
        self.restarts.setdefault(RECORDER_ID, []).append(
            {"attempt": attempt, "at_sim_s": marker_ns / 1e9, "reason": reason,
             "backfilled": kept})
        log.warning("%s: restarted it (%d of %d); it carried the recording on, with %d "
                    "events it had not flushed", reason, attempt, self.restart_budget, kept)
        port.emit(AgentRestarted(RECORDER_ID, attempt, self.restart_budget, reason, 0),
                  marker_ns)
        return None, False

    def _wait_recorder(self, new: Child, ready: Callable[[BusWatch], bool]) -> str | None:
        deadline = time.monotonic() + self.start_timeout_s
        while time.monotonic() < deadline:
            with self.watch.lock:
                if ready(self.watch):
                    return None
            if new.poll() is not None:
                return new.describe_death()
            time.sleep(0.005)
        return f"no word from it after {self.start_timeout_s:.0f} s"
