"""What an agent learns from a supervisor's answers (paper, conclusion: "the number of
help requests could be reduced if the robot has the learning-from-interaction
capability"), and the small per-supervisor profile file that carries it across
sessions.

Theory of operation. For each task the profile keeps, with exponential forgetting
(each answer of the task multiplies the old counts by `forget`, so the last few dozen
answers weigh most), three sums over the answered requests: `asked`, `changed` (the
answers that changed what the agent would have done alone: a declined merge, an edited
pose or frame) and `predicted` (the agent's own probability that the answer would
change it, where its rule gives one). Two figures come out of them:

- `change_rate(task)`, the share of answers that change something, with a prior of
  `PRIOR_RATE` weighing as `PRIOR_ANSWERS` answers: a person who approved the last 40
  merges has a change rate near 0, and asking them costs their time for nothing;
- `calibration(task)`, answers that changed something over the changes the agent
  predicted (prior weight `PRIOR_ANSWERS` on both sides, so 1 until evidence comes): a
  rule whose probability of error runs high for this person is scaled down, one that
  runs low is scaled up.

(The file itself is read and written by `coordinator.session.profiles`: nothing here
touches a file, as a reducer's module must not.)

How an agent uses them is its own rule (the puzzle agent: `jisa_agent`); this module
only counts. Everything is plain arithmetic on the answers in the order they came, so
an agent's learned profile is part of its state and replay reproduces it; the starting
profile is part of the agent's config, which `agent.hello` records.

The file (`jisa launch --profile FILE`, read before any process starts, written back
at the end) is JSON: `{"jisa_profile": 1, "supervisor": NAME, "forget": F, "tasks":
{TASK: {"asked": A, "changed": C, "predicted": P}}}`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from bus_schema.tasks import DECLINE_KEEPS

PROFILE_VERSION = 1
DEFAULT_FORGET = 0.97
#: Before any answer: one answer in two changes something, weighing as four answers.
PRIOR_RATE, PRIOR_ANSWERS = 0.5, 4.0


def changed(task: str, decision: str, default: str | None = None) -> bool:
    """Whether an answer `decision` to a request of `task` (its no-response default
    `default`, if any) changed what the agent would have done alone."""
    if decision == "edit":
        return True
    if task in DECLINE_KEEPS:
        return False
    return decision != (default or "approve")


class ProfileError(ValueError):
    """A profile that cannot be used; the message says why in one line."""


@dataclass
class TaskStats:
    asked: float = 0.0
    changed: float = 0.0
    predicted: float = 0.0


@dataclass
class AnswerProfile:
    supervisor: str = "supervisor"
    forget: float = DEFAULT_FORGET
    tasks: dict[str, TaskStats] = field(default_factory=dict)

    def update(self, task: str, changed: bool, predicted: float | None = None) -> None:
        """One answer to a request of `task`: did it change the agent's own choice,
        and how likely the agent thought that was (None: its rule gives no
        probability)."""
        s = self.tasks.setdefault(task, TaskStats())
        s.asked = s.asked * self.forget + 1.0
        s.changed = s.changed * self.forget + (1.0 if changed else 0.0)
        p = PRIOR_RATE if predicted is None else min(max(float(predicted), 0.0), 1.0)
        s.predicted = s.predicted * self.forget + p

    def change_rate(self, task: str) -> float:
        s = self.tasks.get(task, TaskStats())
        return (s.changed + PRIOR_RATE * PRIOR_ANSWERS) / (s.asked + PRIOR_ANSWERS)

    def calibration(self, task: str) -> float:
        s = self.tasks.get(task, TaskStats())
        prior = PRIOR_RATE * PRIOR_ANSWERS
        return (s.changed + prior) / (s.predicted + prior)

    def digest_part(self) -> tuple[Any, ...]:
        return tuple((t, round(s.asked, 9), round(s.changed, 9), round(s.predicted, 9))
                     for t, s in sorted(self.tasks.items()))

    # ------------------------------------------------------------ the file

    def to_json(self) -> dict[str, Any]:
        return {"jisa_profile": PROFILE_VERSION, "supervisor": self.supervisor,
                "forget": self.forget,
                "tasks": {t: {"asked": round(s.asked, 9), "changed": round(s.changed, 9),
                              "predicted": round(s.predicted, 9)}
                          for t, s in sorted(self.tasks.items())}}

    @staticmethod
    def from_json(data: Any) -> AnswerProfile:
        """A profile from its JSON form; `ProfileError` says what is wrong."""
        if not isinstance(data, Mapping):
            raise ProfileError("a profile is a JSON object")
        version = data.get("jisa_profile")
        if version != PROFILE_VERSION:
            raise ProfileError(f"profile version {version!r} is not {PROFILE_VERSION} "
                               "(written by another version of jisa)")
        supervisor = data.get("supervisor")
        if not isinstance(supervisor, str) or not supervisor:
            raise ProfileError("the profile names no supervisor")
        forget = data.get("forget", DEFAULT_FORGET)
        if isinstance(forget, bool) or not isinstance(forget, int | float) or \
                not 0 < forget <= 1:
            raise ProfileError(f"forget must be in (0, 1], not {forget!r}")
        tasks = data.get("tasks", {})
        if not isinstance(tasks, Mapping):
            raise ProfileError("tasks must map task names to their counts")
        out = AnswerProfile(supervisor, float(forget))
        for task, counts in tasks.items():
            if not isinstance(counts, Mapping):
                raise ProfileError(f"task {task!r}: counts must be an object")
            values = {}
            for key in ("asked", "changed", "predicted"):
                v = counts.get(key, 0.0)
                if isinstance(v, bool) or not isinstance(v, int | float) or \
                        not math.isfinite(v) or v < 0:
                    raise ProfileError(f"task {task!r}: {key} must be a number >= 0, "
                                       f"not {v!r}")
                values[key] = float(v)
            if values["changed"] > values["asked"] + 1e-9:
                raise ProfileError(f"task {task!r}: more answers changed something "
                                   "than were given")
            out.tasks[str(task)] = TaskStats(**values)
        return out


def profile_of(config: Mapping[str, Any]) -> AnswerProfile | None:
    """The starting profile of an agent's config: its `profile` (JSON form) when it has
    `learn_from_answers`, an empty one without `profile`, None when it does not learn.
    ValueError ("profile: ...") for a profile that cannot be used."""
    if not config.get("learn_from_answers", False):
        return None
    try:
        return AnswerProfile.from_json(config["profile"]) if "profile" in config \
            else AnswerProfile()
    except ProfileError as exc:
        raise ValueError(f"profile: {exc}") from None


def threshold_scale(profile: AnswerProfile | None, task: str) -> float:
    """How far an asking threshold is scaled by what the answers bought: `min(1,
    change_rate / PRIOR_RATE)` (1 without a profile). A person who changes one answer in
    two or more keeps the rule as it is; one who approves nearly everything is asked
    less and less."""
    if profile is None:
        return 1.0
    return min(1.0, profile.change_rate(task) / PRIOR_RATE)
