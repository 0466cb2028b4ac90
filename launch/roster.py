"""Every agent that registers in a session, as its record says, seen by the launcher: the cameras it
did not start itself (joiners, ``vantage agent --join``; the scenario's cameras started on other hosts,
``vantage run --cameras``), reported from the bus, and which router each agent is a client of."""
from __future__ import annotations

import threading

import zenoh
from pydantic import ValidationError

from launch.recorder import TraceRecorder
from protocol import keys
from registry.registry import AgentRecord, PresenceWatcher
from scene.scenario import Camera, Scenario

RECORD_TIMEOUT_S = 2.0


class Roster:
    """Records of the session's agents, fetched on a thread of its own as their tokens appear (at 256
    agents, 256 queries: not on the launcher's watch loop), read on the launcher's thread."""

    def __init__(self, session: zenoh.Session, session_id: str, scenario: Scenario, recorder: TraceRecorder,
                 elsewhere: frozenset[str] = frozenset()):
        """``elsewhere``: the scenario's cameras someone else starts (on other hosts)."""
        self.session, self.session_id, self.recorder = session, session_id, recorder
        self.known = {camera.id for camera in scenario.cameras}
        self.elsewhere = set(elsewhere)
        self._records: dict[str, AgentRecord] = {}
        self._left: set[str] = set()
        self._lock = threading.Lock()
        self._watcher = PresenceWatcher(session, session_id)
        self._thread = threading.Thread(target=self._fetch, name="roster", daemon=True)
        self._thread.start()

    def _fetch(self) -> None:
        while (event := self._watcher.events.get()) is not None:
            if not event.joined:
                with self._lock:
                    self._left.add(event.agent_id)
                continue
            record = self._record(event.agent_id)
            if record is None:
                continue
            with self._lock:
                self._records[record.id] = record
                self._left.discard(record.id)
            if record.id not in self.known and isinstance(record.sensor.get("entry"), int):
                self.recorder.admit(record.id)  # a joiner: recorded from now on, with what it sent before

    def _record(self, agent_id: str) -> AgentRecord | None:
        for reply in self.session.get(keys.record(self.session_id, agent_id), timeout=RECORD_TIMEOUT_S):
            if reply.ok is not None:
                try:
                    return AgentRecord.model_validate_json(reply.ok.payload.to_bytes())
                except ValidationError:
                    return None  # a foreign or broken record is not an agent of ours
        return None

    @property
    def records(self) -> dict[str, AgentRecord]:
        with self._lock:
            return dict(self._records)

    @property
    def joiners(self) -> dict[str, AgentRecord]:
        """The cameras not of the scenario that registered with a camera entry of it."""
        return {name: r for name, r in self.records.items()
                if name not in self.known and isinstance(r.sensor.get("entry"), int)}

    def routers(self) -> dict[str, str]:
        """agent -> the Zenoh id of the router it is a client of, for those whose record says."""
        return {name: r.router for name, r in self.records.items() if r.router}

    def elsewhere_done(self, messages: list[dict]) -> bool:
        """Whether every camera started elsewhere has ended: sent its TERM, or registered and left."""
        ended = {m["sender"] for m in messages if m["type"] == "TERM"}
        with self._lock:
            left = self._left & set(self._records)
        return self.elsewhere <= ended | left

    def cameras(self, scenario: Scenario) -> tuple[Camera, ...]:
        """The scenario's cameras and the joiners, each a copy of its scenario entry under its own id."""
        base = {camera.entry: camera for camera in reversed(scenario.cameras)}
        extra = [Camera(**{**base[r.sensor["entry"]].model_dump(), "id": r.id})
                 for r in self.joiners.values() if r.sensor["entry"] in base]
        return tuple(scenario.cameras) + tuple(extra)

    def finals(self, messages: list[dict]) -> dict[str, dict | None]:
        """The final report of each camera the launcher did not start, from its messages: its TERM
        position and last announced target (None: it never ended)."""
        names = self.elsewhere | set(self.joiners)
        terms, targets = {}, {}
        for m in messages:  # one pass: the last TERM and FVL of each
            if m["sender"] in names and m["type"] in ("TERM", "FVL"):
                (terms if m["type"] == "TERM" else targets)[m["sender"]] = m["content"]
        return {name: {"status": "final", "position": terms[name]["position"], "target": targets[name]["target"]}
                if name in terms and name in targets else None for name in sorted(names)}

    def close(self) -> None:
        self._watcher.close()
        self._watcher.events.put(None)
        self._thread.join(timeout=RECORD_TIMEOUT_S + 1.0)
