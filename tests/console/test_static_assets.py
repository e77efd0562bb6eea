"""The console's page ships as package data (`agents/supervisor/console/static/`): it is
in the wheel, and the server serves its files as they are, with their content types."""

from __future__ import annotations

import asyncio
import subprocess
import sys
import tomllib
import zipfile
from importlib.resources import files
from pathlib import Path

import aiohttp
import pytest
from setuptools import find_namespace_packages

from agents.runtime.shell import ShellConfig
from agents.supervisor.console.reducer import ConsoleSupervisor
from agents.supervisor.console.server import ConsoleShell

ROOT = Path(__file__).resolve().parents[2]
STATIC = "agents/supervisor/console/static"
NAMES = ("index.html", "console.js", "console.css")


def _package_file(name: str) -> bytes:
    return (files("agents.supervisor.console") / "static" / name).read_bytes()


@pytest.mark.timeout(240)
def test_the_wheel_holds_the_page(jisa_wheel: Path, jisa_site: Path, tmp_path: Path) -> None:
    """The wheel holds the three files, and the server installed from it reads them."""
    with zipfile.ZipFile(jisa_wheel) as whl:
        names = set(whl.namelist())
        for name in NAMES:
            assert f"{STATIC}/{name}" in names
            assert whl.read(f"{STATIC}/{name}") == _package_file(name)
        assert f"{STATIC}/__init__.py" not in names  # data, not a package
    # Installed from the wheel (not the editable checkout), the server finds its page.
    target = jisa_site
    probe = ("import agents.supervisor.console.server as s, sys; "
             "print(s.__file__); sys.stdout.flush(); "
             "[s.static_file(n) for n in s.STATIC_TYPES]")
    run = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         timeout=55, check=False, cwd=tmp_path,
                         env={"PYTHONPATH": str(target), "PATH": "/usr/bin:/bin"})
    assert run.returncode == 0, run.stderr
    assert Path(run.stdout.strip()).is_relative_to(target), run.stdout


def test_static_is_data_not_a_package() -> None:
    """The package discovery of pyproject.toml (which finds directories without an
    `__init__.py` too) leaves `static/` out; its files go in as the console's data."""
    tool = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    find = tool["packages"]["find"]
    found = find_namespace_packages(str(ROOT), include=find["include"],
                                    exclude=find.get("exclude", ()))
    assert "agents.supervisor.console" in found
    assert "agents.supervisor.console.static" not in found
    assert "static/*" in tool["package-data"]["agents.supervisor.console"]


async def _fetch(url: str) -> tuple[int, str, bytes]:
    async with aiohttp.ClientSession() as s, s.get(url) as r:
        return r.status, r.headers.get("Content-Type", ""), await r.read()


def test_the_server_serves_the_page_and_its_files() -> None:
    shell = ConsoleShell(ConsoleSupervisor(), ShellConfig("s", "supervisor", 0, config={}))
    shell.web.start()
    try:
        base = shell.web.url.split("?")[0]
        expected = {shell.web.url: ("text/html", "index.html"),
                    base + "static/console.js": ("text/javascript", "console.js"),
                    base + "static/console.css": ("text/css", "console.css")}
        for url, (ctype, name) in expected.items():
            status, got_type, body = asyncio.run(_fetch(url))
            assert status == 200, url
            assert got_type.split(";")[0].strip() == ctype, (url, got_type)
            assert "charset=utf-8" in got_type.lower(), (url, got_type)
            assert body == _package_file(name), url
        page = _package_file("index.html").decode()
        assert 'href="static/console.css"' in page and 'src="static/console.js"' in page
        for missing in ("static/nothing.js", "static/index.html", "static/..%2fserver.py"):
            assert asyncio.run(_fetch(base + missing))[0] == 404, missing
    finally:
        shell.web.stop()


def test_the_token_guards_the_page_not_its_script_and_style() -> None:
    """The page needs the token (on loopback too); the script and the style sheet, the
    same for every console, are linked without it and served without it."""
    shell = ConsoleShell(ConsoleSupervisor(), ShellConfig("s", "supervisor", 0, config={}))
    shell.web.start()
    try:
        url = shell.web.url
        bare = url.split("?")[0]
        assert asyncio.run(_fetch(url))[0] == 200
        assert asyncio.run(_fetch(bare))[0] == 403
        for name in ("console.js", "console.css"):
            assert asyncio.run(_fetch(bare + "static/" + name))[0] == 200
    finally:
        shell.web.stop()
