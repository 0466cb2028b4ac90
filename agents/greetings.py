"""Greetings that wait for an answer.

A camera that sees a neighbour come back (or join) sends it one message: its intention, or its final pose
if it has finished. That message is all the newcomer learns of where this camera stands, and the newcomer
answers it with its own. A client whose link to its router returns declares its liveliness token and its
subscribers again; a message put after the peers see its token but before the router has its subscribers
is lost, and without it both sides keep a wrong view of each other for good (simulated: a cut-off host
back after convergence, each side having re-planned without the other, ended with views that disagree).
So a greeting is sent again, after twice as long each time, until the peer shows that it heard it."""
from __future__ import annotations

from dataclasses import dataclass, field

from protocol.messages import BROADCAST, STATUS_TYPES, Envelope

MAX_TRIES = 6
"""Greetings to one peer, at most: one that never answers yet keeps its token is a bug of that peer's, and
a lingering session must stay quiet (the sixth comes 31 first waits after the first)."""


@dataclass
class _Waiting:
    due: float
    """When the greeting is sent again (seconds of the carrier's clock)."""
    wait: float
    round: int
    """The round I greeted it at: a status of its of that round or later shows it is in step with me."""
    tries: int = 1


@dataclass
class Greetings:
    """The peers I greeted that have not shown they heard me; ``first_wait_s``: how long the first
    greeting waits for its answer."""

    first_wait_s: float
    waiting: dict[str, _Waiting] = field(default_factory=dict)

    def sent(self, peer: str, now: float, round_: int) -> float:
        """I greeted ``peer`` at ``round_``: when to look for its answer."""
        self.waiting[peer] = _Waiting(now + self.first_wait_s, self.first_wait_s, round_)
        return self.waiting[peer].due

    def heard(self, envelope: Envelope, me: str) -> None:
        """An answer is its intention sent to me; a status of my round or later, or its end, does as well."""
        waiting = self.waiting.get(envelope.sender)
        if waiting is None:
            return
        answer = envelope.type == "FVL" and envelope.receiver == me
        in_step = envelope.receiver == BROADCAST and envelope.type in STATUS_TYPES and envelope.round >= waiting.round
        if answer or in_step or envelope.type == "TERM":
            del self.waiting[envelope.sender]

    def due(self, now: float) -> list[str]:
        """The peers to greet again now, each rescheduled after twice its last wait (or given up)."""
        peers = sorted(peer for peer, waiting in self.waiting.items() if now >= waiting.due)
        for peer in peers:
            waiting = self.waiting[peer]
            if waiting.tries >= MAX_TRIES:
                del self.waiting[peer]
                continue
            waiting.tries, waiting.wait = waiting.tries + 1, 2 * waiting.wait
            waiting.due = now + waiting.wait
        return [peer for peer in peers if peer in self.waiting]

    def next_due(self) -> float | None:
        return min((waiting.due for waiting in self.waiting.values()), default=None)

    def forget(self, peer: str) -> None:
        self.waiting.pop(peer, None)
