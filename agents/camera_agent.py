"""A camera agent process: the negotiation core (agents/negotiation_core.py) carried over Zenoh.

The process fetches its camera's action tables from the scene server, recalls a case if its case base
has one, then feeds the core what happens (messages, presence, the real clock) and does what the core
asks: sends its messages, moves the camera, reports FINAL on stdout and learns the arrangement. It
answers for its pose on the bus (registry/arrangement.py) for as long as it lives; with ``stay`` (a
living session, the default of an agent started by hand) that is until ``vantage stop``, SIGINT or
SIGTERM.
"""
from __future__ import annotations

import json
import logging
import math
import sqlite3
import time
from pathlib import Path

from agents.action import ActionMechanism, SimulatedMechanism
from agents.base import AgentBase
from agents.knowledge import KnowledgeBase
from agents.negotiation_core import Final, Leave, Moved, NegotiationCore, NewRound, Resend, Send, Wake, describe
from agents.settle import starting_action
from casebase.matching import recall
from casebase.store import Case, CaseBase
from protocol import keys
from protocol.exits import EXIT_OK
from protocol.faults import LinkFaults
from protocol.messages import Envelope
from registry.arrangement import Pose, PoseAnswer, StopWatch
from scene.camera_ids import with_camera
from scene.client import SceneClient, SceneError
from scene.event_feed import RevisionWatch
from scene.optics import OpticsModel
from scene.scenario import Camera, Scenario, load_scenario
from scene.signature import Signature
from scene.target_set import TargetSet

log = logging.getLogger(__name__)

FAULT_STREAM = 1


