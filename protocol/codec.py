"""JSON wire format of the envelope, and a decoder that never raises.

On the wire ``type`` stands in the envelope, beside ``content`` (SPEC 5):
``{"msg_id", "sender", "receiver", "type", "session", "round", "content"}``.
"""
from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass, field

from pydantic import ValidationError

from protocol import keys
from protocol.messages import MAX_MESSAGE_BYTES, MESSAGE_TYPES, Envelope

DROP_REASONS = ("malformed", "unknown_type", "foreign_session", "oversize", "duplicate", "impersonation")
MAX_PENDING_IDS = 1 << 16
"""Ids of a sender's kept above its oldest missing one, at most: beyond, the older half is taken as seen."""


def to_wire(envelope: Envelope) -> dict:
    """The envelope as the JSON object of the wire and of ``trace.jsonl``."""
    data = envelope.model_dump(mode="json", exclude_none=True)  # a field of one protocol only is left out
    content = data.pop("content")
    kind = content.pop("type")
    return {"msg_id": data["msg_id"], "sender": data["sender"], "receiver": data["receiver"], "type": kind,
            "session": data["session"], "round": data["round"], "content": content}


def encode(envelope: Envelope) -> bytes:
    return json.dumps(to_wire(envelope), separators=(",", ":")).encode()


def parse(payload: bytes) -> Envelope:
    """Strict parse of one message; raises ``ValueError`` for anything that is not a valid message."""
    return validate(_fields(payload))


def _fields(payload: bytes) -> dict:
    """The JSON object of a message, its type checked; raises ``ValueError`` or ``LookupError``."""
    data = json.loads(payload)
    if not isinstance(data, dict) or not isinstance(data.get("content"), dict):
        raise ValueError("not an envelope")
    if data.get("type") not in MESSAGE_TYPES:
        raise LookupError(f"unknown type {data.get('type')!r}")
    return data


def validate(data: dict) -> Envelope:
    data = dict(data)
    data["content"] = {**data["content"], "type": data.pop("type")}
    return Envelope.model_validate(data)


@dataclass
class _SeenIds:
    """The msg_ids seen from one sender: every id below ``low``, and those in ``above``.

    A receiver never gets the ids its sender used for others (unicasts to other cameras, statuses to
    other neighbourhoods), so the oldest missing id may never come: ``above`` is kept to MAX_PENDING_IDS by
    taking its older half as seen. Refusing every message past it instead made an agent deaf to a peer
    after 65,536 messages of that peer's, which a lingering session's liveness traffic reaches. A message
    that old arriving after all is dropped as a duplicate."""

    low: int = 0
    above: set[int] = field(default_factory=set)

    def seen(self, msg_id) -> bool:
        return isinstance(msg_id, int) and (msg_id < self.low or msg_id in self.above)

    def first_time(self, msg_id: int) -> bool:
        if self.seen(msg_id):
            return False
        self.above.add(msg_id)
        while self.low in self.above:
            self.above.remove(self.low)
            self.low += 1
        if len(self.above) > MAX_PENDING_IDS:
            kept = sorted(self.above)[len(self.above) // 2:]
            self.low, self.above = kept[0], set(kept)
        return True


@dataclass
class Decoder:
    """Decodes messages for one session, dropping and counting what must not reach an agent.

    ``(sender, msg_id)`` names a message: one seen before (a retransmission or a
    duplicate) is dropped. Messages may arrive in any order; the agents order
    what they act on themselves.
    """

    session: str
    dropped: Counter = field(default_factory=Counter)
    accepted: int = 0
    _seen: dict[str, _SeenIds] = field(default_factory=dict)

    def decode(self, payload: bytes | bytearray | memoryview, key: str | None = None) -> Envelope | None:
        """The envelope in ``payload``, or None (dropped and counted). ``key``, the key expression it
        arrived on, names its sender (protocol.keys.message): an envelope claiming another sender is an
        impersonation, dropped before its msg_id is taken as seen (else the real sender's message of that
        id would be dropped as a duplicate)."""
        try:
            if len(payload) > MAX_MESSAGE_BYTES:
                return self._drop("oversize")
            data = _fields(bytes(payload))
            if key is not None and data.get("sender") != keys.sender_of(key):
                return self._drop("impersonation")
            known = self._seen.get(data.get("sender")) if isinstance(data.get("sender"), str) else None
            if known is not None and known.seen(data.get("msg_id")) and data.get("session") == self.session:
                return self._drop("duplicate")  # a retransmission: no need to validate it again
            envelope = validate(data)
        except LookupError:
            return self._drop("unknown_type")
        except (ValueError, ValidationError, TypeError, RecursionError, UnicodeDecodeError):
            return self._drop("malformed")
        if envelope.session != self.session:
            return self._drop("foreign_session")
        if not self._seen.setdefault(envelope.sender, _SeenIds()).first_time(envelope.msg_id):
            return self._drop("duplicate")
        self.accepted += 1
        return envelope

    def _drop(self, reason: str) -> None:
        self.dropped[reason] += 1
        return None

    def counters(self) -> dict[str, int]:
        return {reason: self.dropped.get(reason, 0) for reason in DROP_REASONS}
