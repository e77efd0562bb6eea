"""A session across hosts: a `jisa router` in one network namespace, the launcher with
the coordinator, the recorder and one puzzle agent in a second, the other puzzle agent
and the supervisor in a third (`--place`), every link TLS with mutual authentication.
The result equals the single-host run of the same seed; a process without a
certificate cannot connect."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from coordinator.session.inprocess import run_in_process
from coordinator.session.processes import Child, cli_command, stop_all
from recorder.reader import read_envelopes
from recorder.replay import output_digests, verify

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [
    pytest.mark.integration,
    pytest.mark.skipif(os.geteuid() != 0 or shutil.which("ip") is None
                       or shutil.which("openssl") is None,
                       reason="network namespaces need root, iproute2 and openssl"),
]
NET = "10.213"
PORT = 7447


def _sh(*cmd: str) -> None:
    subprocess.run(cmd, check=True, capture_output=True, timeout=30)


@pytest.fixture
def hosts() -> Iterator[dict[str, str]]:
    """Three namespaces: r (the router, 10.213.1.1 and 10.213.2.1) linked by veth pairs
    to a (10.213.1.2) and b (10.213.2.2), whose default routes go through r."""
    tag = f"j{os.getpid() % 100000}"
    ns = {h: f"{tag}{h}" for h in ("r", "a", "b")}
    for name in ns.values():
        _sh("ip", "netns", "add", name)
    try:
        for i, h in ((1, "a"), (2, "b")):
            left, right = f"{tag}r{h}", f"{tag}{h}r"
            _sh("ip", "link", "add", left, "type", "veth", "peer", "name", right)
            _sh("ip", "link", "set", left, "netns", ns["r"])
            _sh("ip", "link", "set", right, "netns", ns[h])
            _sh("ip", "-n", ns["r"], "addr", "add", f"{NET}.{i}.1/24", "dev", left)
            _sh("ip", "-n", ns[h], "addr", "add", f"{NET}.{i}.2/24", "dev", right)
            _sh("ip", "-n", ns["r"], "link", "set", left, "up")
            _sh("ip", "-n", ns[h], "link", "set", right, "up")
            _sh("ip", "-n", ns[h], "route", "add", "default", "via", f"{NET}.{i}.1")
        for name in ns.values():
            _sh("ip", "-n", name, "link", "set", "lo", "up")
        yield ns
    finally:
        for name in ns.values():
            subprocess.run(["ip", "netns", "del", name], capture_output=True, timeout=30)


def _certificates(d: Path) -> None:
    """A session authority and, signed by it, the router's certificate (naming both of
    its addresses) and one for the hosts."""
    def run(*args: str) -> None:
        subprocess.run(["openssl", *args], check=True, capture_output=True, timeout=60)

    run("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", str(d / "ca.key"),
        "-out", str(d / "ca.pem"), "-days", "1", "-subj", "/CN=jisa session authority")
    for name in ("router", "host"):
        run("req", "-newkey", "rsa:2048", "-nodes", "-keyout", str(d / f"{name}.key"),
            "-out", str(d / f"{name}.csr"), "-subj", f"/CN={name}")
        (d / f"{name}.ext").write_text(
            f"subjectAltName=IP:{NET}.1.1,IP:{NET}.2.1,DNS:localhost\n")
        run("x509", "-req", "-in", str(d / f"{name}.csr"), "-CA", str(d / "ca.pem"),
            "-CAkey", str(d / "ca.key"), "-CAcreateserial", "-out", str(d / f"{name}.pem"),
            "-days", "1", "-extfile", str(d / f"{name}.ext"))
    tls = {"root_ca_certificate": str(d / "ca.pem"), "enable_mtls": True}
    (d / "router.json5").write_text(json.dumps({"transport": {"link": {"tls": {
        **tls, "listen_private_key": str(d / "router.key"),
        "listen_certificate": str(d / "router.pem")}}}}))
    (d / "host.json5").write_text(json.dumps({"transport": {"link": {"tls": {
        **tls, "connect_private_key": str(d / "host.key"),
        "connect_certificate": str(d / "host.pem")}}}}))
    (d / "stranger.json5").write_text(json.dumps({"transport": {"link": {"tls": {
        "root_ca_certificate": str(d / "ca.pem")}}}}))


LAUNCH = """
import json, sys
from pathlib import Path
from rich.console import Console
from coordinator.session.launcher import Launcher
from coordinator.session.puzzle_scenarios import puzzle_scenario
from tests.jisa_puzzle.helpers import SMALL
sc = puzzle_scenario("jisa", SMALL, agent={"sc_policy": "entropy", "sc_threshold": 3.0},
                     supervisor={"sa_interval_s": 1.0})
