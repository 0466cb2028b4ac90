"""The messages of rounds a camera has not played yet, held until their round comes.

Every tick of a camera asks whether its round is complete: who has sent a status of it. The buffer
answers that from an index kept as messages come and go, not by a pass over what it holds (at 256
cameras that pass was a sixth of a simulation's time).
"""
from __future__ import annotations

from collections.abc import Iterator

from protocol.messages import STATUS_TYPES, Envelope

_NOBODY: frozenset[str] = frozenset()


def _order(envelope: Envelope) -> tuple:
    return envelope.round, envelope.sender, envelope.msg_id


class RoundBuffer:
    """Held messages in arrival order, and for each round the senders of a status (FVL, ALU, FP, TERM)
    among them."""

    def __init__(self) -> None:
        self._held: list[Envelope] = []
        self._status_senders: dict[int, set[str]] = {}

    def append(self, envelope: Envelope) -> None:
        self._held.append(envelope)
        if envelope.type in STATUS_TYPES:
            self._status_senders.setdefault(envelope.round, set()).add(envelope.sender)

    def status_senders(self, round_: int) -> set[str] | frozenset[str]:
        """Who has a status of ``round_`` here (not to be changed by the caller)."""
        return self._status_senders.get(round_, _NOBODY)

    def take(self, up_to_round: int | None = None) -> list[Envelope]:
        """The messages of rounds <= ``up_to_round`` (None: all), in (round, sender, msg_id) order, taken
        out of the buffer."""
        if up_to_round is None:
            ready, self._held, self._status_senders = self._held, [], {}
        else:
            ready = [e for e in self._held if e.round <= up_to_round]
            self._held = [e for e in self._held if e.round > up_to_round]
            for round_ in [r for r in self._status_senders if r <= up_to_round]:
                del self._status_senders[round_]
        return sorted(ready, key=_order)

    def __iter__(self) -> Iterator[Envelope]:
        return iter(self._held)
