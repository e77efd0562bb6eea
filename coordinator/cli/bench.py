"""`jisa bench bus`: the backbone benchmark (and its hidden publisher processes)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from coordinator.cli.common import (
    Connect,
    bus_config,
    fail,
    output_dir,
    output_file,
)


def bench_bus(
    events: Annotated[int, typer.Option(help="Events to publish in total.")] = 100_000,
    publishers: Annotated[int, typer.Option(help="Publisher processes.")] = 3,
    size: Annotated[int, typer.Option(help="Approximate bytes per event.")] = 200,
    rtt_samples: Annotated[int, typer.Option(help="help.request round trips to time.")] = 500,
    json_out: Annotated[Path | None, typer.Option("--json", help="Write the figures here.")
                        ] = None,
    out: Annotated[Path | None, typer.Option("-o", "--out", help="Directory for the MCAP "
                                             "(default a runs/ folder).")] = None,
) -> None:
    """Throughput and round trip of the bus with P publisher processes, the recorder and
    an echo responder, each its own process."""
    from coordinator.session.bench_bus import print_table, run_bench

    if events < 1 or publishers < 1 or size < 16 or rtt_samples < 0:
        raise fail("need --events >= 1, --publishers >= 1, --size >= 16, --rtt-samples >= 0")
    if json_out is not None:
        output_file(json_out, "--json")
    if out is not None:
        output_dir(out, "--out")
    result = run_bench(events, publishers, size, rtt_samples, out)
    print_table(result)
    if json_out:
        json_out.write_text(json.dumps(result, indent=2))


def bench_publisher(
    session: Annotated[str, typer.Option()],
    id: Annotated[str, typer.Option("--id")],
    events: Annotated[int, typer.Option()],
    size: Annotated[int, typer.Option()],
    connect: Connect = None,
) -> None:
    """(internal) One publisher process of `jisa bench bus`."""
    from coordinator.session.bench_bus import publisher_main

    publisher_main(session, id, events, size, bus_config("peer", connect, None))
