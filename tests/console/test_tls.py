"""Beyond loopback the console serves HTTPS with a self-signed certificate made on first
use, and prints its SHA-256 fingerprint with the URL. Bound to an address of this
machine's other than loopback when it has one; on 127.0.0.1 with HTTPS forced by the
config (`tls`) in any case."""

from __future__ import annotations

import asyncio
import hashlib
import socket
import ssl
import stat
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import aiohttp
import psutil
import pytest

from agents.runtime.shell import ShellConfig
from agents.supervisor.console.reducer import ConsoleSupervisor
from agents.supervisor.console.server import (
    ConsoleShell,
    echo_url_from_log,
    read_console_from_log,
    read_url_from_log,
)


def _other_address() -> str | None:
    """An IPv4 address of this machine's other than loopback, if it has one."""
    for addrs in psutil.net_if_addrs().values():
        for a in addrs:
            if a.family == socket.AF_INET and not a.address.startswith("127."):
                try:
                    with socket.create_server((a.address, 0)):
                        return str(a.address)
                except OSError:
                    continue
    return None


OTHER = _other_address()
BINDS = [pytest.param({"host": "127.0.0.1", "tls": True}, id="loopback-forced")]
if OTHER is not None:
    BINDS.insert(0, pytest.param({"host": OTHER}, id="other-address"))


def _shell(**config: Any) -> ConsoleShell:
    return ConsoleShell(ConsoleSupervisor(), ShellConfig("s", "supervisor", 0, config=config))


def _peer_fingerprint(host: str, port: int) -> str:
    """The SHA-256 of the certificate the server presents (not verified here)."""
    ctx = ssl.create_default_context()
    ctx.check_hostname = False
    ctx.verify_mode = ssl.CERT_NONE
    with socket.create_connection((host, port), timeout=5) as raw, \
            ctx.wrap_socket(raw, server_hostname=host) as tls:
        der = tls.getpeercert(binary_form=True)
    assert der is not None
    return ":".join(f"{b:02X}" for b in hashlib.sha256(der).digest())


async def _get(url: str, ctx: ssl.SSLContext | bool) -> tuple[int, str]:
    async with aiohttp.ClientSession() as s, s.get(url, ssl=ctx) as r:
        return r.status, await r.text()


async def _ws_opens(url: str, ctx: ssl.SSLContext, origin: str) -> bool:
    try:
        async with aiohttp.ClientSession() as s, s.ws_connect(url, ssl=ctx, origin=origin):
            return True
    except aiohttp.WSServerHandshakeError as exc:
        assert exc.status == 403
        return False


@pytest.mark.parametrize("config", BINDS)
def test_https_with_the_printed_certificate(config: dict[str, Any], tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    certs = tmp_path / "certs"
    shell = _shell(**config, cert_dir=str(certs))
    shell.web.start()
    try:
        url, cert = shell.web.url, shell.web.cert
        assert cert is not None
        parts = urlsplit(url)
        host, port = str(parts.hostname), int(parts.port or 0)
        assert parts.scheme == "https" and host == config["host"]
        assert parts.query == f"token={shell.web.token}"
        # the printed line: the URL and the fingerprint, read back as the launcher does
        log = tmp_path / "supervisor.log"
        log.write_text("starting\n" + shell.web.announcement("supervisor") + "\n")
        assert read_url_from_log(log) == url
        found = read_console_from_log(log)
        assert found is not None and found[0] == url
        printed = found[1]
        assert printed is not None and len(printed.split(":")) == 32
        echo_url_from_log(log).join(5)
        err = capsys.readouterr().err
        assert f"supervisor console: {url}" in err and printed in err
        # the certificate the server presents is the one made in cert_dir, its
        # fingerprint the printed one, and it holds the address (verified by TLS)
        assert _peer_fingerprint(host, port) == printed
        assert cert.cert.parent == certs and cert.fingerprint == printed
        assert stat.S_IMODE(cert.key.stat().st_mode) == 0o600
        trusting = ssl.create_default_context(cafile=str(cert.cert))
        status, page = asyncio.run(_get(url, trusting))
        assert status == 200 and "<html" in page
        assert asyncio.run(_get(url.split("?")[0], trusting))[0] == 403  # token
        with pytest.raises(aiohttp.ClientError):  # no plain HTTP on that port
            asyncio.run(_get(url.replace("https", "http", 1), False))
        # the websocket: wss, from the page's own https origin only
        ws = url.split("?")[0].replace("https", "wss", 1) + f"ws?token={shell.web.token}"
        origin = url.split("/?")[0]
        assert asyncio.run(_ws_opens(ws, trusting, origin))
        assert not asyncio.run(_ws_opens(ws, trusting, origin.replace("https", "http")))
        assert not asyncio.run(_ws_opens(ws, trusting, "https://evil.example"))
    finally:
        shell.web.stop()
    # a second console keeps the certificate (the person checks it once)
    again = _shell(**config, cert_dir=str(certs))
    again.web.start()
    try:
        assert again.web.cert is not None and again.web.cert.fingerprint == printed
        assert again.web.token != shell.web.token
    finally:
        again.web.stop()


def test_beyond_loopback_is_https_and_loopback_plain_http(tmp_path: Path) -> None:
    """The wildcard address: HTTPS, answering under the machine's name and addresses
    (here reached on 127.0.0.1); loopback stays HTTP and needs no certificate."""
    shell = _shell(host="0.0.0.0", cert_dir=str(tmp_path))
    shell.web.start()
    try:
        url = shell.web.url
        assert url.startswith(f"https://{socket.gethostname()}:")
        assert "certificate SHA-256 " in shell.web.announcement("supervisor")
        local = url.replace(socket.gethostname(), "127.0.0.1", 1)
        assert asyncio.run(_get(local, False))[0] == 200
    finally:
        shell.web.stop()
    plain = _shell(cert_dir=str(tmp_path / "unused"))
    plain.web.start()
    try:
        assert plain.web.url.startswith("http://127.0.0.1:") and plain.web.cert is None
        assert "certificate" not in plain.web.announcement("supervisor")
        assert not (tmp_path / "unused").exists()
    finally:
        plain.web.stop()
