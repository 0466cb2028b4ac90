"""``vantage simulate``: every camera's negotiation core (agents/negotiation_core.py) in one process, on a
discrete-event virtual clock, for protocol questions a real run would take minutes to answer.

What it models of a real run, and how:

- the feature tables: the scene server's code in-process, through the same table cache; held once for
  every camera (a camera's core gets views of its entry's table, not copies);
- the bus: a message reaches each receiver after a seeded latency (mean + uniform jitter), or not at all
  with probability ``drop``; receivers drop a copy they already have, as the real decoder does;
- an agent's loop: after every event it is handed, its core is ticked, and every ``TICK_S`` of virtual
  time besides, for its timers;
- repairs of lost messages, as agents/base.py does them: a round that stalls sends the recent messages
  again to the peers it waits for (doubling the wait up to a liveness timeout), and a peer heard in a
  later round is PINGed for what it sent (a PING and its ACK, counted as liveness traffic, then its
  recent messages);
- the scenario's faults: message faults (drop, duplicate, delay) join the simulator's own; ``kill``
  removes an agent (its token goes at once); ``pause`` and ``partition`` hold everything to and from the
  agent until they end; a scene server restart changes nothing here (the tables are held in-process);
- presence: a hold longer than the lease makes the agent's token vanish for its peers. In a launched run
  (``launched=True``, as ``vantage run``) the launcher reports the process living, so peers wait for it
  (a slow peer is not a dead one); agents started by hand (``launched=False``) lose it LEAVE_GRACE_S
  later and take it back (READMITTED) when its token returns at the hold's end;
- late joiners: cameras of the scenario that start at a given virtual time as ``vantage agent --join``
  does, unknown to the others until their token appears;
- a living session (``stay``): finished cameras linger (agents/negotiation_core.py) and the simulation
  ends once every camera is finished and nothing is on the way; a ``cut`` parts one side of the team
  from the other for a while (a host's link down): what crosses it is lost, and the tokens across it
  vanish after a lease and come back at its end.

Same scenario and seed, same trace to the byte: every draw comes from one seeded generator, in the
order of a priority queue keyed by (virtual time, sequence).
"""
from __future__ import annotations

import dataclasses
import heapq
import itertools
import logging
import time
from dataclasses import dataclass, field

import numpy as np

from agents.base import LATE_CAP_TIMEOUTS, LEAVE_GRACE_S, TICK_S
from agents.knowledge import KnowledgeBase
from agents.liveness import LivenessMonitor
from agents.negotiation_core import Final, Leave, Moved, NegotiationCore, NewRound, Resend, Send, Wake
from agents.roster import Roster
from protocol.codec import to_wire
from protocol.faults import LinkFaults, kill_round
from protocol.messages import ACK, BROADCAST, PING, Envelope
from protocol.transport import lease_for
from scene.neighbours import neighbour_graph
from scene.camera_ids import next_camera_id, with_camera
from scene.events import AddCameraEvent, StopCameraEvent, describe_event
from scene.problem import Problem
from scene.revision import revise
from scene.scenario import Camera

log = logging.getLogger(__name__)

SIM_STREAM = 2 << 20
"""The last seed word of the simulator's generator (apart from the agents' own seeds)."""
KEEP_ROUNDS = 2
"""Rounds of sent messages an agent keeps to send again (as protocol/bus.py's MessageBus)."""
SESSION = "simulated"


@dataclass(frozen=True)
class Cut:
    """The link between ``side`` (camera ids) and the rest of the team down from ``start_s`` for ``seconds``
    (virtual). ``as_clients``: as a host whose clients lost their router sees it (tests/test_partition.py):
    the side keeps the others' tokens (an agent holds its presence events while it has no router, and a
    token back within the grace was never gone), and what is sent to it is lost for ``late_s`` more after
    the others see its tokens again (its subscribers reach the router after its tokens)."""

    side: frozenset[str]
    start_s: float
    seconds: float
    as_clients: bool = False
    late_s: float = 0.0

    def parts(self, a: str, b: str, now: float) -> bool:
        if (a in self.side) == (b in self.side):
            return False
        end = self.start_s + self.seconds + (self.late_s if b in self.side else 0.0)
        return self.start_s <= now < end


