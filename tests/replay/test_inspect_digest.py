from __future__ import annotations

import numpy as np

from bus_schema import Envelope
from bus_schema.events import Intervention
from bus_schema.interventions import HeadsetMapper, SetCells
from recorder.inspect import digest_session


def test_an_intervention_routed_on_by_the_coordinator_is_counted_once() -> None:
    """The supervisor's intervention and the coordinator's routing of it to the target
    carry one id: `jisa inspect` counts the decision, as summary.json does."""
    on = Intervention("supervisor-iv1", "arhmd", HeadsetMapper(on=True), "supervisor")
    set_cells = SetCells(cells=np.zeros((1, 2), dtype=np.int32), occupied=True)
    cells = Intervention("supervisor-iv2", "coordinator", set_cells, "supervisor")
    events = [Envelope("s", "supervisor", 0, 1, on), Envelope("s", "coordinator", 0, 2, on),
              Envelope("s", "supervisor", 1, 3, cells)]
    d = digest_session(events)
    assert d.interventions == {"headset.mapper": 1, "map.set_cells": 1}
    assert d.events_by_kind["intervention"] == 3
