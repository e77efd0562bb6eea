"""The simulated supervisor's review of the whole assembly when asked for the trim frame,
and how it takes the arrays of an offer (by reference) from the agent's own request."""

from __future__ import annotations

import numpy as np

from agents.puzzle.pieces import make_puzzle
from agents.supervisor.sim import SimSupervisor, SimSupervisorState
from bus_schema import Envelope, Event
from bus_schema.events import (
    Error,
    HelpRequest,
    HelpResponse,
    Intervention,
    TimerFired,
    TimerSet,
    offer_of,
)
from bus_schema.interventions import DeletePieces
from bus_schema.puzzle import PuzzleTask, PuzzleTruth

from .test_judge import _image, _true_layout


def _supervisor(**config: object) -> tuple[SimSupervisor, SimSupervisorState, np.ndarray]:
    pz = make_puzzle(_image(), 4, seed=1)
    pieces = np.clip(pz.pieces, 0, 255).astype(np.uint8)
    sup = SimSupervisor()
    state = sup.init("supervisor", {"no_response_p": 0.0, **config}, 0)
    for body in (PuzzleTask("puzzle1", "x", pz.rows, pz.cols, pieces),
                 PuzzleTruth("puzzle1", pz.rows, pz.cols, pz.origin, pz.turns)):
        state, _ = sup.step(state, Envelope("s", "launcher", 1, 0, body))
    layout = _true_layout(state.truths["puzzle1"], 0, shift=(0, 0))
    return sup, state, layout


def _trim_request(layout: np.ndarray) -> HelpRequest:
    return HelpRequest(
        request_id="puzzle1-7", requester="puzzle1", task="trim_approval", sc_metric="none",
        sc_value=0.0, sc_threshold=0.0, no_response_strategy="timeout_default",
        timeout_ns=10**10, blocking=True, default_decision="approve",
        payload={"frame": {"y": 0, "x": 0, "height": 4, "width": 6, "turns": 0},
                 "rows": 4, "cols": 6, "cluster": int(layout[0, 0])},
        arrays={"layout": layout.astype(np.int32)})


def _offer(sup: SimSupervisor, state: SimSupervisorState, layout: np.ndarray) -> list[Event]:
    """The agent's request, then the coordinator's offer of it (by reference)."""
    req = _trim_request(layout)
    _, out = sup.step(state, Envelope("s", "puzzle1", 0, 5, req))
    assert not out
    _, out = sup.step(state, Envelope("s", "coordinator", 2, 10, offer_of(req)))
    return list(out)


def test_misplaced_pieces_inside_the_image_are_deleted_before_the_frame_is_answered() -> None:
    sup, state, layout = _supervisor()
    # Swap two distinct pieces inside the image: both are misplaced.
    a, b = 10, 15
    swapped = layout.copy()
    swapped[[a, b], 1:3] = layout[[b, a], 1:3]
    out = _offer(sup, state, swapped)
    [iv] = [o for o in out if isinstance(o, Intervention)]
    assert isinstance(iv.body, DeletePieces) and iv.target == "puzzle1"
    assert sorted(iv.body.pieces) == sorted([a, b])
    assert any(isinstance(o, TimerSet) for o in out)  # and the frame is still answered
    assert state.sa_done["puzzle1"] == 1


def test_nothing_to_delete_when_the_misplaced_piece_lies_outside_the_image() -> None:
    sup, state, layout = _supervisor()
    moved = layout.copy()
    moved[3, 1] = -1  # above the image: trimmed and refilled anyway
    assert not [o for o in _offer(sup, state, moved) if isinstance(o, Intervention)]
    sup, state, layout = _supervisor(sa_review=False)
    swapped = layout.copy()
    swapped[[10, 15], 1:3] = layout[[15, 10], 1:3]
    assert not [o for o in _offer(sup, state, swapped) if isinstance(o, Intervention)]


def test_the_offer_is_judged_from_the_agents_own_request() -> None:
    sup, state, layout = _supervisor(sa_review=False)
    offer = offer_of(_trim_request(layout))
    assert not offer.arrays and not offer.payload
    out = _offer(sup, state, layout)
    [timer] = [o for o in out if isinstance(o, TimerSet)]
    assert not state.originals  # offered once: the original is dropped
    _, out = sup.step(state, Envelope("s", "supervisor", 0, 20,
                                      TimerFired(timer.timer_id, timer.due_ns, "answer")))
    [resp] = out
    assert isinstance(resp, HelpResponse) and resp.decision == "approve"  # the true frame


def test_an_offer_without_its_original_is_rejected_with_an_error() -> None:
    sup, state, layout = _supervisor()
    before = sup.digest(state)
    _, out = sup.step(state, Envelope("s", "coordinator", 2, 10,
                                      offer_of(_trim_request(layout))))
    [err] = out
    assert isinstance(err, Error) and err.error_type == "MissingOriginal"
    assert err.rejected_id == ("coordinator", 2) and "puzzle1-7" in err.reason
    assert not state.planned and state.counts["missing_original"] == 1
    assert sup.digest(state) != before  # counted, nothing else
    # The original from someone else than its requester is not taken for it.
    req = _trim_request(layout)
    state, _ = sup.step(state, Envelope("s", "puzzle2", 0, 11, req))
    _, out = sup.step(state, Envelope("s", "coordinator", 3, 12, offer_of(req)))
    assert [type(o) for o in out] == [Error]
