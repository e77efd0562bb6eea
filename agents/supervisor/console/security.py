"""Who may use the console: the hosts it answers to, the origins its pages may come
from, its session token, and the self-signed certificate it serves HTTPS with when it
listens beyond loopback.

- **Host.** A request must name, in its `Host` header, a name the console answers to:
  the loopback names for a loopback-bound console; otherwise the address it is bound
  to, the machine's host names and the names given in the config (`hosts`), and for a
  wildcard address (`0.0.0.0`, `::`) every address of the machine. A web page whose
  own name resolves to the console's address (DNS rebinding) names itself, and is
  refused.
- **Origin.** When a request carries an `Origin` (browsers send it on every websocket
  upgrade), it must be one of the console's own origins: its scheme, one of the names
  above and its port. A page of another site in the person's browser cannot open the
  websocket, even knowing the URL.
- **Token.** Every request but the page's script and style sheet must carry the
  session's token (`?token=`); requests without an `Origin` (not from a browser page)
  need it like any other.
"""

from __future__ import annotations

import contextlib
import hashlib
import ipaddress
import os
import re
import shutil
import socket
import ssl
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlsplit

LOOPBACK_NAMES = frozenset({"127.0.0.1", "localhost", "::1"})
WILDCARD = frozenset({"", "0.0.0.0", "::"})
DEFAULT_PORT = {"http": 80, "https": 443}
CERT_DAYS = 825
RENEW_S = 7 * 24 * 3600
"""A stored certificate that expires within a week is replaced by a new one."""


def normal_name(name: str) -> str:
    """A host name or address as compared: lower case, no brackets, no trailing dot, no
    IPv6 zone."""
    name = name.strip().lower().removeprefix("[").removesuffix("]").rstrip(".")
    return name.split("%", 1)[0]


def is_loopback(host: str) -> bool:
    name = normal_name(host)
    if name in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(name).is_loopback
    except ValueError:
        return False


def machine_names() -> set[str]:
    """The machine's own host names."""
    names = {socket.gethostname()}
    with contextlib.suppress(OSError):
        names.add(socket.getfqdn())
    return {normal_name(n) for n in names if n}


def machine_addresses() -> set[str]:
    """Every address of the machine's interfaces (IPv4 and IPv6)."""
    import psutil

    out: set[str] = set()
    for addrs in psutil.net_if_addrs().values():
        for a in addrs:
            if a.family in (socket.AF_INET, socket.AF_INET6) and a.address:
                out.add(normal_name(a.address))
    return out


def served_names(host: str, extra: tuple[str, ...] = ()) -> frozenset[str]:
    """The names a console bound to `host` answers to (see the module's docstring)."""
    host = normal_name(host)
    if is_loopback(host):
        names = set(LOOPBACK_NAMES) | {host}
    elif host in WILDCARD:
        names = set(LOOPBACK_NAMES) | machine_names() | machine_addresses()
    else:
        names = {host} | machine_names()
    return frozenset(names | {normal_name(n) for n in extra if n.strip()})


def url_host(host: str) -> str:
    """The host for the console's URL: the bound address, or for a wildcard address the
    machine's name (any of its addresses works too)."""
    host = normal_name(host)
    if host in WILDCARD:
        host = socket.gethostname() or "localhost"
    return f"[{host}]" if ":" in host else host


@dataclass(frozen=True)
class Gate:
    """The console's own origins: `scheme://name:port` for each of `names`."""

    scheme: str
    port: int
    names: frozenset[str]

    def _same(self, name: str | None, port: int | None) -> bool:
        if name is None or normal_name(name) not in self.names:
            return False
        return (port if port is not None else DEFAULT_PORT.get(self.scheme)) == self.port

    def host_ok(self, host: str | None) -> bool:
        """Whether a `Host` header names this console."""
        if not host or "@" in host:
            return False
        try:
            parts = urlsplit("//" + host)
            return parts.netloc == host and self._same(parts.hostname, parts.port)
        except ValueError:
            return False

    def origin_ok(self, origin: str) -> bool:
        """Whether an `Origin` header is one of this console's own origins."""
        try:
            parts = urlsplit(origin)
            return (parts.scheme == self.scheme and "@" not in parts.netloc
                    and not parts.path.strip("/") and self._same(parts.hostname, parts.port))
        except ValueError:
            return False


