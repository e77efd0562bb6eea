"""A supervisor's answer profile carried across sessions (`jisa launch --profile FILE`):
handed to the agents that learn from answers as part of their config (so
`agent.hello` records it and replay rebuilds them with it), and written back after the
session, updated with every answer the recording holds (`recorder.profile_fold`)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from agents.interaction.profile import AnswerProfile, ProfileError
from bus_schema.tasks import MERGE_APPROVAL, POSE_ESTIMATION, TRIM_APPROVAL
from coordinator.session.plan import Scenario
from recorder.profile_fold import learned_profile
from recorder.reader import read_envelopes

#: Agent kinds that learn from the supervisor's answers, and the tasks each learns from
#: (a robot's map-area requests teach it nothing).
LEARNED_TASKS: dict[str, frozenset[str]] = {
    "puzzle": frozenset({MERGE_APPROVAL, TRIM_APPROVAL}),
    "robot": frozenset({POSE_ESTIMATION})}
LEARNING_KINDS = frozenset(LEARNED_TASKS)


def start_profile(path: Path) -> AnswerProfile:
    """The profile in `path`, or a new one named after the file when there is none
    yet; `ProfileError` for a file that cannot be used."""
    if not path.exists():
        return AnswerProfile(supervisor=path.stem or "supervisor")
    return read_profile(path)


def with_profile(sc: Scenario, profile: AnswerProfile) -> Scenario:
    """`sc` with `profile` as the starting profile of every agent that learns."""
    agents = tuple(
        dataclasses.replace(a, config={**a.config, "profile": profile.to_json(),
                                       "learn_from_answers": True})
        if a.kind in LEARNING_KINDS else a for a in sc.agents)
    return dataclasses.replace(sc, agents=agents)


def write_learned(recording: Path, start: AnswerProfile, path: Path) -> AnswerProfile:
    """Fold the recording's answers into `start` and write the result to `path`."""
    learned = learned_profile(read_envelopes(recording), start, LEARNED_TASKS)
    write_profile(path, learned)
    return learned


def read_profile(path: Path) -> AnswerProfile:
    """The profile in `path`; `ProfileError` with one line for any problem."""
    try:
        text = path.read_text()
    except OSError as exc:
        raise ProfileError(f"{path}: cannot read it ({exc.strerror})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ProfileError(f"{path}: not JSON ({exc.msg}, line {exc.lineno})") from None
    try:
        return AnswerProfile.from_json(data)
    except ProfileError as exc:
        raise ProfileError(f"{path}: {exc}") from None


def write_profile(path: Path, profile: AnswerProfile) -> None:
    """Write atomically: a crash leaves the old file or the new one, never half."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(profile.to_json(), indent=1, sort_keys=True) + "\n")
    tmp.replace(path)
