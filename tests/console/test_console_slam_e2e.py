"""End to end: a collaborative SLAM session (`--scenario slam`) whose supervisor is the
console, driven by a person's mouse in a real headless Chromium (the system browser, no
download). The test toggles map cells (and measures click to recorded), answers the
robot's pose request with a pose dragged on the map, frees a region of the global map,
corrects the pose unasked, switches the headset's builder on and off, walks the headset
and sends an edit off the map; then checks the
recording: the response and the interventions are there, attributed to the console,
and the robot and the coordinator acted on them."""

from __future__ import annotations

import itertools
import math
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agents.grid.deltas import apply_delta
from bus_schema.events import HelpResponse, Intervention
from bus_schema.interventions import CorrectPose, FreeRegion, HeadsetMapper, SetCells
from bus_schema.slam import SlamFinished, SlamMapDelta, SlamPose, SlamTruth, SlamWalk
from coordinator.session.slam_scenarios import slam_scenario
from recorder.reader import iter_recorded
from tests.console.browser import (
    ARGS,
    CHROMIUM,
    ConsoleSession,
    artifacts,
    needs_chromium,
    with_console,
)

pytestmark = [pytest.mark.integration, needs_chromium]
CLICKS = 25
SEED = 1  # its first requests come at about 30 s of simulated time (10 s at rate 3)
WALK = ((1.5, 0.6), (2.5, 0.6))  # from the headset's start at (0.6, 0.6)


def _scenario() -> Any:
    # Rate 3; the session ends when the person says they are done (or at 150 s). The
    # robot asks for its pose below N_eff / N = 0.9: with the line refinement its arena
    # filter stays above the default 0.5 (docs/slam-jisa.md), and this test is about
    # answering a pose request.
    sc = slam_scenario("jisa", sim_seconds=150.0, robot={"r_th": 0.9})
    return with_console(sc, rate=3.0, done_when=(("supervisor", "slam.finished"),))


