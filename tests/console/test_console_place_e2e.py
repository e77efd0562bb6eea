"""End to end: in a real headless Chromium, the person answers a merge of a single piece
with where the piece goes (a click on its cell and a turn) instead of declining; the
recording holds the edit, the coordinator routed it and the agent applied it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from coordinator.session.puzzle_scenarios import puzzle_scenario
from recorder.puzzle_summary import puzzle_summary
from recorder.reader import iter_recorded
from tests.console.browser import (
    ARGS,
    CHROMIUM,
    ConsoleSession,
    needs_chromium,
    next_request,
    with_console,
)
from tests.jisa_puzzle.helpers import SMALL

pytestmark = [pytest.mark.integration, needs_chromium]


def _scenario() -> Any:
    # One puzzle; every merge asks (threshold above the entropy maximum), at most 12.
    sc = puzzle_scenario("jisa", SMALL[:1], agent={
        "sc_policy": "entropy", "sc_threshold": 9.0, "max_requests": 12,
        "merge_timeout_s": 60, "trim_timeout_s": 60})
    return with_console(sc, rate=1.0, sim_seconds=120.0)


def test_a_person_places_a_piece_instead_of_declining(tmp_path: Path) -> None:
    sync_api = pytest.importorskip("playwright.sync_api")
    out = tmp_path / "session"
    session = ConsoleSession(_scenario(), 3, out, "console-place")
    placed: dict[str, Any] = {}
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        page = browser.new_page(viewport={"width": 1280, "height": 900})
        page.goto(session.url)
        seen: set[str] = set()
        while True:
            rid, task = next_request(page, seen, 30_000)
            if task == "trim_approval":
                page.click(f".request[data-request-id='{rid}'] button.approve")
                break
            single = page.evaluate(
                f"state.pending.find(r => r.request_id === {rid!r}).single || null")
            if single is None or placed:
                if single is None:  # two clusters, or two single pieces: nothing to place
                    assert page.locator(f".request[data-request-id='{rid}'] "
                                        "button.send-place").count() == 0
                page.keyboard.press("a")
                continue
            send = page.locator(f".request[data-request-id='{rid}'] button.send-place")
            assert send.is_disabled()  # no cell chosen yet
            # Its own cell, a quarter turn on: "the right place, the wrong way round".
            # the canvas has its size and its handler once its image has loaded
            page.wait_for_selector(f".request[data-request-id='{rid}'] canvas[data-drawn]")
            at = page.evaluate(f"window.jisaPlaceCell({rid!r}, {single['y']}, {single['x']})")
            page.locator(f".request[data-request-id='{rid}'] canvas").click(position=at)
            page.wait_for_selector(f".request[data-request-id='{rid}'] button.send-place:enabled")
            page.keyboard.press("t")
            placed = {"rid": rid, "edit": {"y": single["y"], "x": single["x"],
                                           "turns": (single["turns"] + 1) % 4},
                      "piece": single["piece"]}
            page.wait_for_function(f"() => places[{rid!r}].turns === {placed['edit']['turns']}")
            page.keyboard.press("p")
        browser.close()
    assert placed, "no merge of a single piece into a cluster was asked"
    result = session.result(timeout=60)
    assert result.summary["puzzle"]["puzzles"]["puzzle1"]["placed"] == 1

    events = [r.envelope for r in iter_recorded(out / "session.mcap")]
    answers = {(e.source, e.body.request_id): e.body for e in events  # type: ignore[attr-defined]
               if e.kind == "help.response"}
    mine = answers[("supervisor", placed["rid"])]
    assert (mine.decision, mine.edit) == ("edit", placed["edit"])
    assert answers[("coordinator", placed["rid"])] == mine  # routed as sent
    errors = [e.body for e in events if e.kind == "error"]
    assert errors == []  # the agent took the placement
    assert puzzle_summary(events)["puzzles"]["puzzle1"]["placed"] == 1
    # The agent's next snapshot has the piece in a cluster, turned as told (the edit's
    # turns are in the frame of the cluster it joined, which the merge does not turn).
    closed = next(e.stamp_ns for e in events if e.kind == "help.response"
                  and e.source == "coordinator" and e.body.request_id == placed["rid"])  # type: ignore[attr-defined]
    after = next(e.body for e in events if e.kind == "puzzle.clusters"
                 and e.source == "puzzle1" and e.stamp_ns >= closed)
    rows = after.layout.tolist()  # type: ignore[attr-defined]
    [(cluster, _, _, _, turns)] = [r for r in rows if r[1] == placed["piece"]]
    assert turns == placed["edit"]["turns"]
    assert sum(1 for r in rows if r[0] == cluster) > 1
