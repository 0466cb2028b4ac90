"""Answering queries over Zenoh: one queryable per query name, typed error replies, never a timeout.

A service is any object with a ``QUERIES`` tuple and one method per query taking the request
payload (bytes) and returning the reply (bytes); :func:`serve` declares them.
"""
from __future__ import annotations

import json
import logging
import os

import zenoh
from pydantic import ValidationError

from protocol import keys

log = logging.getLogger(__name__)


class RequestError(Exception):
    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind


def answer(service, name: str, payload: bytes) -> tuple[bool, bytes]:
    """(ok, reply bytes) for one query; never raises."""
    try:
        return True, getattr(service, name)(payload)
    except RequestError as error:
        kind, message = error.kind, str(error)
    except ValidationError as error:
        kind, message = "bad_request", error.errors(include_url=False)[0]["msg"]
    except Exception as error:  # a geometry failure must reach the asker, not kill the server
        log.exception("query %s failed", name)
        kind, message = "internal", f"{type(error).__name__}: {error} (the traceback is in the server's log, {where_i_log()})"
    return False, json.dumps({"error": kind, "message": message}).encode()


def where_i_log() -> str:
    """This process's log, as its asker can find it: the file its stderr writes to (a run's OUT/logs/...),
    else its terminal."""
    try:
        target = os.readlink("/proc/self/fd/2")
    except OSError:
        return "its stderr"
    return target if target.startswith("/") and not target.startswith(("/dev/", "/proc/")) else "its stderr"


def serve(session: zenoh.Session, session_id: str, service) -> list:
    """Declare one queryable per query of ``service``; returns them (undeclared when the session closes)."""
    queryables = []
    for name in service.QUERIES:
        def handler(query: zenoh.Query, name=name) -> None:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            ok, reply = answer(service, name, payload)
            if ok:
                query.reply(keys.scene(session_id, name), reply)
            else:
                query.reply_err(reply)
        queryables.append(session.declare_queryable(keys.scene(session_id, name), handler))
    return queryables