# ------------------------------------------------------------------ the certificate


def default_cert_dir() -> Path:
    """Where the console keeps its certificates: the user's config directory."""
    base = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(base) / "jisa" / "console"


def fingerprint(cert_pem: bytes) -> str:
    """The certificate's SHA-256 fingerprint as browsers show it (AB:CD:...)."""
    der = ssl.PEM_cert_to_DER_cert(cert_pem.decode("ascii"))
    return ":".join(f"{b:02X}" for b in hashlib.sha256(der).digest())


@dataclass(frozen=True)
class Certificate:
    cert: Path
    key: Path
    fingerprint: str

    def context(self) -> ssl.SSLContext:
        ctx = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
        ctx.minimum_version = ssl.TLSVersion.TLSv1_2
        ctx.load_cert_chain(self.cert, self.key)
        return ctx


class CertificateError(RuntimeError):
    pass


def _openssl() -> str:
    exe = shutil.which("openssl")
    if exe is None:
        raise CertificateError("serving HTTPS needs the openssl command to make the "
                               "console's certificate, and there is none on PATH")
    return exe


def _still_valid(cert: Path) -> bool:
    done = subprocess.run([_openssl(), "x509", "-noout", "-checkend", str(RENEW_S),
                           "-in", str(cert)], capture_output=True, timeout=30, check=False)
    return done.returncode == 0


def _alt_names(names: frozenset[str]) -> str:
    out = []
    for n in sorted(names):
        try:
            ipaddress.ip_address(n)
            out.append(f"IP:{n}")
        except ValueError:
            if re.fullmatch(r"[a-z0-9]([a-z0-9.-]*[a-z0-9])?", n):
                out.append(f"DNS:{n}")
    return ",".join(out)


def certificate(cert_dir: Path, host: str, names: frozenset[str]) -> Certificate:
    """The console's self-signed certificate for `host` (EC P-256, the names it answers
    to as its subject alternative names), made on first use and kept in `cert_dir`
    (the key readable by its owner only); a stored one is used until a week before it
    expires."""
    tag = re.sub(r"[^a-z0-9.-]", "_", normal_name(host)) or "any"
    cert, key = cert_dir / f"console-{tag}.crt", cert_dir / f"console-{tag}.key"
    if not (cert.is_file() and key.is_file() and _still_valid(cert)):
        cert_dir.mkdir(parents=True, exist_ok=True, mode=0o700)
        with tempfile.TemporaryDirectory(dir=cert_dir) as tmp:  # created 0700
            new_cert, new_key = Path(tmp) / "c.crt", Path(tmp) / "c.key"
            cmd = [_openssl(), "req", "-x509", "-newkey", "ec", "-pkeyopt",
                   "ec_paramgen_curve:P-256", "-nodes", "-days", str(CERT_DAYS),
                   "-subj", "/CN=jisa supervisor console", "-keyout", str(new_key),
                   "-out", str(new_cert)]
            alt = _alt_names(names)
            if alt:
                cmd += ["-addext", f"subjectAltName={alt}"]
            done = subprocess.run(cmd, capture_output=True, text=True, timeout=60,
                                  check=False)
            if done.returncode != 0:
                last = (done.stderr.strip().splitlines() or ["no message"])[-1]
                raise CertificateError(f"openssl could not make the console's "
                                       f"certificate: {last}")
            new_key.chmod(0o600)
            os.replace(new_key, key)
            os.replace(new_cert, cert)
    return Certificate(cert, key, fingerprint(cert.read_bytes()))
