"""What every command shares: one way to fail (a one-line `error:` on stderr, exit 2
before any long work), the checks on endpoints, session ids, recordings and output
paths, and the Zenoh options."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from coordinator.cli.paths import unwritable, virtual_fs

if TYPE_CHECKING:
    from agents.runtime.bus import BusConfig

Connect = Annotated[
    list[str] | None,
    typer.Option("--connect", help="Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 "
                 "(repeatable)."),
]

Listen = Annotated[
    list[str] | None,
    typer.Option("--listen", help="Zenoh endpoint to listen on (default tcp/127.0.0.1:0, "
                 "an OS-chosen loopback port)."),
]

Mode = Annotated[str, typer.Option("--mode", help="Zenoh mode: peer (default) or client "
                                   "(to reach a router).")]

ZenohConfig = Annotated[
    Path | None,
    typer.Option("--zenoh-config", envvar="ZENOH_CONFIG",
                 help="A Zenoh configuration file (JSON5), e.g. with TLS, "
                 "transport/auth/usrpwd or access_control; --mode, --connect and --listen "
                 "are written over it."),
]


def fail(message: str, code: int = 2) -> typer.Exit:
    typer.secho(f"error: {message}", fg=typer.colors.RED, err=True)
    return typer.Exit(code)


def check_endpoints(endpoints: list[str] | None, flag: str) -> list[str]:
    """Zenoh endpoints look like tcp/HOST:PORT; zenoh's own message for anything else is
    a Rust traceback."""
    import re

    for ep in endpoints or ():
        if not re.fullmatch(r"[a-z][a-z0-9-]*/[^\s/].*", ep):
            raise fail(f"{flag} {ep!r} is not a Zenoh endpoint: write PROTOCOL/ADDRESS, "
                        "e.g. tcp/127.0.0.1:7447")
    return list(endpoints or ())


def session_id_option(session: str, flag: str = "--session") -> str:
    from agents.runtime.envelope_names import validate_session_id

    try:
        validate_session_id(session)
    except ValueError as exc:
        raise fail(f"{flag}: {exc}") from None
    return session


def bus_config(mode: str, connect: list[str] | None, listen: list[str] | None,
               zenoh_config: Path | None = None, *, router: bool = False) -> Any:
    """The bus settings of a command. `zenoh_config` (else the ZENOH_CONFIG environment
    variable) names a user's Zenoh file; a child of `jisa launch` also gets its
    credentials overlay (see `agents.runtime.bus.CREDENTIALS_ENV`). A file that Zenoh
    cannot read fails here, in one line. `router`: the settings of `jisa router` (mode
    router, listening only)."""
    import os

    import zenoh

    from agents.runtime.bus import CREDENTIALS_ENV, BusConfig
    from agents.runtime.bus import zenoh_config as build

    check_endpoints(connect, "--connect")
    check_endpoints(listen, "--listen")
    if router:
        mode = "router"
    elif mode not in ("peer", "client"):
        raise fail(f"--mode must be peer or client, not {mode!r}")
    if mode == "client" and not connect:
        raise fail("--mode client needs --connect ENDPOINT (a router)")
    if zenoh_config is None and os.environ.get("ZENOH_CONFIG"):
        zenoh_config = Path(os.environ["ZENOH_CONFIG"])
    if zenoh_config is not None and not zenoh_config.is_file():
        raise fail(f"--zenoh-config {zenoh_config}: no such file")
    creds = os.environ.get(CREDENTIALS_ENV)
    cfg = BusConfig(mode=mode, listen=tuple(listen or ("tcp/127.0.0.1:0",)),  # type: ignore[arg-type]
                    connect=tuple(connect or ()),
                    config_file=None if zenoh_config is None else str(zenoh_config),
                    overlays=(creds,) if creds else ())
    try:
        build(cfg)
    except (zenoh.ZError, OSError, ValueError) as exc:
        where = f"--zenoh-config {zenoh_config}" if zenoh_config is not None else "the bus"
        reason = str(exc).split(" at /")[0]  # zenoh appends the Rust source location
        raise fail(f"{where}: {reason}") from None
    return cfg


def bus_failure(exc: Exception, cfg: BusConfig) -> typer.Exit:
    """The one line for a bus that would not open (no router there, a TLS handshake
    refused, ...), naming where it tried."""
    where = ", ".join(cfg.connect or cfg.listen)
    reason = str(exc).split(" at /")[0]  # zenoh appends the Rust source location
    return fail(f"cannot open the bus at {where}: {reason}")


def recording_file(path: Path, *, note_truncation: bool = True) -> None:
    """A recording given on the command line must be an MCAP file; one that its recorder
    did not finish is read up to its last complete chunk, and the user is told so."""
    from recorder.reader import MAGIC

    if path.is_dir():
        raise fail(f"{path} is a directory, not a recording (give its session.mcap)")
    if not path.is_file():
        raise fail(f"{path}: no such file")
    try:
        with open(path, "rb") as f:
            head = f.read(len(MAGIC))
            f.seek(max(0, path.stat().st_size - len(MAGIC)))
            tail = f.read(len(MAGIC))
    except OSError as exc:
        raise fail(f"cannot read {path}: {exc.strerror}") from None
    if head != MAGIC:
        raise fail(f"{path} is not an MCAP recording" + ("" if head else " (it is empty)"))
    if note_truncation and (tail != MAGIC or path.stat().st_size < 2 * len(MAGIC)):
        typer.secho(f"note: {path} ends early (its recorder did not finish it); reading up to "
                    f"its last complete chunk. `jisa recover {path} -o FIXED.mcap` writes a "
                    "complete copy.", fg=typer.colors.YELLOW, err=True)


def unreadable(recording: Path, exc: Exception) -> typer.Exit:
    return fail(f"{recording}: an event cannot be read (not a jisa recording, or a damaged "
                 f"one): {exc}")


def output_file(path: Path, flag: str, make_parent: bool = False) -> None:
    """Fail before the work, not after it, when an output file cannot be written
    (``make_parent``: the command creates the file's directory itself). An existing
    device (/dev/null, /dev/stdout) is accepted; a new file on a virtual file system
    (/proc, /sys) is not."""
    if not path.exists() and not path.is_symlink():
        virtual = virtual_fs(path)
        if virtual is not None:
            raise fail(f"{flag} {path}: cannot write there: {virtual}")
    reason = unwritable(path, flag, make_parent)
    if reason is not None:
        raise fail(reason)


def output_dir(path: Path, flag: str) -> None:
    """Create an output directory up front, with a one-line error if it cannot be."""
    import stat

    try:
        mode = path.stat().st_mode
    except OSError:
        mode = None
    if mode is not None and not stat.S_ISDIR(mode) and not stat.S_ISREG(mode):
        raise fail(f"{flag} {path}: cannot write there: it is a device or a special file, "
                   "not a directory")
    if mode is not None and not stat.S_ISDIR(mode):
        raise fail(f"{flag} {path} exists and is not a directory")
    virtual = virtual_fs(path)
    if virtual is not None:
        raise fail(f"{flag} {path}: cannot write there: {virtual}")
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / ".jisa-write-probe"
        probe.touch()
        probe.unlink()
    except OSError as exc:
        raise fail(f"{flag} {path}: cannot write there: {exc.strerror}") from None


def write_json(path: Path, payload: Any, indent: int = 2, sort_keys: bool = True) -> None:
    """Write `payload` as indented JSON, creating the directory; a one-line error if it
    cannot be written."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(payload, indent=indent, sort_keys=sort_keys) + "\n")
    except OSError as exc:
        raise fail(f"cannot write {path}: {exc.strerror}") from None


Cluster = Annotated[str, typer.Option(
    "--cluster", help="where the grid's cells run: local (this process, one after another) "
    "or ray (Ray tasks on the cluster at $RAY_ADDRESS, else on a local Ray started for the "
    "run; pip install 'jisa[cluster]'); the figures are the same, in the same order")]


def check_cluster(cluster: str) -> None:
    """`--cluster` refused in one line before any work (unknown, or Ray not installed)."""
    from coordinator.session.sweep import ClusterUnavailable
    from coordinator.session.sweep import check_cluster as check

    try:
        check(cluster)
    except ClusterUnavailable as exc:
        raise fail(str(exc)) from None


def sweep_failed(exc: Exception) -> typer.Exit:
    """A sweep that could not reach its cluster, or whose cells failed on their workers
    (each with its error): exit 1."""
    return fail(str(exc), 1)
