"""End to end: a puzzle session whose supervisor is the console, driven by a person's
clicks in a real headless Chromium (the system browser, no download). The test approves
one merge request, declines another, deletes a piece (in a turned, zoomed view), drags
a trim frame with the mouse and sends it, approves the other, then
checks the recording: the responses and the intervention are there, attributed to the
console, and the agents acted on them."""

from __future__ import annotations

import statistics
from pathlib import Path
from typing import Any

import pytest

from coordinator.session.puzzle_scenarios import puzzle_scenario
from recorder.reader import iter_recorded
from tests.console.browser import (
    ARGS,
    CHROMIUM,
    ConsoleSession,
    artifacts,
    needs_chromium,
    next_request,
    with_console,
)
from tests.jisa_puzzle.helpers import SMALL

pytestmark = [pytest.mark.integration, needs_chromium]


def _scenario() -> Any:
    # Every merge asks (threshold above the entropy maximum), two per puzzle, then the
    # trim frame; time-outs long enough for a test that is slow to start.
    sc = puzzle_scenario("jisa", SMALL, agent={
        "sc_policy": "entropy", "sc_threshold": 9.0, "max_requests": 2,
        "merge_timeout_s": 60, "trim_timeout_s": 60})
    return with_console(sc, rate=1.0, sim_seconds=120.0)