def test_a_person_supervises_a_slam_session_in_the_browser(tmp_path: Path) -> None:
    sync_api = pytest.importorskip("playwright.sync_api")
    shots = artifacts(tmp_path)
    out = tmp_path / "session"
    session = ConsoleSession(_scenario(), SEED, out, "console-slam-e2e")
    url = session.url

    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        page = browser.new_page(viewport={"width": 1400, "height": 1000})
        page.goto(url)
        page.wait_for_function("() => window.jisaMapStats.keyframes > 0 && window.jisaMapView()"
                               ".rows > 0", timeout=30_000)
        page.wait_for_selector("#agentlist tr[data-agent=robot] .st-alive")
        # The robot's particles reach the page and the particles layer draws them.
        page.wait_for_function("() => state.slam.pose && state.slam.pose.particles.length "
                               "=== 30 && window.jisaMapStats.particles === 30",
                               timeout=30_000)
        assert page.is_checked("#layers input[data-layer=particles]")

        def results() -> int:
            return page.evaluate("window.jisaResults.length")  # type: ignore[no-any-return]

        def result_after(n: int) -> dict[str, Any]:
            page.wait_for_function("(n) => window.jisaResults.length > n", arg=n)
            return page.evaluate("window.jisaResults[window.jisaResults.length - 1]")  # type: ignore[no-any-return]

        # Toggle cells in the unknown margin below the arena, one click each: each is one
        # map.set_cells event (and the click-to-recorded latency sample).
        page.click("button.tool[data-tool=cell]")
        toggled = [(10, 400 + 2 * (k - CLICKS // 2)) for k in range(CLICKS)]
        _zoom_at(page, "window.jisaMapCell(10, 400)", -1200)
        for r, c in toggled:
            p = page.evaluate(f"window.jisaMapCell({r}, {c})")
            n = results()
            page.mouse.click(p["x"], p["y"])
            assert result_after(n)["ok"], page.evaluate("window.jisaResults.slice(-1)[0]")

        # Bad input: an edit off the map and a malformed one change nothing.
        n = results()
        page.evaluate("window.jisaSendRaw(JSON.stringify({op: 'map_edit', edit: "
                      "'free_region', r0: 0, c0: 790, r1: 5, c1: 900}))")
        bad = result_after(n)
        assert not bad["ok"] and "outside the 241x801 map" in bad["message"]
        assert "outside" in page.text_content("#banner")  # type: ignore[operator]
        assert "error" in (page.get_attribute("#banner", "class") or "")

        # The headset's map builder on (from the map toolbar), and a walk with it: two
        # waypoints clicked with the Route tool, sent as one slam.walk.
        n = results()
        page.click("#mapper-on")
        assert result_after(n)["ok"]
        page.click("#fit")
        page.click("button.tool[data-tool=walk]")
        for wx, wy in WALK:
            p = page.evaluate(f"window.jisaMapPoint({wx}, {wy})")
            page.mouse.click(p["x"], p["y"])
        n = results()
        page.click("#walk")
        assert result_after(n)["ok"]

        # The robot's pose request: drag the pose where the robot really is (what the
        # person sees in the room), toward its heading, and send it.
        # A map_area request may come first (the robot found no path to a goal and has
        # moved on; the coordinator offers one request at a time): acknowledge it, as the
        # person would, and the pose request is offered next.
        page.wait_for_selector(".request.head[data-task=pose_estimation], "
                               ".request.head[data-task=map_area]", timeout=40_000)
        acked = []
        if page.get_attribute(".request.head", "data-task") == "map_area":
            acked.append((page.get_attribute(".request.head", "data-request-id"), "approve"))
            n = results()
            page.click(".request.head button.approve")
            assert result_after(n)["ok"]
            page.wait_for_selector(".request.head[data-task=pose_estimation]",
                                   timeout=40_000)
        rid = page.get_attribute(".request.head", "data-request-id")
        assert rid
        page.click("#fit")
        page.click(f".request[data-request-id='{rid}'] button.tool-select")
        seen = page.evaluate("state.slam.seen_robot")
        _zoom_at(page, f"window.jisaMapPoint({seen[0]}, {seen[1]})", -900)
        start = page.evaluate(f"window.jisaMapPoint({seen[0]}, {seen[1]})")
        tip = page.evaluate(f"window.jisaMapPoint({seen[0] + 0.8 * math.cos(seen[2])}, "
                            f"{seen[1] + 0.8 * math.sin(seen[2])})")
        page.mouse.move(start["x"], start["y"])
        page.mouse.down()
        page.mouse.move((start["x"] + tip["x"]) / 2, (start["y"] + tip["y"]) / 2)
        page.mouse.move(tip["x"], tip["y"])
        page.mouse.up()
        drawn = page.evaluate(f"poses[{rid!r}]")
        assert math.hypot(drawn["x"] - seen[0], drawn["y"] - seen[1]) < 0.05
        assert abs(math.remainder(drawn["theta"] - seen[2], 2 * math.pi)) < 0.05
        page.wait_for_selector(f".request[data-request-id='{rid}'] button.send-pose:enabled")
        page.screenshot(path=str(shots / "console-slam-pose.png"))
        page.locator("#slam").screenshot(path=str(shots / "console-slam-map.png"))
        n = results()
        page.click(f".request[data-request-id='{rid}'] button.send-pose")
        assert result_after(n)["ok"]
        page.wait_for_function("() => document.getElementById('lines').textContent"
                               ".includes('pose corrected')", timeout=20_000)

        # Free a region around an occupied cell near the robot, by dragging a rectangle.
        found = page.evaluate("""([x, y]) => {
            const g = state.slam.geometry, rr = Math.round((y - g.y0) / g.delta),
                  cc = Math.round((x - g.x0) / g.delta);
            let best = null;
            for (let r = Math.max(rr - 60, 3); r < Math.min(rr + 60, g.rows - 3); r++)
              for (let c = Math.max(cc - 60, 3); c < Math.min(cc + 60, g.cols - 3); c++)
                if (window.jisaMapValue(r, c) >= 50) {
                  const d = Math.hypot(r - rr, c - cc);
                  if (!best || d < best.d) best = {r, c, d};
                }
            return best; }""", [seen[0], seen[1]])
        assert found, "no occupied cell near the robot"
        r0, c0, r1, c1 = found["r"] - 2, found["c"] - 2, found["r"] + 2, found["c"] + 2
        page.click("button.tool[data-tool=free]")
        page.click("#fit")
        _zoom_at(page, f"window.jisaMapCell({found['r']}, {found['c']})", -900)
        a = page.evaluate(f"window.jisaMapCell({r1}, {c0})")
        b = page.evaluate(f"window.jisaMapCell({r0}, {c1})")
        page.mouse.move(a["x"], a["y"])
        page.mouse.down()
        page.mouse.move(b["x"], b["y"])
        page.mouse.up()
        freed = result_after(n + 1)
        assert freed["ok"], freed
        page.wait_for_function(f"() => window.jisaMapValue({found['r']}, {found['c']}) === 0",
                               timeout=20_000)
        page.locator("#slam").screenshot(path=str(shots / "console-slam-freed.png"))
        page.click("#fit")
        _zoom_at(page, "window.jisaMapPoint(5.0, 4.0)", -500)  # Region I
        page.screenshot(path=str(shots / "console-slam.png"))
        # An unasked pose correction: the Pose tool with no request waiting, then the
        # toolbar's button (the robot's pose as seen, its heading turned 3 degrees).
        assert not page.evaluate("state.pending.some(r => r.task === 'pose_estimation')")
        page.click("button.tool[data-tool=pose]")
        seen2 = page.evaluate("state.slam.seen_robot")
        # The robot may have driven out of the Region I view: zoom from the whole map.
        page.click("#fit")
        _zoom_at(page, f"window.jisaMapPoint({seen2[0]}, {seen2[1]})", -300)
        th = seen2[2] + math.radians(3)
        start = page.evaluate(f"window.jisaMapPoint({seen2[0]}, {seen2[1]})")
        tip = page.evaluate(f"window.jisaMapPoint({seen2[0] + 0.8 * math.cos(th)}, "
                            f"{seen2[1] + 0.8 * math.sin(th)})")
        page.mouse.move(start["x"], start["y"])
        page.mouse.down()
        page.mouse.move(tip["x"], tip["y"], steps=3)
        page.mouse.up()
        unasked = page.evaluate("poses[UNASKED]")
        n = results()
        page.click("#correct:enabled")
        assert result_after(n)["ok"]
        # The builder off again: the headset publishes what it mapped from where it stands.
        n = results()
        page.click("#mapper-off")
        assert result_after(n)["ok"]
        # The headset publishes its map in a round after the switch reaches it, and the
        # page does not see the headset's own map: wait for the coordinator to route the
        # switch, then until the headset itself has been heard from two simulated
        # seconds later (a fixed wall-clock wait was too short when the machine was
        # slow).
        page.wait_for_function("() => state.log.filter(l => l.text.includes("
                               "'routed to arhmd: headset.mapper')).length >= 2",
                               timeout=20_000)
        routed_s = page.evaluate("state.now_s")
        page.wait_for_function("(t) => state.agents.some(a => a.id === 'arhmd' && "
                               "a.last_s > t)", arg=routed_s + 2.0, timeout=60_000)
        clicks = page.evaluate("window.jisaClicks")
        stats = page.evaluate("window.jisaMapStats")
        n = results()
        page.click("#finish")  # the person's part is done: the session ends
        assert result_after(n)["ok"]
        page.wait_for_selector("#finish:disabled")
        browser.close()
    result = session.result(timeout=60)

    rec = list(iter_recorded(out / "session.mcap"))
    events = [r.envelope for r in rec]
    hello = next(e for e in events if e.kind == "agent.hello" and e.source == "supervisor")
    assert hello.body.agent_kind == "console"  # type: ignore[attr-defined]
    # the pose response: the console's, routed by the coordinator, as drawn
    mine = [e for e in events if isinstance(e.body, HelpResponse) and e.source == "supervisor"]
    assert [(e.body.request_id, e.body.decision) for e in mine] == [*acked, (rid, "edit")]  # type: ignore[attr-defined]
    resp = mine[-1].body
    assert isinstance(resp, HelpResponse) and resp.responder == "supervisor"
    assert resp.edit == {"x": round(drawn["x"], 4), "y": round(drawn["y"], 4),
                         "theta": round(math.remainder(drawn["theta"], 2 * math.pi), 5)}
    routed = next(e for e in events if isinstance(e.body, HelpResponse)
                  and e.source == "coordinator" and e.body.request_id == rid)
    assert routed.body == resp
    # the robot took the pose: a corrected estimate after the response, near it
    corrected = [e for e in events if isinstance(e.body, SlamPose) and e.source == "robot"
                 and e.body.corrected and e.stamp_ns >= routed.stamp_ns]
    assert corrected, "the robot published no corrected pose"
    pose = corrected[0].body.pose  # type: ignore[attr-defined]
    assert math.hypot(pose[0] - resp.edit["x"], pose[1] - resp.edit["y"]) < 0.3
    # the interventions: cells, the builder, the freed region, all the console's
    ivs = [e for e in events if isinstance(e.body, Intervention) and e.source == "supervisor"]
    kinds = [type(e.body.body).__name__ for e in ivs]  # type: ignore[attr-defined]
    assert kinds == ["SetCells"] * CLICKS + ["HeadsetMapper", "FreeRegion", "CorrectPose",
                                             "HeadsetMapper"], kinds
    walks = [e for e in events if isinstance(e.body, SlamWalk) and e.source == "supervisor"]
    assert len(walks) == 1
    end = walks[0].body.route[-1]  # type: ignore[attr-defined]
    assert np.allclose(walks[0].body.route, WALK, atol=0.1)  # type: ignore[attr-defined]
    there = [e for e in events if isinstance(e.body, SlamTruth) and e.stamp_ns > walks[0].stamp_ns
             and math.hypot(e.body.headset[0] - end[0], e.body.headset[1] - end[1]) < 0.05]
    assert there, "the headset did not walk the route"
    done = [e for e in events if isinstance(e.body, SlamFinished) and e.source == "supervisor"]
    assert len(done) == 1 and result.reason == "done"
    assert all(e.body.responder == "supervisor" for e in ivs)  # type: ignore[attr-defined]
    for e, (r, c) in zip(ivs, toggled, strict=False):
        assert isinstance(e.body, Intervention) and isinstance(e.body.body, SetCells)
        assert e.body.body.cells.tolist() == [[r, c]] and e.body.body.occupied
    assert ivs[CLICKS].body.body == HeadsetMapper(True)  # type: ignore[attr-defined]
    assert ivs[-3].body.body == FreeRegion(r0, c0, r1, c1)  # type: ignore[attr-defined]
    fix = CorrectPose(round(unasked["x"], 4), round(unasked["y"], 4),
                      round(math.remainder(unasked["theta"], 2 * math.pi), 5))
    assert ivs[-2].body.body == fix  # type: ignore[attr-defined]
    assert math.hypot(fix.x - seen2[0], fix.y - seen2[1]) < 0.05
    fwd = [e for e in events if isinstance(e.body, Intervention) and e.source == "coordinator"]
    assert [(e.body.target, e.body.body) for e in fwd] == [  # type: ignore[attr-defined]
        ("arhmd", HeadsetMapper(True)), ("robot", fix), ("arhmd", HeadsetMapper(False))]
    assert any(isinstance(e.body, SlamPose) and e.source == "robot" and e.body.corrected
               and e.stamp_ns >= fwd[1].stamp_ns
               and math.hypot(e.body.pose[0] - fix.x, e.body.pose[1] - fix.y) < 0.3
               for e in events), "the robot did not take the unasked correction"
    # Switched off, the headset publishes what it has not published yet. When its last
    # update before the switch was itself published (every `publish_every` updates)
    # there is nothing left: then its last map came after its last move.
    headset = [e for e in events if isinstance(e.body, SlamMapDelta) and e.source == "arhmd"]
    assert any(fwd[0].stamp_ns <= e.stamp_ns for e in headset), \
        "the headset published no map while its builder was on"
    off_ns = fwd[2].stamp_ns
    if not any(e.stamp_ns >= off_ns for e in headset):
        truths = [t for t in events if isinstance(t.body, SlamTruth) and t.stamp_ns < off_ns]
        moves = [b.stamp_ns for a, b in itertools.pairwise(truths)
                 if b.body.headset != a.body.headset]  # type: ignore[attr-defined]
        assert max(e.stamp_ns for e in headset) >= max(moves, default=0), \
            "the headset published no map when its builder was switched off"
    # the coordinator acted on the edits: its global map has them
    errors = [e for e in events if e.kind == "error"]
    assert errors == [], [e.body for e in errors]
    # (A map delta stamped after the edit may still come from inputs the coordinator
    # took before it in that round: look for the first one that shows it.)
    grid = None
    before_free = None
    freed_in = None
    free_ns = ivs[-3].stamp_ns
    for e in events:
        if isinstance(e.body, SlamMapDelta) and e.source == "coordinator":
            if e.stamp_ns > free_ns and before_free is None:
                before_free = grid
            b = e.body
            grid = apply_delta(grid, b.keyframe, b.rows, b.cols, b.index, b.values)
            if before_free is not None and (grid[r0:r1 + 1, c0:c1 + 1] == 0).all():
                freed_in = e.stamp_ns
                break
    assert grid is not None and before_free is not None
    assert (before_free[r0:r1 + 1, c0:c1 + 1] == 100).any()
    assert freed_in is not None, "no global map after the edit has the region free"
    assert freed_in - free_ns < 2_000_000_000  # within two simulated seconds
    assert all(grid[r, c] == 100 for r, c in toggled)

    # click to recorded (the recorder's receive time), on this machine's wall clock
    log_ns = {e.envelope.body.intervention_id: e.log_time_ns for e in rec  # type: ignore[attr-defined]
              if isinstance(e.envelope.body, Intervention) and e.envelope.source == "supervisor"}
    cell_clicks = [c for c in clicks if isinstance(c["what"], dict)
                   and c["what"].get("edit") == "cells"]
    assert len(cell_clicks) == CLICKS
    lat = np.array([log_ns[e.body.intervention_id] / 1e6 - c["t"]  # type: ignore[attr-defined]
                    for e, c in zip(ivs[:CLICKS], cell_clicks, strict=True)])
    p95 = float(np.percentile(lat, 95))
    print(f"\nclick to recorded over {CLICKS} map edits: median {statistics.median(lat):.1f} ms, "
          f"p95 {p95:.1f} ms, max {lat.max():.1f} ms; map: {stats['keyframes']} keyframe(s), "
          f"{stats['deltas']} deltas, {stats['cells']} cells painted in "
          f"{stats['paint_ms']:.1f} ms, {stats['frames']} frames drawn in "
          f"{stats['draw_ms']:.1f} ms (max {stats['max_draw_ms']:.1f}); screenshots in {shots}")
    assert p95 <= 100.0, lat


def _zoom_at(page: Any, where: str, wheel: float) -> None:
    """Zoom the map with the mouse wheel around a point (cells large enough that a click
    at a cell's centre lands in it whatever the browser rounds)."""
    p = page.evaluate(where)
    before = page.evaluate("window.jisaMapView().s")
    page.mouse.move(p["x"], p["y"])
    page.mouse.wheel(0, wheel)
    page.wait_for_function("(s) => window.jisaMapView().s !== s", arg=before)


def test_a_2000_by_2000_map_stays_fluid(tmp_path: Path) -> None:
    """The console's web side alone (no bus): a 2000x2000 global map, then deltas of
    4000 changed cells each (a LiDAR sweep's worth), pushed as the shell pushes them;
    the page paints each delta into its offscreen image and redraws the view, and keeps
    zooming and panning. Prints what each step costs."""
    sync_api = pytest.importorskip("playwright.sync_api")
    from agents.runtime.shell import ShellConfig
    from agents.supervisor.console.reducer import ConsoleSupervisor
    from agents.supervisor.console.server import ConsoleShell
    from bus_schema import Envelope

    n, deltas, per = 2000, 40, 4000
    shell = ConsoleShell(ConsoleSupervisor(), ShellConfig("s", "supervisor", 0, config={}))
    r = shell.console
    shell.state = r.init("supervisor", {}, 0)
    rng = np.random.default_rng(0)
    grid = np.full((n, n), -1, dtype=np.int8)
    grid[rng.integers(0, n, 20_000), rng.integers(0, n, 20_000)] = 100

    def feed(seq: int, keyframe: bool, index: Any, values: Any) -> None:
        d = SlamMapDelta("global", seq, keyframe, 0.0, 0.0, 0.05, n, n,
                         np.asarray(index, dtype=np.int64), np.asarray(values, dtype=np.int8))
        shell.state, _ = r.step(shell.state, Envelope("s", "coordinator", seq + 1, seq, d))

    shell.web.start()
    try:
        with sync_api.sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            page.goto(shell.web.url)
            page.wait_for_function("() => document.getElementById('conn').textContent"
                                   " === 'connected'")
            feed(0, True, [], grid.reshape(-1))
            t0 = time.perf_counter()
            shell.push()
            page.wait_for_function("() => window.jisaMapStats.keyframes === 1")
            keyframe_s = time.perf_counter() - t0
            push_ms = []
            changed_cells = 0
            for k in range(1, deltas + 1):
                index = rng.choice(n * n, per, replace=False)
                before = shell.console_state().slam.grid
                feed(k, False, index, rng.choice(np.array([0, 100], np.int8), per))
                after = shell.console_state().slam.grid
                assert before is not None and after is not None
                changed_cells += int((before != after).sum())
                t = time.perf_counter()
                shell.push()
                push_ms.append((time.perf_counter() - t) * 1e3)
                page.wait_for_function("(k) => window.jisaMapView().seq === k", arg=k)
            for i in range(10):  # zoom in and out, pan
                page.mouse.move(900 + 10 * i, 500)
                page.mouse.wheel(0, -300 if i < 5 else 300)
            page.mouse.move(900, 500)
            page.mouse.down()
            page.mouse.move(700, 400, steps=10)
            page.mouse.up()
            page.wait_for_timeout(200)
            stats = page.evaluate("window.jisaMapStats")
            sample = np.r_[rng.integers(0, n * n, 200), index[:300]]  # and the last delta's
            got = page.evaluate("(idx) => idx.map(i => window.jisaMapValue(Math.floor(i / "
                                f"{n}), i % {n}))", sample.tolist())
            pixels = page.evaluate("(idx) => idx.map(i => window.jisaMapPixel(Math.floor(i / "
                                   f"{n}), i % {n}))", sample.tolist())
            colours = page.evaluate("window.jisaMapColours")
            page.locator("#slam").screenshot(path=str(artifacts(tmp_path) /
                                                      "console-map-2000.png"))
            browser.close()
    finally:
        shell.web.stop()
    final = shell.console_state().slam.grid
    assert final is not None and got == final.reshape(-1)[sample].tolist()
    want = [colours["unknown" if v < 0 else "occupied" if v >= 50 else "free"] for v in got]
    assert pixels == want  # the offscreen image shows what the cells hold
    assert stats["keyframes"] == 1 and stats["deltas"] == deltas
    assert stats["cells"] == changed_cells  # only what changed crossed the websocket
    paint = stats["paint_ms"] / deltas
    draw = stats["draw_ms"] / max(stats["frames"], 1)
    print(f"\n2000x2000 map: keyframe pushed and painted in {keyframe_s * 1e3:.0f} ms; "
          f"per delta of {per} cells: shell push {statistics.median(push_ms):.1f} ms median, "
          f"page paint {paint:.2f} ms mean; {stats['frames']} frames drawn, "
          f"{draw:.2f} ms mean, {stats['max_draw_ms']:.1f} ms max")
    assert paint < 16.0 and draw < 16.0
