"""Printing rich tables so that they stay readable when the output is a file or a pipe.

Rich lays a table out for 80 columns when stdout is not a terminal and then cuts the
cells to fit ("coordi…", "100…"), which makes a report written to a file or read by a
script useless. Off a terminal the table is printed at its natural width instead; on a
terminal it is left to fit the window.
"""

from __future__ import annotations

from rich.console import Console
from rich.measure import Measurement
from rich.table import Table


def print_table(table: Table, console: Console | None = None) -> None:
    console = console or Console()
    if not console.is_terminal:
        natural = Measurement.get(console, console.options.update(width=10_000), table).maximum
        if natural > console.width:
            console = Console(file=console.file, width=natural, no_color=console.no_color,
                              force_terminal=False)
    console.print(table)
