"""A session's arrangement, readable on the bus for as long as its cameras live: each camera answers
``vantage/<session>/pose/<id>`` with its latest pose (a living session's lingering cameras long after
the negotiation ended), and ``vantage stop`` ends a living session with one put."""
from __future__ import annotations

import json
import threading
from typing import Literal

import zenoh
from pydantic import BaseModel, ConfigDict

from protocol import keys
from registry.registry import answers, live_agents


class Pose(BaseModel):
    """One camera's place in the arrangement, as it last reported it."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    id: str
    session: str
    status: Literal["negotiating", "final", "stopped"]
    round: int
    position: tuple[float, float, float] | None = None
    """Metres, world frame; None before the camera has taken an action."""
    look_at: tuple[float, float, float] | None = None
    target: str | None = None
    inspected: list[int] = []
    """Ids of the target facets it inspects from there."""
    revision: int = 0
    """The scene revision the pose was planned for."""
    reopenings: int = 0
    """How often it re-entered the negotiation after finishing."""


class PoseAnswer:
    """A camera's pose queryable: answers with the latest pose it was given (``update``, from the agent's
    loop; answered on Zenoh's threads)."""

    def __init__(self, session: zenoh.Session, pose: Pose):
        self._lock = threading.Lock()
        self._key = keys.pose(pose.session, pose.id)
        self.pose = pose
        self._payload = pose.model_dump_json().encode()
        self._queryable = session.declare_queryable(self._key, self._answer)

    def update(self, pose: Pose) -> None:
        payload = pose.model_dump_json().encode()
        with self._lock:
            self.pose, self._payload = pose, payload

    def _answer(self, query: zenoh.Query) -> None:
        with self._lock:
            payload = self._payload
        query.reply(self._key, payload)

    def close(self) -> None:
        self._queryable.undeclare()


def read_arrangement(session: zenoh.Session, session_id: str = "*", timeout_s: float = 2.0) -> list[Pose]:
    """The poses of a session's live cameras (``*``: of every session), sorted by session and id."""
    live = live_agents(session, session_id, timeout_s)
    poses = {(p.session, p.id): p for p in answers(session, keys.pose(session_id), Pose, timeout_s)
             if (p.session, p.id) in live}
    return [poses[key] for key in sorted(poses)]


def request_stop(session: zenoh.Session, session_id: str, camera: str | None = None) -> None:
    """Stop the whole session, or (``camera``) that camera alone (a ``stop`` event)."""
    session.put(keys.stop(session_id), b"stop" if camera is None else json.dumps({"camera": camera}).encode())


class StopWatch:
    """Whether ``vantage stop`` was asked for this session, or for camera ``camera_id`` alone (set on Zenoh's
    thread, read on the owner's). A stop of another camera, or an unreadable one, is not this one's."""

    def __init__(self, session: zenoh.Session, session_id: str, then=None, camera_id: str | None = None):
        self.asked = threading.Event()
        self._then, self._camera_id = then, camera_id
        self._subscriber = session.declare_subscriber(keys.stop(session_id), self._on_stop)

    def _on_stop(self, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        if payload != b"stop":
            try:
                camera = json.loads(payload)["camera"]
            except (ValueError, KeyError, TypeError):
                return
            if camera != self._camera_id:
                return
        self.asked.set()
        if self._then is not None:
            self._then()

    def close(self) -> None:
        self._subscriber.undeclare()
