"""JISA puzzle sessions with real processes: two puzzle agents served by one simulated
supervisor through the coordinator, recorded, replayed, and equal to the in-process
run of the same seed."""

from __future__ import annotations

import dataclasses
from collections import Counter
from pathlib import Path

import pytest
from rich.console import Console

from bus_schema import Envelope, canonical_bytes
from coordinator.session.inprocess import run_in_process
from coordinator.session.launcher import Launcher
from coordinator.session.plan import AgentPlan, Scenario
from coordinator.session.puzzle_scenarios import puzzle_scenario
from recorder.puzzle_summary import COUNT_KEYS
from recorder.reader import read_envelopes
from recorder.replay import is_shell_output, output_digests, verify
from tests.jisa_puzzle.helpers import SMALL

pytestmark = pytest.mark.integration


def _launch(tmp_path: Path, name: str, **kw: object) -> tuple[dict, list]:  # type: ignore[type-arg]
    sc = puzzle_scenario("jisa", SMALL, **kw)  # type: ignore[arg-type]
    result = Launcher(sc, 3, tmp_path / name, name, console=Console(quiet=True)).run()
    assert result.ok, result.reason
    assert result.summary["applications"] == ["puzzle"]
    return ({**result.summary["puzzle"], "reason": result.summary["reason"],
             "requests_open_at_end": result.summary["requests_open_at_end"]},
            read_envelopes(tmp_path / name / "session.mcap"))


def test_two_puzzle_agents_one_supervisor(tmp_path: Path) -> None:
    summary, events = _launch(tmp_path, "pz", agent={"sc_policy": "entropy", "sc_threshold": 3.0},
                              supervisor={"sa_interval_s": 1.0})
    assert summary["solved"] == 2 and summary["reason"] == "done"
    assert summary["requests_open_at_end"] == []
    kinds = Counter((e.source, e.kind) for e in events)
    for p in ("puzzle1", "puzzle2"):
        asked = kinds[(p, "help.request")]
        assert asked >= 2 and summary["puzzles"][p]["merge_requests"] >= 1
    # every request offered, and every one closed by a response or a time-out
    asked = {e.body.request_id for e in events if e.kind == "help.request"  # type: ignore[attr-defined]
             and e.source.startswith("puzzle")}
    offered = {e.body.request_id for e in events if e.kind == "help.request"  # type: ignore[attr-defined]
               and e.source == "coordinator"}
    closed = {e.body.request_id for e in events if e.source == "coordinator"  # type: ignore[attr-defined]
              and e.kind in ("help.response", "help.timeout")}
    assert asked == offered == closed
    responders = {e.body.responder for e in events if e.kind == "help.response"}  # type: ignore[attr-defined]
    assert responders == {"supervisor"}
    # the supervisor served both agents, one request at a time, interleaved
    order = [e.body.requester for e in events if e.kind == "help.request"  # type: ignore[attr-defined]
             and e.source == "coordinator"]
    assert {"puzzle1", "puzzle2"} <= set(order)
    assert verify(tmp_path / "pz" / "session.mcap").ok
    sc = puzzle_scenario("jisa", SMALL, agent={"sc_policy": "entropy", "sc_threshold": 3.0},
                         supervisor={"sa_interval_s": 1.0})
    inproc = run_in_process(sc, 3)
    assert output_digests(inproc.events) == output_digests(events)
    mine = sc.summarize["puzzle"](inproc.events)
    assert {p: (v["direct"], v["neighbor"]) for p, v in mine["puzzles"].items()} == \
        {p: (v["direct"], v["neighbor"]) for p, v in summary["puzzles"].items()}


