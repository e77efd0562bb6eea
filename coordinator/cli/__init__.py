"""Entrypoints: the `jisa` command line (`app` assembles it; run as
`python -m coordinator.cli.app`). The top layer: it may import every other package, and
nothing imports it."""
