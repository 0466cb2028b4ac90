"""The trace of a run: every message on the session's bus, recorded by the launcher, written as
``trace.jsonl`` and printed as thesis table 5.7 by ``vantage trace``."""
from __future__ import annotations

import json
import threading
from collections import Counter
from pathlib import Path

import zenoh

from protocol import keys
from protocol.codec import Decoder, to_wire
from scene.output import atomic_write

TYPE_ORDER = {kind: k for k, kind in enumerate(("FVL", "ALU", "RNR", "RND", "FP", "ACK", "NAK", "PING", "TERM",
                                                  "LOOK", "MOVE", "RESULT"))}


class TraceRecorder:
    """Subscribes to every message of a session; keeps the valid ones from the session's cameras."""

    MAX_STRANGERS = 10_000
    """Messages kept from senders not (yet) admitted; beyond that an intruder's flood is not kept."""

    def __init__(self, session: zenoh.Session, session_id: str, senders: set[str]):
        self.decoder = Decoder(session_id)
        self.senders = set(senders)
        self.messages: list[dict] = []
        self._strangers: list[dict] = []
        self._lock = threading.Lock()
        self._subscriber = session.declare_subscriber(keys.all_messages(session_id), self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        with self._lock:
            envelope = self.decoder.decode(sample.payload.to_bytes())
            if envelope is None:
                return
            if envelope.sender in self.senders:
                self.messages.append(to_wire(envelope))
            elif len(self._strangers) < self.MAX_STRANGERS:  # an intruder's, or a joining camera's first ones
                self._strangers.append(to_wire(envelope))

    def admit(self, sender: str) -> None:
        """Record ``sender`` from now on, and what it sent before it was known."""
        with self._lock:
            self.senders.add(sender)
            self.messages += [m for m in self._strangers if m["sender"] == sender]
            self._strangers = [m for m in self._strangers if m["sender"] != sender]

    def snapshot(self) -> list[dict]:
        with self._lock:
            return list(self.messages)

    def close(self) -> None:
        self._subscriber.undeclare()


def ordered(messages: list[dict]) -> list[dict]:
    """Messages in (round, sender, msg_id) order: the same file for the same run, whatever the timing."""
    return sorted(messages, key=lambda m: (m["round"], m["sender"], m["msg_id"]))


def write_trace(path: str | Path, messages: list[dict]) -> None:
    with atomic_write(path) as stream:
        for message in ordered(messages):
            stream.write(json.dumps(message, separators=(",", ":")) + "\n")


def counts(messages: list[dict]) -> tuple[Counter, dict[str, Counter]]:
    by_type, by_agent = Counter(), {}
    for message in messages:
        by_type[message["type"]] += 1
        by_agent.setdefault(message["sender"], Counter())[message["type"]] += 1
    return by_type, by_agent


def liveness_messages(messages: list[dict]) -> int:
    """PINGs and the ACKs answering them: how many depends on how loaded the machine was, not on the
    negotiation (the rest of a trace is the same for the same scenario and seed)."""
    pings = {(m["sender"], m["msg_id"]) for m in messages if m["type"] == "PING"}
    answers = sum(1 for m in messages if m["type"] == "ACK" and (m["receiver"], m["content"]["in_reply_to"]) in pings)
    return len(pings) + answers


def read_trace(path: str | Path) -> list[dict]:
    from scene.errors import InputError

    messages = []
    try:
        lines = Path(path).read_text(encoding="utf-8").splitlines()
    except OSError as error:
        raise InputError(path, "(file)", f"cannot read: {error}") from None
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            message = json.loads(line)
            message["type"], message["sender"], message["receiver"], message["content"]
        except (ValueError, KeyError, TypeError):
            raise InputError(path, f"line {number}", "not a trace record") from None
        messages.append(message)
    return messages


def message_data(message: dict) -> str:
    """The data column of table 5.7: position, utility or value, NAK reason."""
    content = message["content"]
    parts = []
    if "position" in content:
        parts.append(",".join(f"{v:.4f}" for v in content["position"]))
    for key in ("utility", "adjusted_utility", "value"):
        if key in content:
            parts.append(f"{content[key]:.4f}")
    if "reason" in content and content["reason"]:
        parts.append(content["reason"])
    return " ".join(parts) or message["type"]


def table(messages: list[dict]) -> list[str]:
    """Thesis table 5.7: line, type, from, to, message data; a message repeating the sender's previous
    message of the same type and data is left out."""
    rows = [f"{'line':>5}  {'type':<5} {'from':<10} {'to':<10} message data"]
    last: dict[tuple[str, str], str] = {}
    line = 0
    for message in ordered(messages):
        data = message_data(message)
        key = (message["sender"], message["type"])
        if last.get(key) == data and message["type"] not in ("RNR",):
            continue
        last[key] = data
        line += 1
        rows.append(f"{line:>5}  {message['type']:<5} {message['sender']:<10} {message['receiver']:<10} {data}")
    return rows
