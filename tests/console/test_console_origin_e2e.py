"""In a real browser: a page of another origin, in the same browser as the console and
knowing its URL with the token, cannot open the console's websocket nor send a decision;
a name that resolves to the console's address (DNS rebinding) gets a 403; the console's
own page, from the URL it printed, connects.

Recent Chromium blocks a public page's connections to loopback by itself (its local
network access checks); other browsers, and older ones, do not. The test switches
those checks off, so that what refuses is the console."""

from __future__ import annotations

from typing import Any

import pytest

from agents.runtime.shell import ShellConfig
from agents.supervisor.console.reducer import ConsoleSupervisor
from agents.supervisor.console.server import ConsoleShell
from tests.console.browser import ARGS, CHROMIUM, needs_chromium

pytestmark = [needs_chromium]

EVIL = "http://evil.example/"  # another site (its page is fulfilled by the test)
ATTACK = """async (ws_url) => {
  const decision = JSON.stringify({op: "respond", request_id: "r", decision: "approve"});
  return await new Promise((resolve) => {
    let opened = false;
    const ws = new WebSocket(ws_url);
    ws.onopen = () => { opened = true; ws.send(decision); setTimeout(() => ws.close(), 200); };
    ws.onclose = () => resolve(opened ? "opened" : "refused");
    setTimeout(() => resolve(opened ? "opened" : "timeout"), 5000);
  });
}"""


def test_another_origin_in_the_browser_cannot_drive_the_console() -> None:
    sync_api = pytest.importorskip("playwright.sync_api")
    shell = ConsoleShell(ConsoleSupervisor(), ShellConfig("s", "supervisor", 0, config={}))
    shell.web.start()
    url, token = shell.web.url, shell.web.token
    base = url.split("?")[0]
    port = int(base.rsplit(":", 1)[1].strip("/"))
    ws_url = base.replace("http", "ws", 1) + f"ws?token={token}"
    try:
        with sync_api.sync_playwright() as pw:
            browser = pw.chromium.launch(
                executable_path=CHROMIUM, headless=True,
                args=[*ARGS, "--disable-features=LocalNetworkAccessChecks",
                      "--host-resolver-rules=MAP rebind.example 127.0.0.1"])
            evil = browser.new_page()

            def fulfil(route: Any) -> None:
                route.fulfill(status=200, content_type="text/html",
                              body="<!doctype html><title>another site</title>")

            evil.route(EVIL + "**", fulfil)
            evil.goto(EVIL)
            assert evil.evaluate(ATTACK, ws_url) == "refused"
            assert shell._actions.qsize() == 0  # no decision reached the shell
            assert any("Origin 'http://evil.example'" in why for why in shell.web.refused), \
                shell.web.refused
            # DNS rebinding: the browser resolves the name to the console's address
            answer = evil.goto(f"http://rebind.example:{port}/?token={token}")
            assert answer is not None and answer.status == 403
            assert "does not answer to Host" in evil.content()
            assert evil.evaluate(ATTACK, f"ws://rebind.example:{port}/ws?token={token}") \
                == "refused"
            assert shell._actions.qsize() == 0
            # the console's own page connects, and the same script from it gets through
            page = browser.new_page()
            page.goto(url)
            page.wait_for_function("() => document.getElementById('conn').textContent"
                                   " === 'connected'")
            assert page.evaluate(ATTACK, ws_url) == "opened"
            assert shell._actions.qsize() == 1
            browser.close()
    finally:
        shell.web.stop()
