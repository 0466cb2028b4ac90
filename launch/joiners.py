"""Cameras that join a running session by hand (``vantage agent --join``): the launcher sees them
register, records their messages like its own agents', and reports them from the trace."""
from __future__ import annotations

import queue

import zenoh

from launch.recorder import TraceRecorder
from registry.registry import AgentRecord, PresenceWatcher, list_agents
from scene.scenario import Camera, Scenario


class Joiners:
    def __init__(self, session: zenoh.Session, session_id: str, scenario: Scenario, recorder: TraceRecorder):
        self.session, self.session_id, self.recorder = session, session_id, recorder
        self.known = {camera.id for camera in scenario.cameras}
        self.records: dict[str, AgentRecord] = {}
        self._watcher = PresenceWatcher(session, session_id)

    def poll(self) -> None:
        """Take in every camera that registered in the session and is not one of the scenario's."""
        while True:
            try:
                event = self._watcher.events.get_nowait()
            except queue.Empty:
                return
            if event.joined and event.agent_id not in self.known and event.agent_id not in self.records:
                for record in list_agents(self.session, self.session_id, timeout_s=1.0):
                    if record.id == event.agent_id and isinstance(record.sensor.get("entry"), int):
                        self.records[record.id] = record
                        self.recorder.admit(record.id)

    def cameras(self, scenario: Scenario) -> tuple[Camera, ...]:
        """The scenario's cameras and the joiners, each a copy of its scenario entry under its own id."""
        base = {camera.entry: camera for camera in reversed(scenario.cameras)}
        extra = [Camera(**{**base[r.sensor["entry"]].model_dump(), "id": r.id})
                 for r in self.records.values() if r.sensor["entry"] in base]
        return tuple(scenario.cameras) + tuple(extra)

    def finals(self, messages: list[dict]) -> dict[str, dict | None]:
        """A joiner's final report, from its messages: its TERM position and last announced target."""
        finals: dict[str, dict | None] = {}
        for joiner in self.records:
            mine = [m for m in messages if m["sender"] == joiner]
            term = [m for m in mine if m["type"] == "TERM"]
            target = [m["content"]["target"] for m in mine if m["type"] == "FVL"]
            finals[joiner] = ({"status": "final", "position": term[-1]["content"]["position"], "target": target[-1]}
                              if term and target else None)
        return finals

    def close(self) -> None:
        self._watcher.close()
