from __future__ import annotations

import io

from rich.console import Console
from rich.table import Table

from coordinator.cli.tables import print_table

CELLS = ["coordinator", "slam-coordinator", "488", "828", "19", "0", "0.070", "1.978"]


def _table() -> Table:
    t = Table(title="replay --verify")
    for col in ("agent", "kind", "inputs fed", "outputs compared", "checkpoints",
                "divergences", "replay CPU s", "recorded CPU s"):
        t.add_column(col)
    t.add_row(*CELLS)
    return t


def test_a_table_written_to_a_file_is_not_cut_to_80_columns() -> None:
    cut = io.StringIO()
    Console(file=cut, width=80).print(_table())
    assert "…" in cut.getvalue()  # what rich does by itself off a terminal
    whole = io.StringIO()
    print_table(_table(), Console(file=whole, width=80))
    text = whole.getvalue()
    assert "…" not in text
    assert all(cell in text for cell in CELLS) and "outputs compared" in text