class CameraAgent(AgentBase):
    def __init__(self, scenario: Scenario, camera: Camera, session_id: str, connect: str,
                 mechanism: ActionMechanism | None = None, config_file: str | None = None,
                 case_base: CaseBase | None = None, signature: Signature | None = None, join: bool = False,
                 stay: bool = False):
        negotiation = scenario.spec.negotiation
        optics = OpticsModel.from_spec(camera.optics)
        sensor = {"entry": camera.entry, "fov_deg": round(math.degrees(optics.fov_full_angle), 3),
                  "focus_m": [round(optics.near, 3), round(optics.far, 3)], "body_radius": camera.body_radius,
                  "weight": camera.weight}
        ids = [c.id for c in scenario.cameras]
        # message faults come from their own stream of the seed: injecting them leaves alpha and seniority as they are
        super().__init__(camera.id, session_id, connect, negotiation.liveness_timeout_s, sensor=sensor,
                         config_file=config_file, faults=LinkFaults.from_scenario(scenario.spec.faults),
                         fault_seed=(scenario.seed, ids.index(camera.id), FAULT_STREAM),
                         start_timeout_s=negotiation.start_timeout_s,
                         scenario_faults=scenario.spec.faults)
        self.scenario, self.camera, self.spec, self.join, self.stay = scenario, camera, scenario.utility, join, stay
        self.pose: PoseAnswer | None = None
        self.stop_watch: StopWatch | None = None
        self.revisions: RevisionWatch | None = None
        self.expected = set(ids) - {camera.id}
        self.radius_of = {c.id: c.body_radius for c in scenario.cameras}
        self.mechanism = mechanism or SimulatedMechanism()
        self.case_base, self.signature = case_base, signature
        self.cases: dict[str, int | None] = {"recalled": None, "stored": None}
        """Ids in this agent's case base of the case it started from and the one it stored, for the
        launcher to record what the run cost and saved."""
        self.core: NegotiationCore | None = None

    # ---- lifecycle hooks: events for the core ----------------------------------------------------
    def on_start(self) -> None:
        self.pose = PoseAnswer(self.session, self._pose("negotiating", 0))
        self.stop_watch = StopWatch(self.session, self.session_id, then=lambda: self.stop(self.exit_code),
                                    camera_id=self.agent_id)
        self.revisions = RevisionWatch(self.session, self.session_id)  # before the tables: none is missed
        client = SceneClient(self.session, self.session_id)
        self.await_scene_server(client)
        revision = client.revision()
        neighbours, diameter = None, 0
        if self.scenario.spec.negotiation.protocol == "local":
            neighbours, diameter = self._neighbourhood(client)
            self.expected &= {c.id for c in self.scenario.cameras if c.entry in neighbours}  # round 0 waits for them
        targets = client.targets()
        self.kb = KnowledgeBase.fetch(client, targets, self.camera.entry, self.spec)
        self.tables = self._tables(client, targets, neighbours, {self.camera.entry: self.kb})
        if self.case_base is not None and self.signature is None:
            self.signature = client.signature()
        self.core = NegotiationCore(self.scenario, self.camera, self.kb, self.tables, self.new_msg_id,
                                    self.team_assembled, self._recall(), self.join, self.lease_s,
                                    neighbours, diameter, self.stay)
        self.core.revision = revision
        self._carry(self.core.start(time.monotonic()))

    def _neighbourhood(self, client: SceneClient) -> tuple[frozenset[int], int]:
        """The local protocol's neighbour entries and diameter, as the scene server has them now; the
        broadcasts of their groups heard from here on."""
        entries, diameter = client.neighbours()
        self.bus.listen_nearby(*keys.groups_of(self.camera.entry, entries))
        return entries.get(self.camera.entry, frozenset({self.camera.entry})), diameter

    def _follow_scene(self) -> None:
        """A new scene revision (or several): the tables it changed among those this camera holds patched
        with the rows its notice brought, or fetched again (all, if the target set changed), and given to
        the core. A scene server that cannot answer now is asked again at the next tick."""
        notice = self.revisions.newer_than(self.core.revision)
        if notice is None:
            return
        client = SceneClient(self.session, self.session_id)
        try:
            neighbours, diameter = self.core.neighbours, self.core.diameter
            regrouped = neighbours is not None and (notice.missed or self.camera.entry in notice.regrouped_entries)
            if regrouped:
                neighbours, diameter = self._neighbourhood(client)
            if notice.weights is not None and not notice.targets_changed:  # (else the target set has them)
                self._reweigh(notice.weights)
            held = {c.entry: self.tables[c.id] for c in self.scenario.cameras if c.id in self.tables}
            if not (notice.targets_changed or regrouped or set(held) & set(notice.changed_entries)):
                self.core.revision = notice.revision  # nothing I hold changed: my view is the same
                self.pose.update(self.pose.pose.model_copy(update={"revision": notice.revision}))
                print(f"TOOK {json.dumps({'id': self.agent_id, 'revision': notice.revision})}", flush=True)
                return
            targets = client.targets() if notice.targets_changed else self.kb.targets
            kept = {} if notice.targets_changed else self._kept(held, notice.revision)
            tables = self._tables(client, targets, neighbours, kept)
        except SceneError as error:
            log.warning("scene revision %d not taken yet: %s", notice.revision, error)
            return
        log.info("REVISION %d taken: %s", notice.revision, notice.event)
        self.kb, self.tables = tables[self.agent_id], tables
        self._carry(self.core.scene_changed(notice.revision, self.kb, tables, neighbours, diameter, time.monotonic()))

    def _reweigh(self, weights: dict[str, float]) -> None:
        """The tables held valued with the targets' new weights (no row changes: a weight is no ray)."""
        targets = self.kb.targets.with_weights({n: w for n, w in weights.items() if n in self.kb.targets.names})
        self.tables = {name: kb.with_targets(targets) for name, kb in self.tables.items()}
        self.kb = self.tables[self.agent_id]

    def _kept(self, held: dict[int, KnowledgeBase], upto: int) -> dict[int, KnowledgeBase]:
        """Of the tables ``held`` (by entry), those the revisions past mine up to ``upto`` (which kept the
        target set) leave usable: the unchanged ones, and those whose changed rows came with each notice
        that changed them, patched in order (a moved fixture changes 1-4% of a plant's rows: fetching 64
        cameras' tables whole, or even those rows by a query each, took a second on two cores)."""
        kept = {}
        notices = [n for n in self.revisions.after(self.core.revision) if n.revision <= upto]
        for entry, kb in held.items():
            for notice in notices:
                if entry not in notice.changed_entries or notice.weights is not None:  # a weight changes no row
                    continue
                candidates = notice.changed_candidates.get(entry)
                layout = None if candidates is None else self.revisions.changed_rows(notice.revision, entry)
                kb = None if layout is None else kb.with_rows(candidates, layout)
                if kb is None:
                    break
            if kb is not None:
                kept[entry] = kb
        return kept

    def on_message(self, envelope: Envelope) -> None:
        self._carry(self.core.message(envelope, time.monotonic()))

    def on_tick(self, now: float) -> None:
        self._follow_scene()
        self._carry(self.core.tick(now))

    def on_peer_joined(self, peer: str) -> None:
        self._carry(self.core.peer_joined(peer, time.monotonic()))

    def on_peer_lost(self, peer: str, reason: str) -> None:
        self._carry(self.core.peer_lost(peer, reason, time.monotonic()))

    def on_router_lost(self) -> None:
        self._carry(self.core.router_lost(time.monotonic()))

    def on_stop(self) -> None:
        if self.core is not None and self.core.action is not None:
            self.mechanism.finish(self.agent_id)
        for held in (self.stop_watch, self.revisions, self.pose):
            if held is not None:
                held.close()

    def accepts_sender(self, sender: str) -> bool:
        return sender in self.expected  # a peer whose token has not reached us yet

    def concerns(self, agent_id: str) -> bool:
        return self.core.is_neighbour(agent_id)

    def awaited(self) -> set[str]:
        return self.core.awaited()

    # ---- what the core asks for ------------------------------------------------------------
    def _carry(self, effects: list) -> None:
        for effect in effects:
            if isinstance(effect, Send):
                self.transmit(effect.receiver, effect.content, effect.round, effect.msg_id, effect.epoch)
                for _ in range(effect.copies):
                    self.bus.resend_recent()
            elif isinstance(effect, NewRound):
                self.begin_round(effect.round)
            elif isinstance(effect, Moved):
                self.mechanism.move_to(effect.position, effect.look_at)
                self.pose.update(self._pose("negotiating", self.core.round, position=effect.position,
                                            look_at=effect.look_at, target=self.kb.target_name(self.core.action)))
            elif isinstance(effect, Final):
                self._finish(effect)
            elif isinstance(effect, Resend):
                self.bus.resend_recent(to=effect.receiver)
            elif isinstance(effect, Wake) and not effect.busy:
                self.wake_at = min(effect.at, self.wake_at or effect.at)
            elif isinstance(effect, Wake):
                self.wake_at = effect.at
                print(f"BUSY {json.dumps({'id': self.agent_id, 'until_s': round(effect.at - time.monotonic(), 3)})}",
                      flush=True)
            elif isinstance(effect, Leave):
                self.stop(self.exit_code)
        self.round = self.core.round

    def _finish(self, final: Final) -> None:
        """Report FINAL, then learn the arrangement: a case base that cannot be written (locked, a full
        disk) is a warning and a STORED line that never comes, not a lost report."""
        if final.report is not None:
            report = final.report
            print("FINAL " + json.dumps({**report, "sent": self.bus.sent, "received": self.bus.received,
                                         "dropped": self.dropped(),
                                         "cases": self.cases}), flush=True)
            self.pose.update(self._pose(report["status"], report["round"], position=report["position"],
                                        look_at=report["look_at"], target=report["target"],
                                        inspected=self.kb.facets_of(report["action"]).tolist()))
            learn = final.code == EXIT_OK and not final.refresh
            if learn and self.case_base is not None and self.signature is not None:
                self._learn(report["expected_utility"])
        self.exit_code = final.code  # the process ends at the core's Leave

    def _pose(self, status: str, round_: int, **where) -> Pose:
        """What this camera answers for on the bus (``where``: position, look-at, target, inspected)."""
        return Pose(id=self.agent_id, session=self.session_id, status=status, round=round_,
                    reopenings=0 if self.core is None else self.core.reopenings,
                    revision=0 if self.core is None else self.core.revision, **where)

    def _recall(self) -> int | None:
        """The case base's initial estimate (agents/settle.py starting_action): the stored arrangement
        carried into this scene, settled if this agent can play out the whole team's moves; else its own
        stored position, carried and snapped."""
        if self.case_base is None or self.signature is None:
            return None
        found = recall(self.case_base.cases(), self.signature)
        if found is None:
            return None
        stored = {name: (found.carried(position), target) for name, position, target in found.case.arrangement}
        stored.setdefault(self.agent_id, (found.position, found.case.target))  # a case of old: no arrangement
        weights = {camera.id: camera.weight for camera in self.scenario.cameras}
        action, how = starting_action(self.agent_id, stored, self.tables, {c.id for c in self.scenario.cameras},
                                      found.unmoved(self.signature), self.spec, self.radius_of, weights)
        if action is None:
            log.info("RECALL %s case %d not used (%s)", self.agent_id, found.case.case_id, how)
            return None
        log.info("RECALL %s case at %s -> %s (%s)", self.agent_id, list(found.case.position), describe(self.kb, action), how)
        self.cases["recalled"] = found.case.case_id
        return action

    def _tables(self, client: SceneClient, targets: TargetSet, neighbours: frozenset[int] | None,
                known: dict[int, KnowledgeBase]) -> dict[str, KnowledgeBase]:
        """The action tables this agent knows, by camera (its own included): a camera of its entry has
        its own; in coverage mode, for pair moves, the other entries' are fetched too (under the local
        protocol, its neighbours' only). ``known``: tables by entry that need no fetching."""
        by_entry = dict(known)
        if self.camera.entry not in by_entry:
            by_entry[self.camera.entry] = KnowledgeBase.fetch(client, targets, self.camera.entry, self.spec)
        for camera in self.scenario.cameras:
            wanted = neighbours is None or camera.entry in neighbours
            if camera.entry not in by_entry and self.spec.mode == "coverage" and wanted:
                by_entry[camera.entry] = KnowledgeBase.fetch(client, targets, camera.entry, self.spec)
        return {c.id: by_entry[c.entry] for c in self.scenario.cameras if c.entry in by_entry}

    def _learn(self, utility: float) -> None:
        """Store the final arrangement as a case; say its id on a STORED line, for the launcher to record
        what the run cost."""
        mine, *_ = arrangement = self.core.arrangement()
        try:
            self.cases["stored"] = self.case_base.add(Case(self.signature, mine[1], mine[2], utility,
                                                           tuple(sorted(arrangement))))
        except (sqlite3.Error, OSError) as error:
            log.warning("case base %s: the arrangement is not learned: %s", self.case_base.path, error)
            return
        print("STORED " + json.dumps({"id": self.agent_id, "case": self.cases["stored"]}), flush=True)


def main(scenario_path: str, agent_id: str, connect: str, session_id: str, agents: int | None = None,
         seed: int | None = None, mode: str | None = None, config_file: str | None = None,
         casebase: str | None = None, join: bool = False, protocol: str | None = None, stay: bool = True) -> int:
    # a camera added to the running session has an id past its entry's (scene/camera_ids.py)
    scenario = with_camera(load_scenario(scenario_path, agents=agents, seed=seed, mode=mode, protocol=protocol),
                           agent_id)
    cameras = {camera.id: camera for camera in scenario.cameras}
    case_base = None
    if casebase is not None:
        case_base = CaseBase(Path(casebase) / f"{agent_id}.sqlite")  # one file per agent: no shared writer
    try:
        return CameraAgent(scenario, cameras[agent_id], session_id, connect, config_file=config_file,
                           case_base=case_base, join=join, stay=stay).start()
    finally:
        if case_base is not None:
            case_base.close()
