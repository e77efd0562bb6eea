"""The `jisa` command line: a thin shell that parses arguments and calls the packages.

Every sub-command keeps its heavy imports (numpy, zenoh, rerun) inside its function so
that `jisa --help` stays fast.
"""

from __future__ import annotations

import typer

from agents.puzzle import cli as puzzle_cli
from agents.robot import cli as slam_cli

app = typer.Typer(
    name="jisa",
    help="Joint-Initiative Supervised Autonomy: launch multi-agent sessions on a Zenoh bus, "
    "record them to MCAP, replay and inspect them.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
bench_app = typer.Typer(help="Benchmarks: print a table and write JSON.", no_args_is_help=True)
app.add_typer(bench_app, name="bench")
app.add_typer(puzzle_cli.app, name="puzzle")
app.add_typer(slam_cli.app, name="slam")
bench_app.command("puzzle")(puzzle_cli.bench)
bench_app.command("slam")(slam_cli.bench)


def main() -> None:
    app()


if __name__ == "__main__":
    main()
