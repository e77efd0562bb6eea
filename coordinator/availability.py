"""Is the supervisor there? The coordinator's estimate, from events and timers only
(paper, conclusion: "JISA assumes the human to be available").

Theory of operation. Every offer arms a presence timer. A person who is there answers
within a few times their usual answer time for that task; so when an offered request
is still unanswered `max(absent_after_s, absent_factor x expected answer time)` after
its offer (the expected time is the cost model's learned one), the supervisors are
taken to be away. Offers that time out unanswered (after at least the expected answer
time before the person) are evidence too, but a person who is there lets one pass now
and then: the coordinator learns how often (the share `q` of offers a present person
let pass: the silences that an answer ended, over the offers closed while present, from
a prior of one in ten over ten offers) and takes them to be away after `k` unanswered
offers in a row, the least `k` with `q^k < away_belief` (0.001), at least 2. The
supervisor may also say so itself (the console's "step away": a
`supervisor.availability` from it). While away, the coordinator does not leave the
agents waiting for nobody: every queued or offered request whose no-response strategy
ends in a decision (`timeout_default`, `rerequest`) is closed at once with its default
decision, and so is every such request that arrives meanwhile; a request that `wait`s
or lets its agent `hold_and_continue` stays queued, as its strategy says. The first
answer, intervention or "back" from a supervisor makes them present again, and asking
resumes; an intervention or an answer also ends a run of silences (whoever
intervenes is there). Each change is published as a `supervisor.availability` event.

With several supervisors, the team is away only when all of them are: one silent
supervisor of two does not stop the other's requests.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

DEFAULT_ABSENT_AFTER_S = 20.0
DEFAULT_ABSENT_FACTOR = 4.0
DEFAULT_AWAY_BELIEF = 1e-3
#: The prior of the unanswered share: 1 in 10, weighing as 10 offers.
PRIOR_SILENT, PRIOR_OFFERS = 1.0, 10.0
#: The no-response strategies under which a request ends in a decision without an
#: answer; while the supervisors are away those requests take their default at once.
DECIDES_ALONE = ("timeout_default", "rerequest")
TIMER_PREFIX = "presence:"


def presence_timer_id(request_id: str) -> str:
    """The timer that takes the supervisors to be away if `request_id`'s offer goes
    unanswered."""
    return TIMER_PREFIX + request_id


class AvailabilityConfigError(ValueError):
    """A coordinator config whose availability settings cannot be used."""


@dataclass
class Availability:
    enabled: bool = False
    absent_after_s: float = DEFAULT_ABSENT_AFTER_S
    absent_factor: float = DEFAULT_ABSENT_FACTOR
    away_belief: float = DEFAULT_AWAY_BELIEF
    away: dict[str, str] = field(default_factory=dict)
    """Supervisors taken to be away, with the reason."""
    closed_offers: int = 0
    silent_offers: int = 0
    """Offers closed while the supervisors were there, and how many of them went
    unanswered; the silences of a streak count here once an answer ends it."""
    streak: int = 0
    """Unanswered offers in a row, so far."""
    since_ns: int = 0
    """When the supervisors were last taken back (patience counts from then too)."""

    @staticmethod
    def from_config(config: Mapping[str, Any]) -> Availability:
        """`availability` (bool, off: the behaviour of recordings made before it),
        `absent_after_s`, `absent_factor`; a bad value raises naming the key."""
        on = config.get("availability", False)
        if not isinstance(on, bool):
            raise AvailabilityConfigError(f"availability must be true or false, not {on!r}")
        after = config.get("absent_after_s", DEFAULT_ABSENT_AFTER_S)
        factor = config.get("absent_factor", DEFAULT_ABSENT_FACTOR)
        belief = config.get("away_belief", DEFAULT_AWAY_BELIEF)
        for name, value in (("absent_after_s", after), ("absent_factor", factor),
                            ("away_belief", belief)):
            if isinstance(value, bool) or not isinstance(value, int | float) or \
                    not value > 0:
                raise AvailabilityConfigError(f"{name} must be a number > 0, not {value!r}")
        if not belief < 1:
            raise AvailabilityConfigError(f"away_belief must be below 1, not {belief!r}")
        return Availability(on, float(after), float(factor), float(belief))

    def observe_close(self, answered: bool) -> bool:
        """An offer was closed while the supervisors were taken to be there; True when
        the silences in a row are now enough to take them to be away."""
        if not answered:
            self.streak += 1
            return self.streak >= self.silences_for_away()
        # The person was there all along: the streak was theirs to let pass.
        self.closed_offers += self.streak + 1
        self.silent_offers += self.streak
        self.streak = 0
        return False

    def seen_present(self) -> None:
        """A supervisor showed they are there (an intervention, their word, an answer):
        the silences so far were a present person's."""
        self.closed_offers += self.streak
        self.silent_offers += self.streak
        self.streak = 0

    def silent_share(self) -> float:
        return (PRIOR_SILENT + self.silent_offers) / (PRIOR_OFFERS + self.closed_offers)

    def silences_for_away(self) -> int:
        """Unanswered offers in a row after which the supervisors count as away: the
        least k with q^k <= away_belief, at least 2. Counted by multiplying (exactly
        rounded, so every machine counts alike; a relative 1e-9 absorbs the rounding of
        q^k itself, so that q = 0.1 and 0.001 give 3)."""
        q = min(self.silent_share(), 0.99)
        k, p = 1, q
        while p > self.away_belief * (1 + 1e-9):
            p *= q
            k += 1
        return max(2, k)

    def patience_ns(self, expected_answer_s: float) -> int:
        """How long an offer may go unanswered before the supervisors count as away."""
        return int(max(self.absent_after_s, self.absent_factor * expected_answer_s) * 1e9)

    def all_away(self, supervisors: frozenset[str]) -> bool:
        return bool(supervisors) and all(s in self.away for s in supervisors)

    def digest_part(self) -> tuple[Any, ...]:
        return (tuple(sorted(self.away.items())), self.closed_offers, self.silent_offers,
                self.streak, self.since_ns)
