"""A request put on a control key and answered by a put on another, carrying the request's id: how a command
asks a service (the scene server for an event, a launcher for a camera) where the secure access list lets
it put, not query (protocol/access.py). Answers to other requests are ignored; unreadable ones dropped."""
from __future__ import annotations

import logging
import queue
import uuid
from typing import TypeVar

import zenoh
from pydantic import BaseModel, ConfigDict, ValidationError

log = logging.getLogger(__name__)

Answer = TypeVar("Answer", bound=BaseModel)


class Request(BaseModel):
    """What a request and its answer carry: the request's id (None: an announcement nobody asked for)."""

    model_config = ConfigDict(extra="forbid")

    request: str | None = None


def new_request_id() -> str:
    return uuid.uuid4().hex[:12]


def ask(session: zenoh.Session, request_key: str, payload: bytes, request_id: str, answer_key: str,
        answer: type[Answer], timeout_s: float) -> Answer | None:
    """Put ``payload`` (which carries ``request_id``) on ``request_key``; the answer of type ``answer`` with
    ``request == request_id`` put on ``answer_key`` within ``timeout_s``, or None."""
    answers: queue.Queue = queue.Queue()

    def on_answer(sample: zenoh.Sample) -> None:
        try:
            got = answer.model_validate_json(sample.payload.to_bytes())
        except ValidationError:
            log.warning("dropped an unreadable answer on %s", sample.key_expr)
            return
        if getattr(got, "request", None) == request_id:
            answers.put(got)

    subscriber = session.declare_subscriber(answer_key, on_answer)
    try:
        session.put(request_key, payload)
        return answers.get(timeout=timeout_s)
    except queue.Empty:
        return None
    finally:
        subscriber.undeclare()
