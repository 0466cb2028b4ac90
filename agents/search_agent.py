"""A search agent: one searcher (search/searcher.py) in its own process, searching with the others
over the bus (SPEC section 8).

Simulated time decides the order: the agent whose clock is earliest (ties: lowest index among the
scenario's cameras) acts next, as in search/team.py. An agent acts when every other live agent's
announced clock lies after its own, and the RESULT of every look that ended by then has arrived;
it then applies those failures (in a fixed order, so that every agent's belief is the same), takes
the looks still under way as failed already, announces its action (LOOK or MOVE), carries it out
(the scene server draws the detection), and reports the RESULT. It stops (TERM) when a detection
has ended by its clock, its budget is spent, or nothing is left to examine.
"""
from __future__ import annotations

import json
import time

import numpy as np

from agents.base import AgentBase
from agents.camera_agent import FAULT_STREAM
from protocol.faults import LinkFaults
from protocol.messages import LOOK, MOVE, RESULT, Envelope
from scene.client import SceneClient
from scene.errors import InputError
from scene.scenario import Camera, Scenario, load_scenario
from search.actions import Look
from search.searcher import Decision, Searcher
from search.team import starts_of



class SearchAgent(AgentBase):
    pull_when_late = True  # a searcher's round is its own look count: a peer's says nothing of mine
    # and a peer may still need what I sent many of my rounds ago: a RESULT lost while I went on for three
    # more actions was gone from two rounds' copies, and both searchers waited for ever (a search sends
    # two messages a look: all of them is little)
    keep_rounds = None

    def __init__(self, scenario: Scenario, camera: Camera, session_id: str, connect: str,
                 config_file: str | None = None):
        ids = [c.id for c in scenario.cameras]
        super().__init__(camera.id, session_id, connect, scenario.spec.negotiation.liveness_timeout_s,
                         sensor={"task": "search", "entry": camera.entry}, config_file=config_file,
                         faults=LinkFaults.from_scenario(scenario.spec.faults),
                         fault_seed=(scenario.seed, ids.index(camera.id), FAULT_STREAM),
                         start_timeout_s=scenario.spec.negotiation.start_timeout_s,
                         scenario_faults=scenario.spec.faults)
        self.spec = scenario.spec.search
        self.ids = ids
        self.index_of = {name: k for k, name in enumerate(self.ids)}
        self.expected = set(self.ids) - {camera.id}
        index = self.index_of[camera.id]
        self.searcher = Searcher(self.spec, index, starts_of(self.spec, len(self.ids))[index], self.spec.strategy,
                                 scenario.seed)
        self.announced: dict[str, dict[int, Envelope]] = {}
        """peer -> seq -> its LOOK or MOVE."""
        self.clocks: dict[str, tuple[int, float]] = {}
        """peer -> (its first seq not announced yet, the end of its last action announced without a gap)."""
        self.pending: dict[tuple[str, int], Envelope] = {}
        """(sender, seq) -> a LOOK (this agent's included) whose failure is not applied yet."""
        self.results: dict[tuple[str, int], bool] = {}
        self.seq = 0
        self.terminated: dict[str, int] = {}
        """peer -> how many actions it announced in all (its TERM's round)."""
        self.found_at: float | None = None
        self.looks = 0
        self.path = [list(map(float, self.searcher.position))]
        self.phase = "waiting"
        self.invalid = 0

    # ---- hooks ---------------------------------------------------------------------------------
    def on_start(self) -> None:
        self.client = SceneClient(self.session, self.session_id)
        self.await_scene_server(self.client)
        self._sense()
        self.waiting_since = time.monotonic()

    def accepts_sender(self, sender: str) -> bool:
        return sender in self.expected

    def on_message(self, envelope: Envelope) -> None:
        content = envelope.content
        if envelope.type == "LOOK" and not self._valid_look(content):
            self.invalid += 1  # well-formed, but naming cubes this search does not have: dropped
            return
        if envelope.type in ("LOOK", "MOVE"):
            announced = self.announced.setdefault(envelope.sender, {})
            if content.seq in announced:
                return  # already known: a failure is applied once
            announced[content.seq] = envelope
            seq, end = self.clocks.get(envelope.sender, (0, 0.0))
            while seq in announced:
                seq, end = seq + 1, announced[seq].content.end_s
            self.clocks[envelope.sender] = (seq, end)
            if envelope.type == "LOOK":
                self.pending[(envelope.sender, content.seq)] = envelope
                self.searcher.note_look(content.position, Look(content.pan, content.tilt, content.zoom))
        elif envelope.type == "RESULT":
            self.results[(envelope.sender, content.seq)] = content.detected
        elif envelope.type == "TERM":
            self.terminated[envelope.sender] = envelope.round

    def _valid_look(self, look: LOOK) -> bool:
        cubes = np.asarray(look.cubes, dtype=np.int64)
        return len(cubes) == len(look.b) and (len(cubes) == 0 or (cubes.min() >= 0 and cubes.max() < self.searcher.grid.n))

    def dropped(self) -> dict[str, int]:
        return super().dropped() | {"invalid": self.invalid}

    def awaited(self) -> set[str]:
        """Silence is suspicious only from an agent this one waits for."""
        return set(self._blockers()) if self.phase == "searching" else set()

    def can_act(self) -> bool:
        return self.phase == "searching" and not self._blockers()

    def on_tick(self, now: float) -> None:
        if self.phase == "waiting" and self.team_assembled(self.waiting_since, now):
            self.phase = "searching"
        if self.can_act():
            self._act()

    # ---- the order of events -------------------------------------------------------------------
    def _blockers(self) -> set[str]:
        """Agents this one must hear from before acting: those whose announced clock is earlier, those
        that ended (TERM) before all they announced arrived, and those whose look ended by now without its
        RESULT. Copies are delayed apart: a TERM may come before the last LOOK, and acting on it then was
        acting without that look (a lossy run's search went 4 looks longer than the clean one's)."""
        clock = self.searcher.clock
        mine = (clock, self.searcher.index)
        waiting = {p for p in self.ids if p != self.agent_id and p in self.peers and
                   (self.clocks.get(p, (0, 0.0))[0] < self.terminated[p] if p in self.terminated
                    else (self.clocks.get(p, (0, 0.0))[1], self.index_of[p]) < mine)}
        waiting |= {sender for (sender, seq), look in self.pending.items()
                    if look.content.end_s <= clock and (sender, seq) not in self.results and sender in self.peers}
        return waiting

    def _looks(self, ended: bool) -> list[tuple[tuple[str, int], Envelope]]:
        """Pending looks that ended by this agent's clock with their RESULT in, in (end, index, seq) order;
        or (``ended`` false) others' looks still under way, in the order they were decided (as search/team.py)."""
        clock = self.searcher.clock
        if ended:
            chosen = [(key, e) for key, e in self.pending.items() if e.content.end_s <= clock and key in self.results]
            return sorted(chosen, key=lambda item: (item[1].content.end_s, self.index_of[item[0][0]], item[0][1]))
        chosen = [(key, e) for key, e in self.pending.items() if e.content.end_s > clock and key[0] != self.agent_id]
        return sorted(chosen, key=lambda item: (item[1].content.start_s, self.index_of[item[0][0]], item[0][1]))

    def _act(self) -> None:
        clock = self.searcher.clock
        for key, look in self._looks(ended=True):
            del self.pending[key]
            if self.results[key]:
                end = look.content.end_s
                self.found_at = end if self.found_at is None else min(self.found_at, end)
            else:
                self.searcher.failed(np.asarray(look.content.cubes), np.asarray(look.content.b))
        if self.found_at is not None and clock >= self.found_at:
            return self._finish("found")
        under_way = [(np.asarray(e.content.cubes), np.asarray(e.content.b)) for _, e in self._looks(ended=False)]
        decision = self.searcher.decide(under_way)
        if decision.kind == "stop":
            return self._finish(decision.reason)
        self.searcher.taken(decision)
        self.begin_round(self.seq)
        self.seq += 1
        envelope = self.broadcast(self._announcement(decision))
        if decision.kind == "move":
            self.path.append(list(decision.position))
            self._sense()
        else:
            detected = self._detect(decision)
            self.pending[(self.agent_id, self.round)] = envelope
            self.results[(self.agent_id, self.round)] = detected
            self.broadcast(RESULT(seq=self.round, detected=detected))

    def _announcement(self, decision: Decision) -> LOOK | MOVE:
        seq = self.round
        if decision.kind == "move":
            return MOVE(seq=seq, position=decision.position, start_s=decision.start_s, end_s=decision.end_s)
        return LOOK(seq=seq, position=decision.position, pan=decision.look.pan, tilt=decision.look.tilt,
                    zoom=decision.look.zoom, start_s=decision.start_s, end_s=decision.end_s,
                    probability=min(max(decision.probability, 0.0), 1.0), cubes=decision.cubes.tolist(),
                    b=decision.b.tolist())

    # ---- the world ---------------------------------------------------------------------------
    def _sense(self) -> None:
        answer = json.loads(self.client.ask("laser", {"position": list(map(float, self.searcher.position))}))
        self.searcher.sensed(np.asarray(answer["ranges"], dtype=float))

    def _detect(self, decision: Decision) -> bool:
        look = decision.look
        answer = json.loads(self.client.ask("detect", {
            "searcher": self.searcher.index, "look": self.looks, "position": list(decision.position),
            "pan": look.pan, "tilt": look.tilt, "zoom": look.zoom}))
        self.looks += 1
        return bool(answer["detected"])

    def _finish(self, reason: str) -> None:
        self.phase = "done"
        self.broadcast_term(self.searcher.position, round_=self.seq)
        print("FINAL " + json.dumps({
            "id": self.agent_id, "status": "final", "reason": reason, "clock_s": self.searcher.clock,
            "looks": self.looks, "path": self.path, "position": self.path[-1], "sent": self.bus.sent,
            "dropped": self.dropped(),
        }), flush=True)
        self.stop(0)


def main(scenario_path: str, agent_id: str, connect: str, session_id: str, agents: int | None = None,
         seed: int | None = None, config_file: str | None = None) -> int:
    scenario = load_scenario(scenario_path, agents=agents, seed=seed)
    cameras = {camera.id: camera for camera in scenario.cameras}
    if agent_id not in cameras:
        raise InputError(scenario_path, "cameras", f"no camera {agent_id!r}; cameras are {', '.join(cameras)}")
    return SearchAgent(scenario, cameras[agent_id], session_id, connect, config_file=config_file).start()