def test_unanswered_requests_time_out_and_the_puzzle_completes(tmp_path: Path) -> None:
    summary, events = _launch(tmp_path, "silent",
                              agent={"sc_policy": "entropy", "sc_threshold": 3.0},
                              supervisor={"no_response_p": 1.0, "sa": False})
    assert summary["solved"] == 2
    for p in ("puzzle1", "puzzle2"):
        row = summary["puzzles"][p]
        asked = row["requests"]
        assert asked >= 1 and row["timed_out"] == asked
        assert row["approved"] == row["declined"] == row["open"] == 0
    # The first offers waited out their time-outs; then the coordinator took the
    # supervisor to be away (unanswered offers in a row, or one unanswered past its
    # patience), said so, and closed the rest with their default at once, unoffered.
    assert summary["supervisor_busy_s"] > 0
    away = [e.body for e in events if e.kind == "supervisor.availability"]
    assert [(b.supervisor, b.state) for b in away] == [("supervisor", "away")]  # type: ignore[attr-defined]
    assert "unanswered" in away[0].reason or "no answer" in away[0].reason  # type: ignore[attr-defined]
    offered = sum(1 for e in events if e.kind == "help.request" and e.source == "coordinator")
    assert 2 <= offered < sum(summary["puzzles"][p]["requests"] for p in ("puzzle1", "puzzle2"))
    assert any(e.kind == "help.timeout" for e in events)


def test_declines_and_deletions_on_the_bus_and_the_puzzles_still_complete(
        tmp_path: Path) -> None:
    """A supervisor that misjudges 30 % of the merges: it declines right ones (the agent
    undoes them) and approves wrong ones, then deletes the misplaced pieces it sees (they
    become singletons and reconnect). Both puzzles still come out whole, the recording
    holds every request, answer, time-out and deletion, and the summary counts them."""
    agent = {"sc_policy": "entropy", "sc_threshold": 9.0, "sure_score": 0.0}  # every merge asks
    supervisor = {"sa_interval_s": 1.0, "error_p": 0.3}
    summary, events = _launch(tmp_path, "err", agent=agent, supervisor=supervisor)
    assert summary["solved"] == 2 and summary["requests_open_at_end"] == []
    by_agent = Counter(e.source for e in events if e.kind == "help.request")
    closed = Counter(e.kind for e in events if e.source == "coordinator"
                     and e.kind in ("help.response", "help.timeout"))
    routed = [e for e in events if e.kind == "intervention" and e.source == "coordinator"]
    for p in ("puzzle1", "puzzle2"):
        row = summary["puzzles"][p]
        assert row["perfect"], p
        assert row["requests"] == by_agent[p]
        assert row["requests"] == row["approved"] + row["declined"] + row["placed"] + \
            row["timed_out"] + row["trim_edits"] + row["open"]
    rows = summary["puzzles"].values()
    assert sum(r["declined"] for r in rows) > 0 and sum(r["deletions"] for r in rows) > 0
    assert sum(r["approved"] + r["declined"] + r["placed"] + r["trim_edits"] for r in rows) == \
        closed["help.response"]
    assert sum(r["timed_out"] for r in rows) == closed["help.timeout"]
    # a deletion the agent could not apply any more (its cluster merged on meanwhile)
    # is rejected with an error event, and not counted
    refused = {tuple(e.body.rejected_id) for e in events if e.kind == "error"  # type: ignore[attr-defined]
               and e.source.startswith("puzzle")}
    assert sum(r["deletions"] for r in rows) == sum(e.id not in refused for e in routed)
    assert summary["supervisor_busy_s"] > 0
    sc = puzzle_scenario("jisa", SMALL, agent=agent, supervisor=supervisor)
    assert output_digests(run_in_process(sc, 3).events) == output_digests(events)


def test_an_absent_supervisor_is_noticed_and_the_puzzles_go_on(tmp_path: Path) -> None:
    """The simulated person leaves the desk at 2 s of simulated time for good. The
    coordinator notices (silences in a row, or an offer unanswered past its patience),
    says so, and lets the puzzles go on with their defaults at once: they finish.
    Recorded, verifiable, and the same as in-process. (That asking resumes when the
    person is back is tested on the reducer, and in the browser.)"""
    agent = {"sc_policy": "entropy", "sc_threshold": 9.0, "sure_score": 0.0}  # every merge asks
    supervisor = {"away": {"spans": [[2.0, 3600.0]]}, "no_response_p": 0.0, "sa": False}
    summary, events = _launch(tmp_path, "away", agent=agent, supervisor=supervisor)
    assert summary["solved"] == 2 and summary["requests_open_at_end"] == []
    said = [e for e in events if e.kind == "supervisor.availability"
            and e.source == "coordinator"]
    assert [e.body.state for e in said] == ["away"]  # type: ignore[attr-defined]
    away_ns = said[0].stamp_ns
    assert 2e9 < away_ns < 60e9
    availability = summary["supervisor_availability"]
    assert availability["closed_while_away"] > 10
    assert availability["away"]["supervisor"][0]["end_s"] is None
    answered = [e.stamp_ns for e in events if e.kind == "help.response"
                and e.source == "coordinator"]
    assert answered and all(t < away_ns for t in answered)
    rows = summary["puzzles"].values()
    assert sum(r["timed_out"] for r in rows) >= availability["closed_while_away"]
    assert verify(tmp_path / "away" / "session.mcap").ok
    sc = puzzle_scenario("jisa", SMALL, agent=agent, supervisor=supervisor)
    assert output_digests(run_in_process(sc, 3).events) == output_digests(events)


