"""The trace of a run: every message on the session's bus, recorded by the launcher and written as
``trace.jsonl`` (read back by ``vantage trace`` and ``vantage replay``)."""
from __future__ import annotations

import json
import threading
from pathlib import Path

import zenoh

from protocol import keys
from protocol.codec import Decoder, to_wire
from protocol.trace import ordered
from scene.errors import InputError
from scene.output import atomic_write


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
            envelope = self.decoder.decode(sample.payload.to_bytes(), str(sample.key_expr))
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


def write_trace(path: str | Path, messages: list[dict]) -> None:
    with atomic_write(path) as stream:
        for message in ordered(messages):
            stream.write(json.dumps(message, separators=(",", ":")) + "\n")


def read_trace(path: str | Path) -> list[dict]:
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
