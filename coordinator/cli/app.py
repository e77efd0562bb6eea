"""The `jisa` command line: the entry module. It only assembles the commands, which live
one concern a module beside it (`session`, `recording`, `bench`, `puzzle`, `slam`) and
are thin: decode the arguments, check them, hand over to a session or library
function, turn the result into output and an exit code. No module imports this one.
"""

from __future__ import annotations

import sys
from typing import Annotated, Any

import typer
from typer.core import TyperGroup

from coordinator.cli import bench, export, puzzle, recording, session, slam

_VERBOSITY = "jisa.verbosity"
"""Where the -v/-q counts of a command line add up (the contexts of a command line share
their `meta`, so `jisa -v launch -v` counts two)."""


def _on_verbosity(ctx: typer.Context, param: typer.CallbackParam, value: int) -> None:
    """Set the diagnostics' level as soon as the option is parsed, before the command
    runs; with neither option anywhere, the level is the environment's (a child of the
    launcher inherits the launcher's)."""
    from agents.runtime.logs import configure, level_of

    counts = ctx.meta.setdefault(_VERBOSITY, {"verbose": 0, "quiet": 0})
    counts[str(param.name)] += value
    names = []
    at: Any = ctx
    while at is not None and at.parent is not None:
        names.append(at.info_name or "")
        at = at.parent
    given = counts["verbose"] or counts["quiet"]
    configure(level_of(counts["verbose"], counts["quiet"]) if given else None,
              process="-".join(reversed(names)) or "jisa")


def _verbosity(
    verbose: Annotated[int, typer.Option(
        "-v", "--verbose", count=True, expose_value=False, callback=_on_verbosity,
        show_default=False,
        help="More diagnostics on stderr (-v: debug; zenoh's own log: RUST_LOG=debug).")
    ] = 0,
    quiet: Annotated[int, typer.Option(
        "-q", "--quiet", count=True, expose_value=False, callback=_on_verbosity,
        show_default=False,
        help="Fewer diagnostics on stderr (-q: warnings and errors, -qq: errors).")] = 0,
) -> None:
    """Never run: the options' declaration, built by typer as for any command."""


def _verbosity_options() -> list[Any]:
    template = typer.Typer(add_completion=False)
    template.command()(_verbosity)
    return list(typer.main.get_command(template).params)


def _with_verbosity(command: Any, options: list[Any]) -> None:
    """Give `command` and every command under it -v/-q, once."""
    if not any(p.name == "verbose" for p in command.params):
        command.params.extend(options)
    for sub in getattr(command, "commands", {}).values():
        _with_verbosity(sub, options)


class _JisaGroup(TyperGroup):
    """The `jisa` command: every command under it, nested ones too, takes -v/-q
    (diagnostics through `logging`; the commands' own output is unchanged)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        _with_verbosity(self, _verbosity_options())


app = typer.Typer(
    name="jisa",
    cls=_JisaGroup,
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