def test_a_person_supervises_a_puzzle_session_in_the_browser(tmp_path: Path) -> None:
    sync_api = pytest.importorskip("playwright.sync_api")
    shots = artifacts(tmp_path)
    out = tmp_path / "session"
    session = ConsoleSession(_scenario(), 5, out, "console-e2e")
    url = session.url

    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        page = browser.new_page(viewport={"width": 1280, "height": 900})
        page.goto(url)
        second = browser.new_page()  # several tabs show the same state
        second.goto(url)

        def head(not_id: str = "", task: str = "merge_approval") -> str:
            sel = f".request.head[data-task={task}]"
            page.wait_for_function(
                "([sel, not_id]) => { const e = document.querySelector(sel); return e &&"
                " e.dataset.requestId !== not_id && !e.textContent.includes('sent:'); }",
                arg=[sel, not_id], timeout=20_000)
            rid = page.get_attribute(sel, "data-request-id")
            assert rid
            return rid

        def last_result() -> dict[str, Any]:
            page.wait_for_function("() => window.jisaResults.length > 0")
            return page.evaluate("window.jisaResults[window.jisaResults.length - 1]")  # type: ignore[no-any-return]

        approved = head()
        second.wait_for_selector(f".request[data-request-id='{approved}']")
        page.click(f".request[data-request-id='{approved}'] button.approve")
        declined = head(not_id=approved)
        page.keyboard.press("d")
        target_req = head(not_id=declined)
        # bad input: a malformed message and a decision for a closed request
        page.evaluate("window.jisaSendRaw('{not json')")
        page.wait_for_function("() => document.getElementById('banner').textContent"
                               ".includes('not JSON')")
        assert "error" in (page.get_attribute("#banner", "class") or "")
        page.evaluate(f"window.jisaSendRaw(JSON.stringify({{op: 'respond', request_id: "
                      f"{approved!r}, decision: 'decline'}}))")
        page.wait_for_function(f"() => document.getElementById('banner').textContent"
                               f".includes('{approved} was already')")
        # a long message stays on one line: the page under the pointer does not move
        top = "document.querySelector('main').getBoundingClientRect().top"
        before = page.evaluate(top)
        page.evaluate("banner(false, 'a long message '.repeat(60))")
        assert page.evaluate(top) == before
        assert page.get_attribute("#banner", "title") == "a long message " * 60
        # delete one piece of the largest cluster of the puzzle that is waiting
        target = page.get_attribute(f".request[data-request-id='{target_req}']",
                                    "data-request-id").rsplit("-", 1)[0]  # type: ignore[union-attr]
        # turn the view a quarter right and zoom in: the click still picks the piece
        page.click(f".puzzle[data-target={target}] button.rotr")
        page.click(f".puzzle[data-target={target}] button.zoomin")
        page.wait_for_function(f"() => views[{target!r}].rot === 1 && views[{target!r}].zoom > 1")
        page.wait_for_timeout(100)
        cell = page.evaluate(f"window.jisaCellCenter({target!r}, 0)")
        page.locator(f"canvas[data-target={target}]").click(
            position={"x": cell["x"], "y": cell["y"]})
        page.wait_for_selector(f".puzzle[data-target={target}] button.delete:has-text('(1)')")
        page.click(f".puzzle[data-target={target}] button.delete")
        try:
            page.wait_for_function("() => document.getElementById('lines').textContent"
                                   ".includes('routed to')", timeout=10_000)
        except sync_api.TimeoutError:  # say what the page saw instead
            pytest.fail("the deletion was not routed; banner: "
                        f"{page.text_content('#banner')!r}; last results: "
                        f"{page.evaluate('window.jisaResults.slice(-3)')}; last sent: "
                        f"{page.evaluate('window.jisaClicks.slice(-2)')}")
        page.screenshot(path=str(shots / "console-merge.png"))
        page.click(f".request[data-request-id='{target_req}'] button.decline")
        # the rest: approve merges with the keyboard, approve the trim frames
        seen = {approved, declined, target_req}
        trims: list[str] = []
        while len(trims) < 2:
            rid, task = next_request(page, seen, 20_000)
            if task == "trim_approval":
                if not trims:  # drag the frame a piece right with the mouse, and back
                    # the canvas has its size and its handlers once its image has loaded
                    page.wait_for_selector(f".request[data-request-id='{rid}'] canvas[data-drawn]")
                    f0 = page.evaluate(f"window.jisaTrimFrame({rid!r})")
                    trim_edit = {k: f0["frame"][k] for k in ("y", "x", "turns")}
                    # press on the frame where the canvas is now (the cards above it
                    # may move it between two calls: then press again); the drag
                    # counts from where it began
                    for _ in range(3):
                        page.locator(f".request[data-request-id='{rid}'] canvas").hover(
                            position=f0["at"])
                        page.mouse.down()
                        start = page.evaluate(f"window.jisaTrimFrame({rid!r})")["drag"]
                        if start:
                            break
                        page.mouse.up()
                    assert start, "pressing on the frame did not start a drag, 3 times"
                    page.mouse.move(start["x"] + f0["piece"], start["y"], steps=4)
                    moved = page.evaluate(f"window.jisaTrimFrame({rid!r})")["frame"]
                    assert moved == {**trim_edit, "x": trim_edit["x"] + 1}
                    page.screenshot(path=str(shots / "console-trim.png"))
                    page.mouse.move(start["x"], start["y"], steps=4)
                    page.mouse.up()
                    dragged = page.evaluate(f"window.jisaTrimFrame({rid!r})")["frame"]
                    assert dragged == trim_edit
                page.click(f".request[data-request-id='{rid}'] button.approve")
                trims.append(rid)
            else:
                page.keyboard.press("a")
        assert last_result()["ok"]
        clicks = page.evaluate("window.jisaClicks")
        browser.close()
    assert session.result(timeout=30).summary["puzzle"]["solved"] == 2

    rec = list(iter_recorded(out / "session.mcap"))
    events = [r.envelope for r in rec]
    hello = next(e for e in events if e.kind == "agent.hello" and e.source == "supervisor")
    assert hello.body.agent_kind == "console"  # type: ignore[attr-defined]
    mine = {e.body.request_id: e.body for e in events  # type: ignore[attr-defined]
            if e.kind == "help.response" and e.source == "supervisor"}
    routed = {e.body.request_id: e.body for e in events  # type: ignore[attr-defined]
              if e.kind == "help.response" and e.source == "coordinator"}
    assert mine[approved].decision == "approve" and mine[declined].decision == "decline"
    # the dragged frame went as an edit (the same place), the other one approved
    assert (mine[trims[0]].decision, mine[trims[0]].edit) == ("edit", trim_edit)
    assert mine[trims[1]].decision == "approve"
    for rid, body in mine.items():
        assert routed[rid] == body and body.responder == "supervisor"
    ivs = [e for e in events if e.kind == "intervention"]
    assert [(e.source, e.body.target, e.body.responder) for e in ivs] == [  # type: ignore[attr-defined]
        ("supervisor", target, "supervisor"), ("coordinator", target, "supervisor")]
    assert ivs[0].body.body.pieces == (cell["piece"],)  # type: ignore[attr-defined]
    # nobody rejected the console's events; the agents acted on them
    errors = [e for e in events if e.kind == "error" and e.source != "supervisor"]
    assert errors == [], [e.body for e in errors]
    timeouts = [e for e in events if e.kind == "help.timeout"]
    assert timeouts == []
    solved = {e.source for e in events if e.kind == "puzzle.solved"}
    assert solved == {"puzzle1", "puzzle2"}
    # click to recorded (recorder receive time), wall clock of this machine
    log_ns = {r.envelope.body.request_id: r.log_time_ns for r in rec  # type: ignore[attr-defined]
              if r.envelope.kind == "help.response" and r.envelope.source == "supervisor"}
    lat = [log_ns[c["what"]["request_id"]] / 1e6 - c["t"] for c in clicks
           if isinstance(c["what"], dict) and c["what"].get("request_id") in log_ns
           and c["what"]["request_id"] in mine and c["what"].get("decision") ==
           mine[c["what"]["request_id"]].decision]
    assert lat
    print(f"click to recorded: median {statistics.median(lat):.1f} ms, max {max(lat):.1f} ms "
          f"over {len(lat)} decisions")
    assert max(lat) < 1000
