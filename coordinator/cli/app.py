"""The `jisa` command line: the entry module. It only assembles the commands, which live
one concern a module beside it (`session`, `recording`, `bench`, `puzzle`, `slam`) and
are thin: decode the arguments, check them, hand over to a session or library
function, turn the result into output and an exit code. No module imports this one.
"""

from __future__ import annotations

import sys
from typing import Annotated

import typer

from coordinator.cli import bench, export, puzzle, recording, session, slam

app = typer.Typer(
    name="jisa",
    help="Joint-Initiative Supervised Autonomy: launch multi-agent sessions on a Zenoh bus, "
    "record them to MCAP, replay and inspect them.",
    no_args_is_help=True,
    add_completion=True,  # --install-completion / --show-completion for the user's shell
    pretty_exceptions_enable=False,
    rich_markup_mode="markdown",  # docstrings flow as paragraphs
)
bench_app = typer.Typer(help="Benchmarks: print a table and write JSON.", no_args_is_help=True,
                        rich_markup_mode="markdown")
app.add_typer(bench_app, name="bench")
app.add_typer(puzzle.app, name="puzzle", help="Jigsaw-puzzle solver (autonomous).")
app.add_typer(slam.app, name="slam", help="Grid SLAM (RBPF) on logs and simulated worlds.")
bench_app.command("puzzle")(puzzle.bench)
bench_app.command("slam")(slam.bench)
bench_app.command("bus")(bench.bench_bus)

for command in (session.launch, session.agent, session.console, session.record,
                recording.recover, session.router, recording.replay, recording.inspect,
                recording.view, recording.info, export.export):
    app.command()(command)
app.command("bench-publisher", hidden=True)(bench.bench_publisher)


def _version(value: bool) -> None:
    if value:
        from importlib import metadata

        from agents.runtime.version import code_version

        try:
            version = metadata.version("jisa")
        except metadata.PackageNotFoundError:
            version = "unknown (not installed)"
        typer.echo(f"jisa {version} (code {code_version()})")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[bool, typer.Option(
        "--version", callback=_version, is_eager=True,
        help="Print the version (and the hash of the code that agent.hello records) and "
        "exit.")] = False,
) -> None:
    """Joint-Initiative Supervised Autonomy: launch multi-agent sessions on a Zenoh bus,
    record them to MCAP, replay and inspect them."""


def main() -> None:
    try:
        app()
    except KeyboardInterrupt:
        sys.exit(130)


if __name__ == "__main__":
    main()