@dataclass(frozen=True)
class Latency:
    mean_ms: float = 1.0
    jitter_ms: float = 0.0

    @classmethod
    def parse(cls, text: str) -> "Latency":
        """``MEAN`` or ``MEAN,JITTER`` in milliseconds (ValueError if not)."""
        parts = [float(p) for p in text.split(",")]
        if not 1 <= len(parts) <= 2 or any(not np.isfinite(p) or p < 0 for p in parts):
            raise ValueError(f"{text!r} is not MEAN[,JITTER] in milliseconds, both >= 0")
        return cls(*parts)


class _Draws:
    """The simulator's seeded draws, taken from its generator a block at a time: the same numbers in the
    same order as a call of ``Generator.random()`` or ``.uniform()`` each (numpy's uniform is ``low +
    (high - low) * random()``), without a call into numpy each (four a delivery were a tenth of a
    simulation's time)."""

    BLOCK = 4096

    def __init__(self, generator: np.random.Generator):
        self._generator, self._block, self._next = generator, [], 0

    def random(self) -> float:
        """Uniform on [0, 1)."""
        if self._next == len(self._block):
            self._block, self._next = self._generator.random(self.BLOCK).tolist(), 0
        self._next += 1
        return self._block[self._next - 1]

    def uniform(self, low: float, high: float) -> float:
        return low + (high - low) * self.random()