place = json.loads(sys.argv[3])
r = Launcher(sc, 3, Path(sys.argv[1]), "multihost", router=sys.argv[2],
             zenoh_config=Path(sys.argv[4]), placement=place,
             console=Console(quiet=True)).run()
sys.exit(0 if r.ok else 1)
"""


def test_a_session_across_three_hosts_over_tls_equals_the_single_host_run(
        tmp_path: Path, hosts: dict[str, str]) -> None:
    from coordinator.session.puzzle_scenarios import puzzle_scenario
    from tests.jisa_puzzle.helpers import SMALL

    _certificates(tmp_path)
    env = {"PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    router = Child("router", ["ip", "netns", "exec", hosts["r"], *cli_command(
        "router", "--listen", f"tls/{NET}.1.1:{PORT}", "--listen", f"tls/{NET}.2.1:{PORT}",
        "--zenoh-config", str(tmp_path / "router.json5"))], tmp_path / "router.log", env=env)
    router.start()
    try:
        _wait_listening(hosts["a"], f"{NET}.1.1", PORT, router)
        # A process without a certificate of the session's authority is refused.
        stranger = subprocess.run(
            ["ip", "netns", "exec", hosts["b"], *cli_command(
                "agent", "echo", "--id", "intruder", "--session", "multihost",
                "--mode", "client", "--connect", f"tls/{NET}.2.1:{PORT}",
                "--zenoh-config", str(tmp_path / "stranger.json5"))],
            capture_output=True, text=True, timeout=60, env={**os.environ, **env})
        assert stranger.returncode != 0
        assert "Traceback" not in stranger.stderr
        (tmp_path / "launch.py").write_text(LAUNCH)
        in_b = ["ip", "netns", "exec", hosts["b"]]
        seen_in_b: set[str] = set()
        watching = threading.Event()

        def watch_b() -> None:  # which of the session's processes run in host b
            while not watching.is_set():
                pids = subprocess.run(["ip", "netns", "pids", hosts["b"]],
                                      capture_output=True, text=True).stdout.split()
                for pid in pids:
                    with contextlib.suppress(OSError):
                        args = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
                        if b"--id" in args:
                            seen_in_b.add(args[args.index(b"--id") + 1].decode())
                time.sleep(0.2)

        threading.Thread(target=watch_b, daemon=True).start()
        res = subprocess.run(
            ["ip", "netns", "exec", hosts["a"], sys.executable, str(tmp_path / "launch.py"),
             str(tmp_path / "run"), f"tls/{NET}.1.1:{PORT}",
             json.dumps({"puzzle2": in_b, "supervisor": in_b}), str(tmp_path / "host.json5")],
            capture_output=True, text=True, timeout=600, cwd=ROOT, env={**os.environ, **env})
        watching.set()
        summary = json.loads((tmp_path / "run" / "summary.json").read_text())
        assert res.returncode == 0, (summary["reason"], res.stderr[-2000:])
    finally:
        stop_all([router])
    assert seen_in_b == {"puzzle2", "supervisor"}
    sc = puzzle_scenario("jisa", SMALL, agent={"sc_policy": "entropy", "sc_threshold": 3.0},
                         supervisor={"sa_interval_s": 1.0})
    single = run_in_process(sc, 3)
    events = read_envelopes(tmp_path / "run" / "session.mcap")
    assert output_digests(events) == output_digests(single.events)
    assert summary["puzzle"]["solved"] == 2 and summary["recorder"]["gaps"] == 0
    assert verify(tmp_path / "run" / "session.mcap").ok


def _wait_listening(ns: str, host: str, port: int, router: Child) -> None:
    deadline = time.monotonic() + 30
    probe = f"import socket; socket.create_connection(('{host}', {port}), 1).close()"
    while time.monotonic() < deadline:
        if router.poll() is not None:
            raise AssertionError(f"the router died: {router.describe_death()}")
        if subprocess.run(["ip", "netns", "exec", ns, sys.executable, "-c", probe],
                          capture_output=True, timeout=10).returncode == 0:
            return
        time.sleep(0.1)
    raise AssertionError(f"nothing listens on {host}:{port} (seen from {ns})")
