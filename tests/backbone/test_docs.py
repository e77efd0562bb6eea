from __future__ import annotations

from pathlib import Path

from bus_schema.catalogue import render


def test_event_catalogue_is_current() -> None:
    doc = Path(__file__).resolve().parents[2] / "docs" / "events.md"
    assert doc.read_text() == render(), "run: python -m bus_schema.catalogue > docs/events.md"