def _first_copy(seen: dict[str, bytearray], sender: str, msg_id: int) -> bool:
    """Whether ``msg_id`` of ``sender`` comes for the first time (then it is marked seen)."""
    bits = seen.get(sender)
    if bits is None:
        bits = seen[sender] = bytearray()
    byte, mask = msg_id >> 3, 1 << (msg_id & 7)
    if byte >= len(bits):
        bits.extend(bytes(byte + 1 - len(bits) + len(bits) // 2))  # room for half as many again
    if bits[byte] & mask:
        return False
    bits[byte] |= mask
    return True


@dataclass
class _Agent:
    """What the simulator keeps for one camera beside its core: the carrier's part of agents/base.py."""

    core: NegotiationCore
    ids: itertools.count = field(default_factory=itertools.count)
    seen: dict = field(default_factory=dict)
    """sender -> the msg_ids received from it, a bit an id (a sender numbers its messages from 0): a
    second copy is a duplicate. Sets of the ids were a third of what a camera held in a 256-camera
    simulation (222 of 624 KiB); bytes are ~1/40 of that."""
    recent: list = field(default_factory=list)
    """(epoch, receiver, envelope) it sent in the last KEEP_ROUNDS rounds."""
    sent: int = 0
    received: int = 0
    duplicates: int = 0
    alive: bool = True
    started: bool = False
    """Its core has started: before, nothing reaches it (a joiner's subscriber is not declared yet)."""
    held_until: float = 0.0
    """Paused or cut off until then: nothing reaches it or leaves it before."""
    final: dict | None = None
    left: bool = False
    """Its process has ended (after its FINAL it lingers until its neighbours have: NegotiationCore's Leave)."""
    stall: tuple = (0, 0.0, 0.0)
    """(round, since when, wait before the next resend)."""
    latest_round: dict = field(default_factory=dict)
    """The latest round each peer has broadcast in."""
    furthest: int = -1
    """The latest of those: while it is not past this agent's round, no peer is ahead (a tick's question)."""
    pulled: set = field(default_factory=set)
    ahead_since: dict = field(default_factory=dict)
    """When each awaited peer was first heard in a later round than this agent's."""
    liveness: LivenessMonitor | None = None
    """Suspicion of quiet peers it waits for (agents/liveness.py, the agents' own)."""
    awaited: set = field(default_factory=set)
    """The peers it waited for at its last tick: their silence counts, the others' does not."""


class Simulation:
    """The cores of every camera of ``problem`` on one virtual clock."""

    def __init__(self, problem: Problem, latency: Latency = Latency(), drop_p: float = 0.0, seed: int = 0,
                 joiners: dict[str, float] | None = None, launched: bool = True, stay: bool = False,
                 cut: Cut | None = None):
        self.problem, self.scenario = problem, problem.scenario
        self.joiners = dict(joiners or {})
        """camera id -> the virtual time it joins the running negotiation at."""
        unknown = sorted(set(self.joiners) - {c.id for c in self.scenario.cameras})
        if unknown:
            raise ValueError(f"joiners {unknown} are not cameras of {self.scenario.path}")
        self.launched, self.stay, self.cut = launched, stay, cut
        self._pending = 0
        """Events on the queue other than ticks: none, with every camera finished, is a settled session."""
        self.graph = neighbour_graph(problem) if problem.scenario.spec.negotiation.protocol == "local" else None
        """Local protocol: who hears whom (a broadcast reaches the sender's neighbours only)."""
        spec = self.scenario.spec
        message_faults = LinkFaults.from_scenario(spec.faults)
        self.drop_p = 1.0 - (1.0 - drop_p) * (1.0 - message_faults.drop_p)
        self.duplicate_p = message_faults.duplicate_p
        self.latency, self.extra_delay_ms = latency, message_faults.delay_ms
        self.rng = _Draws(np.random.default_rng([self.scenario.seed, seed, SIM_STREAM]))
        self.liveness_s = spec.negotiation.liveness_timeout_s
        self.queue: list = []
        self._order = itertools.count()
        self.now = 0.0
        self.final_at = 0.0
        """When the last FINAL was reported (the cameras linger a little after it)."""
        self.messages: list[dict] = []
        self._recorded: set = set()
        self._last_arrival: dict[tuple[str, str], float] = {}
        """(sender, receiver) -> when the last message on that link arrives: a leaver's token goes after it."""
        self._roster_of: tuple = (None, None)
        """(the scenario, its roster): :meth:`_roster`."""
        self.agents = self._agents()
        self._names_in_order: list[str] = []
        self._first_running = 0
        self._watched: str | None = None
        self.revision = 0
        """The scene revision (scene/revision.py); every event makes one."""
        self._faults = [f for f in spec.faults if f.kind in ("kill", "pause", "partition")]
        self._fired: set[int] = set()
        """Indices in _faults of the faults done."""

    def _agents(self) -> dict[str, _Agent]:
        self.tables_by_entry = {entry: KnowledgeBase.of_entry(self.problem, entry) for entry in self.problem.models}
        return {camera.id: self._agent(camera, join=camera.id in self.joiners) for camera in self.scenario.cameras}

    def _agent(self, camera: Camera, join: bool) -> _Agent:
        agent = _Agent(core=None, liveness=LivenessMonitor(self.liveness_s))
        neighbours, diameter = self._neighbourhood(camera)
        agent.core = NegotiationCore(self.scenario, camera, self.tables_by_entry[camera.entry], self._tables_of(camera),
                                     lambda a=agent: next(a.ids), self._assembled(agent, camera.id), join=join,
                                     lease_s=lease_for(self.liveness_s), neighbours=neighbours, diameter=diameter,
                                     stay=self.stay, roster=self._roster())
        return agent

    def _roster(self) -> Roster:
        """The scenario's cameras, one look-up for all the cores (made anew when a camera is added)."""
        if self._roster_of[0] is not self.scenario:
            self._roster_of = (self.scenario, Roster.of(self.scenario))
        return self._roster_of[1]

    def _neighbourhood(self, camera: Camera) -> tuple[frozenset[int] | None, int]:
        """The local protocol's neighbour entries and diameter of ``camera`` (None, 0: the global protocol)."""
        if self.graph is None:
            return None, 0
        return self.graph.entries[camera.entry], self.graph.diameter

    def _tables_of(self, camera: Camera) -> dict[str, KnowledgeBase]:
        """As an agent fetches them: its own entry's table, its peers' only in coverage mode (pair moves)."""
        roster = self._roster()
        held = {camera.id, *(self._peers_of(camera.id) if self.scenario.utility.mode == "coverage" else ())}
        # in the scenario's order, as a pass over the whole team gave them (that pass was N^2 to set up)
        return {name: self.tables_by_entry[roster.entry_of[name]]
                for name in sorted(held & roster.index_of.keys(), key=roster.index_of.__getitem__)}

    def _peers_of(self, name: str):
        """The cameras ``name`` hears and is heard by: its neighbours (local protocol) or everyone."""
        if self.graph is not None:
            return self.graph.neighbours[name]
        return [c.id for c in self.scenario.cameras if c.id != name]

    def _assembled(self, agent: _Agent, name: str):
        """Round 0 may begin: every camera is here, or those missing have been waited for long enough."""
        expected = set(self._peers_of(name)) - set(self.joiners)
        start_timeout = self.scenario.spec.negotiation.start_timeout_s
        return lambda since, now: expected <= agent.core.peers or now - since > start_timeout

    # ---- the clock ---------------------------------------------------------------------------
    def _at(self, when: float, kind: str, agent: str, payload=None) -> None:
        self._pending += kind != "tick"
        heapq.heappush(self.queue, (when, next(self._order), kind, agent, payload))

    def stop_at(self, name: str, when: float) -> None:
        """Stop camera ``name`` at virtual time ``when`` (a living session's camera taken away)."""
        self._at(when, "stop", name)

    def _settled(self) -> bool:
        """A living session at rest: every camera alive has finished, and nothing is on the way."""
        return not self._pending and all(a.final is not None and a.core.at_rest()
                                         for a in self.agents.values() if a.alive and a.started)

    def run(self, progress=None, deadline_s: float | None = None) -> dict[str, dict | None]:
        """Until every agent has ended (a living session: until it is at rest); each one's FINAL report
        (None: it was killed)."""
        limit = self.scenario.spec.negotiation.timeout_s + 30.0 if deadline_s is None else deadline_s
        starting = [name for name in self.agents if name not in self.joiners]
        for name in starting:
            self.agents[name].started = True
            self._carry(name, self.agents[name].core.start(0.0))
        for name in starting:
            for peer in self._peers_of(name):
                if peer not in self.joiners:
                    self._token(name, peer)
        for name in starting:
            self._at(0.0, "tick", name)
        for name, when in sorted(self.joiners.items(), key=lambda item: (item[1], item[0])):
            self._at(when, "start", name)
        for fault in self._faults:
            if fault.after_s is not None:
                self._at(fault.after_s, "fault", fault.agent, fault)
        if self.cut is not None:
            self._schedule_cut(self.cut)
        return self._loop(limit, progress)

    def resume(self, progress=None) -> dict[str, dict | None]:
        """A living session after an event (:meth:`apply`): on until it is at rest again."""
        return self._loop(self.now + self.scenario.spec.negotiation.timeout_s + 30.0, progress)

    def _loop(self, limit: float, progress) -> dict[str, dict | None]:
        events = 0
        while self.queue and self._anyone_running():
            item = heapq.heappop(self.queue)
            when, _, kind, name, payload = item
            if when > limit:
                heapq.heappush(self.queue, item)
                break
            self.now = when
            if self.stay and kind == "tick" and name == self._watch() and self._settled():
                heapq.heappush(self.queue, item)  # its ticks go on after the next event
                break
            self._pending -= kind != "tick"
            self._handle(kind, name, payload)
            events += 1
            if progress is not None and events % 5000 == 0:
                progress(self)
        # a living session's camera that is gone holds no place in it, as its launcher writes it
        return {name: None if self.stay and not agent.alive else agent.final for name, agent in self.agents.items()}

    def _anyone_running(self) -> bool:
        """Whether some camera is alive and has not left. None comes back once gone, and new ones come last:
        the scan goes on from the first one running when last asked (a scan of every camera an event was
        a twentieth of a 1,024-camera simulation)."""
        names = self._names_in_order
        if len(names) != len(self.agents):
            names = self._names_in_order = list(self.agents)
        while self._first_running < len(names):
            agent = self.agents[names[self._first_running]]
            if agent.alive and not agent.left:
                return True
            self._first_running += 1
        return False

    def _watch(self) -> str | None:
        """The camera on whose ticks the session is checked for rest: the first one alive (one check a tick
        of the team, not one a camera's tick)."""
        if self._watched is None or not self.agents[self._watched].alive or self.agents[self._watched].left:
            self._watched = next((n for n, a in self.agents.items() if a.alive and not a.left and a.started), None)
        return self._watched

    # ---- events of a living session ------------------------------------------------------------
    def apply(self, event) -> dict:
        """Apply ``event`` (scene/events.py) now, to a session at rest; then :meth:`resume`. What it did:
        the revision, its line, the cameras told of it (a scene event) or stopped or added. InputError for
        a scene event that cannot be, ValueError for an unknown camera (the session unharmed)."""
        record = {"revision": self.revision + 1, "event": describe_event(event), "at_s": round(self.now, 3)}
        if isinstance(event, StopCameraEvent):
            agent = self.agents.get(event.camera)
            if agent is None or not agent.alive or agent.left:
                raise ValueError(f"no running camera {event.camera!r}")
            self._kill(event.camera)
            record["cameras"] = [event.camera]
        elif isinstance(event, AddCameraEvent):
            record["cameras"] = [self._add_camera(event.like)]
        else:
            revision = revise(self.problem, event, self.revision + 1)
            record |= {"changed_entries": sorted(revision.changed), "recomputed_candidates": revision.recomputed,
                       "cameras": self._revise(revision)}
        self.revision += 1
        return record

    def _revise(self, revision) -> list[str]:
        """The scene server's revision, taken by the cameras that hold a changed table (all, if the target
        set changed) or whose neighbourhood changed; the cameras told."""
        self.problem = revision.problem
        before = self.graph
        if before is not None:
            self.graph = neighbour_graph(self.problem)
        changed = set(self.problem.models) if revision.targets_changed else set(revision.changed)
        if revision.weights is not None:  # every table valued anew, as each camera does with the notice's weights
            targets = self.problem.scene.targets
            self.tables_by_entry = {e: kb.with_targets(targets) for e, kb in self.tables_by_entry.items()}
        for entry in changed if revision.weights is None else ():
            self.tables_by_entry[entry] = KnowledgeBase.of_entry(self.problem, entry)
        entry_of = {c.id: c.entry for c in self.scenario.cameras}
        told = []
        for camera in self.scenario.cameras:
            agent = self.agents[camera.id]
            if not agent.alive or agent.left or not agent.started:
                continue
            # as the scene server says them: a changed neighbourhood, or every camera if the diameter changed
            regrouped = before is not None and (before.neighbours[camera.id] != self.graph.neighbours[camera.id]
                                                or before.diameter != self.graph.diameter)
            if not (regrouped or {entry_of[n] for n in agent.core.tables} & changed):
                continue
            told.append(camera.id)
            neighbours, diameter = self._neighbourhood(camera)
            self._carry(camera.id, agent.core.scene_changed(revision.number, self.tables_by_entry[camera.entry],
                                                            self._tables_of(camera), neighbours, diameter, self.now))
            for peer in self._peers_of(camera.id) if regrouped else ():  # new neighbours: their tokens are heard now
                if self.agents[peer].started:
                    self._token(camera.id, peer)
        return told

    def _add_camera(self, like: str) -> str:
        """One more camera of ``like``'s entry, joining now as ``vantage agent --join`` does; its id."""
        name = next_camera_id(self.scenario, like, set(self.agents))
        self.scenario = with_camera(self.scenario, name)
        self.problem = dataclasses.replace(self.problem, scenario=self.scenario)
        if self.graph is not None:
            self.graph = neighbour_graph(self.problem)
        self.joiners[name] = self.now
        self.agents[name] = self._agent(self.scenario.cameras[-1], join=True)
        self._at(self.now, "start", name)
        return name

    def _handle(self, kind: str, name: str, payload) -> None:
        agent = self.agents[name]
        if not agent.alive or agent.left or not (agent.started or kind == "start"):
            return
        if kind == "fault":
            self._fault(name, payload)
            return
        if kind == "stop":
            self._kill(name)
            return
        if self.now < agent.held_until:  # paused or cut off: it all waits until then
            self._at(agent.held_until, kind, name, payload)
            return
        if kind == "start":
            self._join(name, agent)
            return
        if kind == "deliver":
            self._receive(name, agent, payload)
        elif kind == "joined":
            self._token(name, payload)
        elif kind == "lost":
            agent.liveness.forget(payload)
            if payload in agent.core.peers:
                self._carry(name, agent.core.peer_lost(payload, "liveliness token vanished", self.now))
        if not agent.left:
            self._timers(name, agent)
            self._carry(name, agent.core.tick(self.now))
        if kind == "tick" and not agent.left:
            self._at(self.now + TICK_S, "tick", name)

    def _token(self, name: str, peer: str) -> None:
        """``name`` sees ``peer``'s liveliness token (again)."""
        agent = self.agents[name]
        if agent.alive and self.agents[peer].alive and peer not in agent.core.peers:
            agent.liveness.heard(peer, self.now)
            self._carry(name, agent.core.peer_joined(peer, self.now))

    def _join(self, name: str, agent: _Agent) -> None:
        """A late joiner starts: it sees the live peers' tokens at once, they see its own a latency later."""
        agent.started = True
        self._carry(name, agent.core.start(self.now))
        for peer in self._peers_of(name):
            other = self.agents[peer]
            if other.started and other.alive and not other.left:
                self._token(name, peer)
                self._at(self.now + self._hop_s, "joined", peer, name)
        self._at(self.now, "tick", name)

    def _receive(self, name: str, agent: _Agent, envelope: Envelope) -> None:
        if not _first_copy(agent.seen, envelope.sender, envelope.msg_id):
            agent.duplicates += 1
            return
        agent.received += 1
        if envelope.sender in agent.awaited:
            agent.liveness.heard(envelope.sender, self.now)
        if envelope.receiver == BROADCAST:
            agent.latest_round[envelope.sender] = max(agent.latest_round.get(envelope.sender, 0), envelope.round)
            agent.furthest = max(agent.furthest, envelope.round)
        if envelope.type == "PING":
            self._answer_ping(name, agent, envelope)
            return
        self._carry(name, agent.core.message(envelope, self.now))

    # ---- the carrier's part ------------------------------------------------------------------
    def _carry(self, name: str, effects: list) -> None:
        agent = self.agents[name]
        for effect in effects:
            if not agent.alive:
                return
            if isinstance(effect, Send):
                envelope = Envelope(msg_id=effect.msg_id, sender=name, receiver=effect.receiver, session=SESSION,
                                    round=effect.round, content=effect.content)
                self._send(name, agent, envelope, effect.epoch)
                for _ in range(effect.copies):
                    self._resend(name, agent)
            elif isinstance(effect, NewRound):
                self._new_round(name, effect.round)
            elif isinstance(effect, Final):
                agent.final = None if effect.report is None else {
                    **effect.report, "sent": agent.sent, "received": agent.received,
                    "dropped": {"duplicate": agent.duplicates},
                    "cases": {"recalled": None, "stored": None}}
                self.final_at = self.now
            elif isinstance(effect, Resend):
                self._resend(name, agent, to=effect.receiver)
            elif isinstance(effect, Wake):
                self._at(effect.at, "wake", name)
            elif isinstance(effect, Leave):
                agent.left = True
                self._leave(name, LEAVE_GRACE_S)  # its process ends: its token goes
            elif not isinstance(effect, Moved):
                raise TypeError(f"the core asked for {effect!r}")

    def _send(self, name: str, agent: _Agent, envelope: Envelope, epoch: int, timed: bool = False) -> None:
        agent.sent += 1
        agent.recent = [entry for entry in agent.recent if entry[0] > epoch - KEEP_ROUNDS]
        if not timed:
            agent.recent.append((max(epoch, envelope.round), envelope.receiver, envelope))
        self._transmit(name, envelope)

    def _transmit(self, name: str, envelope: Envelope, to: str | None = None) -> None:
        """Put one copy on the wire (to every live peer for a broadcast), with drops, copies and latency."""
        record = (envelope.sender, envelope.msg_id)
        if record not in self._recorded:  # the trace is what the bus carried, once a message
            self._recorded.add(record)
            self.messages.append(to_wire(envelope))
        receivers = [to] if to is not None else (
            self._peers_of(name) if envelope.receiver == BROADCAST else [envelope.receiver])
        for receiver in receivers:
            if receiver not in self.agents or self.rng.random() < self.drop_p:
                continue
            if self.cut is not None and self.cut.parts(name, receiver, self.now):
                continue
            copies = 1 + int(self.rng.random() < self.duplicate_p)
            for _ in range(copies):
                arrival = self._arrival(name, receiver)
                link = (name, receiver)
                self._last_arrival[link] = max(self._last_arrival.get(link, 0.0), arrival)
                self._at(arrival, "deliver", receiver, envelope)

    @property
    def _hop_s(self) -> float:
        """The mean latency, seconds: how long after its cause a token's change reaches a peer."""
        return self.latency.mean_ms / 1000.0

    def _arrival(self, sender: str, receiver: str) -> float:
        delay_ms = self.latency.mean_ms + self.rng.uniform(0.0, self.latency.jitter_ms)
        delay_ms += self.rng.uniform(*self.extra_delay_ms)
        leaves = max(self.now, self.agents[sender].held_until)  # a cut-off sender's bytes wait in the link
        return leaves + delay_ms / 1000.0

    def _resend(self, name: str, agent: _Agent, to: str | None = None) -> None:
        """What it sent in its recent rounds again: to one peer (what went to it or to all), or the broadcasts."""
        for _, receiver, envelope in agent.recent:
            if receiver in (BROADCAST, to):
                self._transmit(name, envelope, to)

    def _answer_ping(self, name: str, agent: _Agent, ping: Envelope) -> None:
        ack = Envelope(msg_id=agent.core.new_msg_id(), sender=name, receiver=ping.sender, session=SESSION,
                       round=ping.round, content=ACK(in_reply_to=ping.msg_id))
        self._send(name, agent, ack, agent.core.round, timed=True)
        self._resend(name, agent, to=ping.sender)

    def _timers(self, name: str, agent: _Agent) -> None:
        """A stalled round sends its recent messages again to whom it waits for; a peer heard in a later
        round is PINGed, once a round, for what it sent; a peer it waits for and that stays quiet is
        PINGed as its liveness monitor says (agents/base.py's repairs, on the virtual clock)."""
        round_, since, wait = agent.stall
        awaited = agent.core.awaited()  # of its peers only
        # asked after every delivery: subset tests first, a set made only when something changed
        if not awaited <= agent.awaited:
            for peer in awaited - agent.awaited:
                agent.liveness.quiet_is_normal(peer, self.now)
        progressed = not agent.awaited <= awaited
        agent.awaited = awaited
        for peer in agent.liveness.due(self.now, awaited):
            self._ping(name, agent, peer)
        if round_ != agent.core.round:
            agent.stall = (agent.core.round, self.now, self.liveness_s / 4)
            agent.pulled.clear()
            agent.ahead_since.clear()
            return
        if progressed:
            agent.stall = (round_, self.now, wait)
        elif awaited and self.now - since > wait:
            for peer in sorted(awaited):
                self._resend(name, agent, to=peer)
            agent.stall = (round_, self.now, min(2 * wait, LATE_CAP_TIMEOUTS * self.liveness_s))
        if agent.furthest <= round_ and not agent.ahead_since:
            return  # nobody heard ahead: nothing to pull
        unpulled = awaited - agent.pulled
        ahead = sorted(p for p in unpulled if agent.latest_round.get(p, -1) > round_) if agent.furthest > round_ else []
        for peer in [p for p in agent.ahead_since if p in unpulled and p not in ahead]:
            del agent.ahead_since[peer]
        for peer in ahead:
            # half a timeout after the evidence: a reply it sent before its later broadcast may still come
            if self.now - agent.ahead_since.setdefault(peer, self.now) >= self.liveness_s / 2:
                agent.pulled.add(peer)
                self._ping(name, agent, peer)

    def _ping(self, name: str, agent: _Agent, peer: str) -> None:
        ping = Envelope(msg_id=agent.core.new_msg_id(), sender=name, receiver=peer, session=SESSION,
                        round=agent.core.round, content=PING())
        self._send(name, agent, ping, agent.core.round, timed=True)

    # ---- process faults ------------------------------------------------------------------------
    def _new_round(self, name: str, round_: int) -> None:
        if round_ == kill_round(self.scenario.spec.faults, name):
            self._kill(name)
        for index, fault in enumerate(self._faults):  # a pause or a cut at a round: the victim's own, as it begins it
            if fault.round == round_ and fault.kind != "kill" and fault.agent == name and index not in self._fired:
                self._fired.add(index)
                self._fault(fault.agent, fault)

    def _fault(self, name: str, fault) -> None:
        if fault.kind == "kill":
            self._kill(name)
        else:  # pause or partition: everything to and from it waits until the end
            agent = self.agents[name]
            agent.held_until = max(agent.held_until, self.now + fault.seconds)
            log.info("fault: %s %s for %g s (virtual)", fault.kind, name, fault.seconds)
            lease = lease_for(self.liveness_s)
            if not self.launched and fault.seconds > lease + LEAVE_GRACE_S:
                # no launcher vouches for it: its token's end, unless it comes back within the grace (a
                # flap), is a leave; its return a join
                self._leave(name, lease + LEAVE_GRACE_S)
                for peer in self._peers_of(name):
                    self._at(agent.held_until + self._hop_s, "joined", peer, name)

    def _schedule_cut(self, cut: Cut) -> None:
        """Across the cut, the tokens vanish a lease (and the grace) after it begins, if no launcher vouches
        for the cameras, and come back as it ends."""
        if self.launched or cut.seconds <= lease_for(self.liveness_s) + LEAVE_GRACE_S:
            return
        gone, back = cut.start_s + lease_for(self.liveness_s) + LEAVE_GRACE_S, cut.start_s + cut.seconds + self._hop_s
        for name in self.agents:
            if cut.as_clients and name in cut.side:
                continue
            for peer in self._peers_of(name):
                if (name in cut.side) != (peer in cut.side):
                    self._at(gone, "lost", name, peer)
                    self._at(back, "joined", name, peer)

    def _kill(self, name: str) -> None:
        agent = self.agents[name]
        if not agent.alive:
            return
        agent.alive = False
        log.info("fault: kill %s at %.3f s (virtual)", name, self.now)
        self._leave(name, 0.0)  # its socket closes: its token vanishes at once

    def _leave(self, name: str, after_s: float) -> None:
        """``name``'s token vanishes for every other camera ``after_s`` from now (plus a latency), and
        after what it sent that camera: the token's end comes over the same link as its messages."""
        for peer in self._peers_of(name):
            gone = max(self.now + after_s + self._hop_s, self._last_arrival.get((name, peer), 0.0))
            self._at(gone, "lost", peer, name)


def simulate(problem: Problem, latency: Latency, drop_p: float, seed: int, progress=None) -> tuple[dict, list, float]:
    """(finals, messages, virtual seconds to the last FINAL) of a simulated negotiation of ``problem``."""
    simulation = Simulation(problem, latency, drop_p, seed)
    started = time.perf_counter()
    finals = simulation.run(progress)
    log.info("simulated %d cameras: %.3f s virtual in %.2f s", len(finals), simulation.final_at,
             time.perf_counter() - started)
    return finals, simulation.messages, simulation.final_at


def _progress_line():
    """Where a long simulation is, on a terminal: virtual time, the furthest round, agents done."""
    from launch.status_line import StatusLine

    line = StatusLine(final_elsewhere=False)

    def show(simulation: Simulation) -> None:
        if line.due(False):
            done = sum(a.final is not None or not a.alive for a in simulation.agents.values())
            furthest = max(a.core.round for a in simulation.agents.values())
            line.show(f"simulating: {simulation.now:.2f} s virtual, round {furthest}, {done}/{len(simulation.agents)} "
                      f"cameras done, {len(simulation.messages)} messages", False)
    return show


def run_simulation(scenario_path: str, out: str, agents: int | None = None, seed: int | None = None,
                   mode: str | None = None, latency: Latency = Latency(), drop_p: float = 0.0, progress=None,
                   protocol: str | None = None) -> int:
    """``vantage simulate``: the negotiation of the scenario simulated; writes OUT/result.json (as a run's,
    with ``"simulated": true``, the virtual negotiation time and the wall time) and OUT/trace.jsonl; the
    exit code a run would give."""
    from launch.negotiation import build_result, report_outcome
    from launch.recorder import write_trace
    from protocol.exits import EXIT_OK, EXIT_UNCONVERGED
    from scene.output import check_output_file, check_output_folder, write_json
    from scene.problem import build_problem
    from scene.scenario import load_scenario

    folder = check_output_folder(out, "--out")
    for name in ("result.json", "trace.jsonl"):
        check_output_file(folder / name, "--out")
    scenario = load_scenario(scenario_path, agents=agents, seed=seed, mode=mode, protocol=protocol)
    problem = build_problem(scenario)
    problem.agents_tables(progress)
    started = time.perf_counter()
    finals, messages, virtual_s = simulate(problem, latency, drop_p, scenario.seed, _progress_line() if progress else None)
    wall_s = time.perf_counter() - started
    survivors = [f for f in finals.values() if f is not None]
    converged = bool(survivors) and all(f["status"] == "final" for f in survivors)
    result = build_result(problem, scenario, {c.id: None for c in scenario.cameras}, finals, messages, converged,
                          virtual_s)
    converged = report_outcome(result, finals, converged)
    result |= {"simulated": True, "virtual_negotiation_time_s": round(virtual_s, 3), "wall_time_s": round(wall_s, 3),
               "simulation": {"latency_ms": [latency.mean_ms, latency.jitter_ms], "drop": drop_p},
               "run": {"scenario_file": str(scenario.path.resolve()), "agents_override": agents}}
    folder.mkdir(parents=True, exist_ok=True)
    write_trace(folder / "trace.jsonl", messages)
    write_json(folder / "result.json", result)
    return EXIT_OK if converged else EXIT_UNCONVERGED
