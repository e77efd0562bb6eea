"""End to end: the person at the console is away, and comes back. Puzzle sessions with
the console as supervisor at rate 1 in a real headless Chromium, the coordinator's
availability estimate on and quick (`absent_after_s` 3 s).

- Nobody clicks: the coordinator takes the supervisor to be away after the first
  unanswered offer, closes every request with its default, the puzzles complete and the
  session ends by itself, soon. The page only watches: its status line says the agents
  think you are away, and the agents table what went on without you.
- Away, then back: nobody clicks until the coordinator says away; the page shows it;
  the person clicks "I'm back", asking resumes, the next request is offered and the
  person answers it by a click; then "Step away" and the rest goes on alone.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import pytest

from coordinator.session.plan import Scenario
from coordinator.session.puzzle_scenarios import PuzzleSpec, puzzle_scenario
from recorder.reader import iter_recorded
from recorder.replay import verify
from tests.console.browser import (
    ARGS,
    CHROMIUM,
    ConsoleSession,
    artifacts,
    needs_chromium,
    with_console,
)
from tests.jisa_puzzle.helpers import SMALL

pytestmark = [pytest.mark.integration, needs_chromium]

ABSENT_AFTER_S = 3.0
AWAY_TEXT = "The agents think you are away"


def _scenario(specs: tuple[PuzzleSpec, ...]) -> Scenario:
    # Every merge asks; short time-outs; the coordinator takes an offer unanswered for
    # 3 s (simulated, at rate 1) as the supervisor being away.
    sc = puzzle_scenario("jisa", specs, agent={
        "sc_policy": "entropy", "sc_threshold": 9.0, "sure_score": 0.0,
        "merge_timeout_s": 8, "trim_timeout_s": 8})
    agents = tuple(dataclasses.replace(a, config={**a.config, "absent_after_s": ABSENT_AFTER_S,
                                                  "absent_factor": 0.1})
                   if a.agent_id == "coordinator" else a for a in sc.agents)
    assert any(a.config.get("availability") for a in agents if a.agent_id == "coordinator")
    return with_console(dataclasses.replace(sc, agents=agents), rate=1.0, sim_seconds=100.0)


def _events(out: Path) -> list[Any]:
    return [r.envelope for r in iter_recorded(out / "session.mcap")]


def _availability(events: list[Any]) -> list[tuple[str, str, str]]:
    return [(e.source, e.body.state, e.body.reason) for e in events
            if e.kind == "supervisor.availability"]


def test_nobody_at_the_console_and_the_session_ends_by_itself(tmp_path: Path) -> None:
    sync_api = pytest.importorskip("playwright.sync_api")
    shots = artifacts(tmp_path)
    out = tmp_path / "session"
    t0 = time.monotonic()
    session = ConsoleSession(_scenario(SMALL), 5, out, "console-away")
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        page = browser.new_page(viewport={"width": 1280, "height": 900})
        page.goto(session.url)  # it only watches: nothing is clicked
        page.wait_for_selector("#presence.away", timeout=60_000)
        text = page.text_content("#presence-text") or ""
        assert text.startswith(AWAY_TEXT) and "they go on alone" in text, text
        assert "no answer to" in text, text
        assert page.text_content("#presence-toggle") == "I'm back"
        page.screenshot(path=str(shots / "console-away.png"))
        sent = page.evaluate("window.jisaClicks.length")
        browser.close()
    result = session.result(timeout=120)
    wall_s = time.monotonic() - t0
    assert wall_s < 120, f"the session took {wall_s:.0f} s"
    assert sent == 0
    assert result.ok and result.summary["ok"] and result.summary["puzzle"]["solved"] == 2
    assert result.summary["requests_open_at_end"] == []
    assert verify(out / "session.mcap").ok

    events = _events(out)
    away = _availability(events)
    assert away and away[0][:2] == ("coordinator", "away"), away
    assert all(src == "coordinator" for src, _, _ in away)  # the console said nothing
    assert not [e for e in events if e.source == "supervisor"
                and e.kind in ("help.response", "intervention")]
    asked = {e.body.request_id for e in events if e.kind == "help.request"
             and e.source.startswith("puzzle")}
    timed_out = {e.body.request_id for e in events if e.kind == "help.timeout"}
    assert asked and asked == timed_out
    # the later ones were not waited for: closed at once, in the simulated second the
    # coordinator said away
    t_away = next(e.stamp_ns for e in events if e.kind == "supervisor.availability")
    assert max(e.stamp_ns for e in events if e.kind == "help.timeout") - t_away < 1e9


def test_away_then_back_and_asking_resumes(tmp_path: Path) -> None:
    sync_api = pytest.importorskip("playwright.sync_api")
    shots = artifacts(tmp_path)
    out = tmp_path / "session"
    # The second puzzle is large (432 pieces): once the coordinator says away, the
    # agents go on alone for a while (each of its merges a request closed at once),
    # which leaves the person time to come back while there is still something to ask.
    specs = (SMALL[0], PuzzleSpec("puzzle2", "skimage:coffee"))
    session = ConsoleSession(_scenario(specs), 5, out, "console-back")
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        page = browser.new_page(viewport={"width": 1280, "height": 900})
        page.goto(session.url)
        # On a loaded machine the page may load after the coordinator has already
        # said away; "Step away" is checked when it still shows the person present.
        page.wait_for_selector("#presence.present, #presence.away")
        if page.locator("#presence.present").count():
            assert page.text_content("#presence-toggle") == "Step away"
        # away: no clicks until the coordinator says so, and the page shows it
        page.wait_for_selector("#presence.away", timeout=60_000)
        assert (page.text_content("#presence-text") or "").startswith(AWAY_TEXT)
        page.click("#presence-toggle")  # "I'm back"
        page.wait_for_selector("#presence.present", timeout=30_000)
        assert "(back)" in (page.text_content("#presence-text") or "")
        # asking resumes: a request offered after it, answered by a click
        try:
            page.wait_for_selector(".request.head button.approve", timeout=30_000)
        except sync_api.TimeoutError:
            pytest.fail("no request was offered after the person came back (the puzzles "
                        "finished alone first?); log: "
                        f"{page.text_content('#lines')!r:.600}")
        rid = page.get_attribute(".request.head", "data-request-id")
        requester = rid.rsplit("-", 1)[0] if rid else ""
        page.click(".request.head button.approve")
        page.wait_for_function(
            "(a) => { const td = document.querySelector(`tr[data-agent='${a}'] td.answered`);"
            " return td && td.textContent === '1'; }", arg=requester, timeout=30_000)
        spent = page.text_content(f"tr[data-agent='{requester}'] td.spent") or ""
        assert spent.endswith(" s") and float(spent[:-2]) >= 0, spent
        assert "1 answered" in (page.text_content("#yourtime") or "")
        page.screenshot(path=str(shots / "console-back.png"))
        # and away again, by the toggle: the rest goes on alone
        page.click("#presence-toggle")  # "Step away"
        page.wait_for_selector("#presence.away", timeout=30_000)
        assert "(stepped away)" in (page.text_content("#presence-text") or "")
        results = page.evaluate("window.jisaResults")
        browser.close()
    assert [r["ok"] for r in results] == [True, True, True], results
    result = session.result(timeout=120)
    assert result.summary["puzzle"]["solved"] == 2 and result.summary["requests_open_at_end"] == []
    assert verify(out / "session.mcap").ok

    events = _events(out)
    said = _availability(events)
    first_away = said.index(next(s for s in said if s[:2] == ("coordinator", "away")))
    assert "no answer to" in said[first_away][2]
    assert said[first_away + 1:] == [
        ("supervisor", "present", "back"), ("coordinator", "present", "back"),
        ("supervisor", "away", "stepped away"), ("coordinator", "away", "stepped away")]
    order = [e for e in events if e.kind == "supervisor.availability"
             or (e.kind in ("help.request", "help.response") and e.source == "coordinator")]
    i_back = next(i for i, e in enumerate(order) if e.kind == "supervisor.availability"
                  and e.source == "coordinator" and e.body.state == "present")
    offered_after = {e.body.request_id for e in order[i_back:] if e.kind == "help.request"}
    assert rid in offered_after
    (answer,) = [e for e in order if e.kind == "help.response"]
    assert answer.body.request_id == rid and answer.body.responder == "supervisor"
    assert answer.body.decision == "approve"
    assert order.index(answer) > i_back
    mine = [e for e in events if e.source == "supervisor" and e.kind == "help.response"]
    assert [e.body.request_id for e in mine] == [rid]
    assert not [e for e in events if e.kind == "error" and e.source != "supervisor"]