def _with_script(script: list[dict[str, object]]) -> Scenario:
    """The small session plus a scripted supervisor `script` whose events the
    coordinator routes like the simulated supervisor's."""
    sc = puzzle_scenario("jisa", SMALL, agent={"sc_policy": "entropy", "sc_threshold": 3.0},
                         supervisor={"sa_interval_s": 1.0})
    agents = [dataclasses.replace(a, config={**a.config, "supervisors": ["supervisor",
                                                                          "script"]})
              if a.kind == "coordinator" else a for a in sc.agents]
    return dataclasses.replace(sc, agents=(*agents, AgentPlan("script", "scripted",
                                                               {"script": script})))


def _outputs(events: list[Envelope], drop: tuple[str, ...]) -> dict[str, list[bytes]]:
    out: dict[str, list[bytes]] = {}
    for e in events:
        if e.kind not in drop and not is_shell_output(e) and e.source not in (
                "script", "launcher"):
            out.setdefault(e.source, []).append(canonical_bytes(e.body))
    return out


def test_bad_responses_and_deletions_on_the_bus_are_rejected_and_change_nothing(
        tmp_path: Path) -> None:
    """A scripted supervisor sends, through the coordinator, a decision of the wrong type
    (an edit of a merge that names no cell), a response to an answered request, one to
    an unknown request, and a deletion of a piece that is not in the named cluster. Each
    becomes an `error` event saying why, and every agent goes on exactly as in the same
    session without them (same outputs, same counts)."""
    script = [
        {"at_s": 0.5, "kind": "help.response",  # puzzle1-1 is offered at 0.1 s, answered at 1.7 s
         "body": {"request_id": "puzzle1-1", "decision": "edit"}},
        {"at_s": 5.0, "kind": "help.response",
         "body": {"request_id": "puzzle1-1", "decision": "decline"}},
        {"at_s": 5.0, "kind": "help.response",
         "body": {"request_id": "puzzle1-999", "decision": "approve"}},
        {"at_s": 5.0, "kind": "intervention",
         "body": {"intervention_id": "script-1", "target": "puzzle1",
                  "body": {"type": "puzzle.delete_pieces", "cluster": 0,
                           "pieces": [100000]}}},
    ]
    sc = _with_script(script)
    result = Launcher(sc, 3, tmp_path / "bad", "bad", console=Console(quiet=True)).run()
    assert result.ok, result.reason
    events = read_envelopes(tmp_path / "bad" / "session.mcap")
    errors = sorted((e.source, e.body.reason) for e in events  # type: ignore[attr-defined]
                    if e.kind == "error")
    assert len(errors) == 4, errors
    (c1, r1), (c2, r2), (c3, r3), (a4, r4) = errors
    assert (c1, c2, c3, a4) == ("coordinator", "coordinator", "coordinator", "puzzle1")
    assert "a merge_approval edit is the single piece's cell {y, x, turns}" in r1
    assert "no request 'puzzle1-999'" in r2
    assert "'puzzle1-1' was already answered" in r3
    assert "pieces [100000] are not in cluster 0" in r4
    clean = run_in_process(_with_script([]), 3).events
    assert _outputs(events, ("error", "agent.bye", "intervention")) == \
        _outputs(clean, ("error", "agent.bye", "intervention"))
    mine, theirs = result.summary["puzzle"]["puzzles"], sc.summarize["puzzle"](clean)["puzzles"]
    keys = (*COUNT_KEYS, "supervisor_busy_s")
    assert {p: {k: mine[p][k] for k in keys} for p in mine} == \
        {p: {k: theirs[p][k] for k in keys} for p in theirs}
    assert output_digests(run_in_process(sc, 3).events) == output_digests(events)
