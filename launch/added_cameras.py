"""``add-camera`` events, the launcher's side: a launcher of a living session starts one more camera of an
existing camera's entry (``vantage agent --id <entry id>-<k> --join``, scene/camera_ids.py), asked over the
bus (launch/event_command.py) or by its scenario's ``events:``; only a launcher can start a process."""
from __future__ import annotations

import logging
import queue

import zenoh
from pydantic import ValidationError

from protocol import keys
from protocol.requests import Request

log = logging.getLogger(__name__)


class CameraRequest(Request):
    like: str


class CameraAdded(Request):
    """The camera started (``camera``), or why not (``problem``)."""

    camera: str | None = None
    problem: str | None = None


class CameraRequests:
    """A launcher's side: requests queued on Zenoh's thread, taken on the launcher's (which starts the
    process, then calls :meth:`answer`)."""

    def __init__(self, session: zenoh.Session, session_id: str):
        self.session, self.session_id = session, session_id
        self.pending: queue.Queue[CameraRequest] = queue.Queue()
        self.dropped = 0
        self._subscriber = session.declare_subscriber(keys.add_camera(session_id), self._on_request)

    def _on_request(self, sample: zenoh.Sample) -> None:
        try:
            self.pending.put(CameraRequest.model_validate_json(sample.payload.to_bytes()))
        except ValidationError:
            self.dropped += 1
            log.warning("dropped an unreadable add-camera request (%d so far)", self.dropped)

    def take(self) -> CameraRequest | None:
        try:
            return self.pending.get_nowait()
        except queue.Empty:
            return None

    def answer(self, request: CameraRequest, camera: str | None = None, problem: str | None = None) -> None:
        answer = CameraAdded(request=request.request, camera=camera, problem=problem)
        self.session.put(keys.added(self.session_id), answer.model_dump_json())

    def close(self) -> None:
        self._subscriber.undeclare()
