"""The negotiation of one camera (thesis 4.7) in synchronous rounds, as a core without I/O.

Round 0: every agent takes its selfish best action and broadcasts FVL. Round
r >= 1 starts once every live peer's status of round r - 1 (FVL, ALU or FP)
has arrived, so every decision sees the same messages whatever the timing:
messages of later rounds wait in a buffer until their round comes. In each
round an agent

- resolves conflicts (SPEC 3.6) by confidence (eqs 4.8-4.10); a conflict that
  persists is settled by seniority (RNR/RND): the least senior moves, or, if
  it cannot, NAKs the most senior, who must move next;
- otherwise moves only if it is the round's designated mover: the agent with
  the largest reported gain above phi in the previous round (one mover per
  round keeps the others' information exact);
- sends FVL when it moves, ALU when it could gain more than phi (or is in
  conflict), FP when it cannot improve.

FPs are answered ACK by agents that sent FP in the same round and NAK by the
others; each (asker, position) gets at most one NAK and one ACK, and never a
NAK after its ACK (a later change of mind shows in the status messages). When every live agent sent FP in one
round, each waits for all ACKs of its FP and sends TERM.

The core is fed events (:meth:`NegotiationCore.start`, ``message``, ``tick``, ``peer_joined``,
``peer_lost``, ``router_lost``) with the time they happen at, and answers each with the effects it
asks for, in order: :class:`Send` (a message, with its msg_id), :class:`NewRound` (before anything of
that round is sent), :class:`Moved` (a new pose for the action mechanism) and :class:`Final` (the end
and its report). It never touches Zenoh, a clock, stdout or a file: the camera agent process
(agents/camera_agent.py) carries its effects over Zenoh; ``vantage simulate`` over a virtual clock.
"""
from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from agents.action_history import ActionHistory
from agents.decision import Evaluation, PairMove, best_pair_move, confidence, evaluate_actions
from agents.facet_marks import marked
from agents.greetings import Greetings
from agents.knowledge import KnowledgeBase
from agents.mental_model import MentalModel
from agents.round_buffer import RoundBuffer
from agents.roster import Roster
from agents.scene_change import action_at, reread
from agents.settle import snap
from protocol.exits import EXIT_INFRA, EXIT_OK, EXIT_UNCONVERGED
from protocol.messages import ACK, ALU, BROADCAST, FP, FVL, NAK, RND, RNR, STATUS_TYPES, TERM, TERM_COPIES, Envelope
from scene.camera_ids import camera_entry
from scene.conflict import conflict, conflict_limit
from scene.scenario import Camera, Scenario
from scene.types import BoolArray, FloatArray, IntArray

log = logging.getLogger(__name__)

MAX_PAIR_MOVES = 2
"""Pair moves one agent may lead: among many agents another may answer a pair move's dip before the
partner does, so that the pair's gain never comes; with few of them the negotiation still ends."""


class Phase(Enum):
    WAITING = "waiting"
    """For the team (round 0 waits for every expected camera), or a late joiner for its welcomes."""
    NEGOTIATING = "negotiating"
    FINISHING = "finishing"
    """Every live agent sent FP in one round: waiting for the ACKs of my FP, then TERM."""
    DONE = "done"


@dataclass
class Status:
    kind: str
    gain: float = 0.0
    proposal: int | None = None


@dataclass(frozen=True)
class Send:
    """Send ``content`` to ``receiver`` (BROADCAST: to all) as message ``msg_id`` of ``round``; ``epoch``
    is the sender's round when it was sent (a reply carries the round of what it answers). ``copies``:
    the recent broadcasts are sent again this many times after it (TERM)."""

    receiver: str
    content: object
    round: int
    msg_id: int
    epoch: int
    copies: int = 0


@dataclass(frozen=True)
class NewRound:
    round: int


@dataclass(frozen=True)
class Moved:
    position: tuple[float, float, float]
    look_at: tuple[float, float, float]


@dataclass(frozen=True)
class Final:
    """The end: exit ``code``, what stopped it, and the report (FINAL's fields the core knows).
    ``refresh``: a lingering camera's report again, its view of the others changed (a living session);
    nothing new to learn."""

    code: int
    report: dict
    refresh: bool = False


@dataclass(frozen=True)
class Leave:
    """The process may end (its token goes): every neighbour has finished (sent TERM) or gone, or this
    camera stopped. A finished camera lingers until then, answering pulls: a token's end may overtake
    the TERM before it (seen at 64 cameras on 2 cores: the neighbour dropped the camera's place and
    moved into it for a round), and a TERM lost with all its copies is pulled again."""


@dataclass(frozen=True)
class Resend:
    """Send again, as copies, what went lately to ``receiver`` or to all: a lingering camera's TERM, every
    half lease, to each neighbour that has not finished (it may have lost every copy, and with no later
    message of mine it has no cause to pull)."""

    receiver: str


@dataclass(frozen=True)
class Wake:
    """Tick the core at ``at`` (the carrier's clock, seconds), not only at its usual pace: a deferred
    re-entry's moment (a living session; ``busy``: the carrier says so, as the session is not at rest), or
    a greeting's time to go again."""

    at: float
    busy: bool = True


LINGER_LEASES = 10
"""The longest a finished camera lingers, in leases: a neighbour that never finishes nor goes (a bug, a
stuck process the launcher still reports as living) does not keep it for ever."""


FORGET_EVERY = 8
"""Rounds between two prunings of what the mental model keeps of past rounds (a pass over the
neighbourhood: every round it would cost more than it frees)."""


REENTRY_S = 0.5
"""Seconds: the scale of a deferred re-entry's wait (:meth:`NegotiationCore._defer_reentry`), far above a
message's way across a cell's network, far below a negotiation's."""


@dataclass
class Effects:
    """What the core asks for, in order; drained by its carrier after every event."""

    items: list = field(default_factory=list)

    def drain(self) -> list:
        items, self.items = self.items, []
        return items


def describe(kb: KnowledgeBase, action: int) -> str:
    """An action as a log line says it: where, looking at which target."""
    return f"{[round(float(v), 4) for v in kb.position(action)]} looking at {kb.target_name(action)}"


class NegotiationCore:
    """One camera's negotiation. ``kb``: its own knowledge base; ``tables``: the action tables it knows
    by camera (its own included); ``new_msg_id``: the carrier's message numbering (PINGs share it);
    ``assembled(since, now)``: whether round 0 may begin (every expected camera is here, or those
    missing will not come)."""

    def __init__(self, scenario: Scenario, camera: Camera, kb: KnowledgeBase, tables: dict[str, KnowledgeBase],
                 new_msg_id: Callable[[], int], assembled: Callable[[float, float], bool],
                 initial_action: int | None = None, join: bool = False, lease_s: float = 6.0,
                 neighbours: frozenset[int] | None = None, diameter: int = 0, stay: bool = False,
                 roster: Roster | None = None):
        negotiation = scenario.spec.negotiation
        roster = Roster.of(scenario) if roster is None else roster
        self.local = negotiation.protocol == "local"
        self.simultaneous = self.local and scenario.utility.mode == "coverage"
        """Neighbours whose moves touch no common facet move in the same round (coverage points add up
        over facets, so such moves' gains are exact together; thesis points do not)."""
        if self.local and neighbours is None:
            raise ValueError("the local protocol needs the camera's neighbours (scene/neighbours.py)")
        self.neighbours, self.diameter = neighbours, diameter
        """Local protocol: the camera entries whose cameras this one hears and is heard by (a camera of an
        entry it does not know, started by hand elsewhere, counts as a neighbour), and the hops its
        termination waits for (an upper bound on the neighbour graph's diameter)."""
        self.entry_of, self.radius_of = roster.entry_of, roster.radius_of
        """By camera id: its entry, its body radius (metres); the roster's (``roster``: shared by the cores of a
        simulation) until a camera it does not list is met."""
        self._met_own = False
        self._team_near: tuple = (None, False)
        """(key, whether every entry known is a neighbour's): asked at every FP, cached while the key holds."""
        self._widest: tuple = (None, 0.0)
        """(key, the largest body radius known): asked at every evaluation."""
        self.stay = stay
        """A living session: once finished, this camera lingers until it is stopped, not until its
        neighbours have finished."""
        self.living = stay and self.local
        """Under the local protocol a lingering camera also follows the session: it welcomes newcomers and
        returners with its final pose, and re-enters the negotiation when what it hears leaves it in
        conflict, or able to gain (docs/protocol.md, "A living session")."""
        self.reopened_at = 0
        """The round this camera last re-entered the negotiation at (0: it never left it)."""
        self.reopenings = 0
        self.final_code = EXIT_OK
        self.entered_at: dict[str, int] = {}
        """peer -> the latest round it (re-)entered the negotiation at (a living session)."""
        self.intention_msg: dict[str, int] = {}
        """peer -> the msg_id of the newest of its intentions this camera has taken (a living session)."""
        self.term_round: dict[str, int] = {}
        """peer -> the round of the TERM that made it terminated (-1: a final welcome, of a negotiation
        that was not mine)."""
        self.term_msg: dict[str, int] = {}
        """peer -> the msg_id of that TERM or welcome (a living session: a status of its sent after it
        means it re-entered)."""
        self.status_msg: dict[str, int] = {}
        """peer -> the msg_id of its newest status other than TERM (a living session: a TERM or final
        welcome older than it is an end it has re-entered from)."""
        self.ignored = 0
        """Messages from cameras that are not neighbours, set aside (local protocol)."""
        self.done_at: float | None = None
        """When this camera finished (its first tick since), for LINGER_LEASES."""
        self.resent_at = 0.0
        self.left = False
        self.quiet: dict[int, int] = {}
        """round -> the quiet count of my FP that round (local protocol)."""
        self.agent_id = camera.id
        self.scenario, self.camera, self.spec = scenario, camera, scenario.utility
        self.kb, self.tables = kb, tables
        self.new_msg_id, self.assembled, self.lease_s = new_msg_id, assembled, lease_s
        self.effects = Effects()
        self.rng = np.random.default_rng([scenario.seed, roster.index_of[camera.id]])
        self.seniority = float(self.rng.random())
        self.model = MentalModel(kb.targets.n_vertices, kb.targets.n_faces)
        self.initial_action = initial_action
        self.peers: set[str] = set()
        """The live peers, as presence events said."""
        self.round = 0
        self.history = ActionHistory()
        self.action: int | None = None
        self.status: dict[int, Status] = {}
        self.buffer = RoundBuffer()
        self.pending_fp: list[Envelope] = []
        self.answers: dict[tuple[str, tuple], str] = {}
        """(peer, position of my FP) -> the peer's latest answer."""
        self.answered: dict[tuple[str, tuple], set[str]] = {}
        """(asker, position of its FP) -> the answers I sent."""
        self.rnr_id: int | None = None
        self.rnd_from: set[str] = set()
        self.last_conflicts: set[str] = set()
        self.forced = False
        self.phase = Phase.WAITING
        self.joining = join
        """Started by hand into a running session: waits for the others' intentions, then takes their round."""
        self.welcomes: dict[str, Envelope] = {}
        """peer -> the intention it sent this late joiner, stamped with the peer's round."""
        self.listed = roster.index_of.keys()
        """The cameras the scenario lists."""
        self.unwelcomed: set[str] = set()
        """Cameras the scenario does not list (started by hand with --join) that came while I waited for
        round 0: my first intention is their welcome. A joiner waits for every peer's, else for
        negotiation.start_timeout_s: 30 s when one peer was still starting (tests/test_faults.py's joiner,
        one time in three)."""
        self.welcomed: set[str] = set()
        """Peers I welcomed (sent my intention as they joined or came back) whose intention I lack: their
        answer to my welcome is an FVL to me, which I do not answer in turn."""
        self.join_wait_s = negotiation.start_timeout_s
        """How long a joiner waits for every peer's welcome before it starts from those it has."""
        self.waiting_since = 0.0
        self.started: float | None = None
        """When this agent's negotiation began (seconds of the carrier's clock; kept across a rejoin)."""
        self.pair_moves = 0
        self.lost: set[str] = set()
        self.team_round = -1
        """The round in which a camera last joined or was lost (-1: never)."""
        self.reported = 0.0
        """The contribution this agent last told the others (FVL utility or ALU contribution)."""
        self.stopped_by = ""
        self.now = 0.0
        """The time of the event being handled."""
        self.reentry_at: float | None = None
        """When a deferred re-entry is due (a living session: :meth:`_defer_reentry`)."""
        self.reentry_held = False
        """A deferred re-entry waits for a negotiating neighbour to finish."""
        self.reentry_why = ""
        self.revision = 0
        """The scene revision my tables are of (scene/revision.py)."""
        self.fp_positions: dict[int, tuple] = {}
        """msg_id of each FP this agent sent -> the position it proposed."""
        self.greetings = Greetings(lease_s / 2)
        """My welcomes and greetings of peers that came (back), until each shows it heard me."""

    # ---- events ----------------------------------------------------------------------------
    def start(self, now: float) -> list:
        """The agent is ready to negotiate (its tables loaded, its token declared)."""
        self.waiting_since = now
        return self.effects.drain()

    def message(self, envelope: Envelope, now: float) -> list:
        self.now = now
        self.greetings.heard(envelope, self.agent_id)
        if self.living and envelope.type == "FVL" and envelope.content.entered:
            self.entered_at[envelope.sender] = max(self.entered_at.get(envelope.sender, -1), envelope.round)
        if self.phase == Phase.DONE and self.living:
            if self.is_neighbour(envelope.sender):
                self._while_finished(envelope)
        elif self.phase == Phase.DONE:  # lingering: only a neighbour's end matters now
            if envelope.type == "TERM" and self.is_neighbour(envelope.sender):
                self.model.terminated.add(envelope.sender)
                self._leave()
        elif self.is_neighbour(envelope.sender):
            self._on_message(envelope, now)
        else:
            self.ignored += 1
        return self.effects.drain()

    def tick(self, now: float) -> list:
        self.now = now
        if self.phase == Phase.DONE:
            if self.done_at is None:
                self.done_at = self.resent_at = now
            expired = now - self.done_at > LINGER_LEASES * self.lease_s
            if expired and not self.stay:
                self._leave(force=True)
            elif not expired and not self.left and now - self.resent_at >= self.lease_s / 2:
                self.resent_at = now
                self.effects.items.extend(Resend(peer) for peer in self._unfinished())
            if self.living:
                self._reentry_due()
        else:
            self._on_tick(now)
        self._greet_again()
        return self.effects.drain()

    def at_rest(self) -> bool:
        """Finished, and no re-entry deferred or held: what a living session at rest is made of."""
        return self.phase == Phase.DONE and self.reentry_at is None and not self.reentry_held

    def peer_joined(self, peer: str, now: float) -> list:
        self.now = now
        if self.is_neighbour(peer) and self.phase == Phase.DONE and self.living:
            self._greet(peer)
        elif self.is_neighbour(peer) and self.phase != Phase.DONE:  # a finished camera waits for no newcomer
            self.peers.add(peer)
            self._on_joined(peer)
        return self.effects.drain()

    def peer_lost(self, peer: str, reason: str, now: float) -> list:
        self.now = now
        if self.is_neighbour(peer):
            self.peers.discard(peer)
            if self.phase == Phase.DONE and self.living:
                self._on_lost(peer, reason)
                self._reconsider(f"{peer} was lost")
            elif self.phase == Phase.DONE:
                self._leave()
            else:
                self._on_lost(peer, reason)
        return self.effects.drain()

    def scene_changed(self, revision: int, kb: KnowledgeBase, tables: dict[str, KnowledgeBase],
                      neighbours: frozenset[int] | None, diameter: int, now: float) -> list:
        """A new scene revision (scene/revision.py): ``kb``, ``tables`` (by camera, mine included) and the
        local protocol's ``neighbours`` and ``diameter`` are the revised ones, and what I hold is read again
        in them: my action at the same place, my neighbours' intentions from their tables. A finished
        camera of a living session reconsiders where it stands (the cameras whose view did not change find
        nothing to gain, and send nothing); a negotiating one plays on with the new tables."""
        self.now = now
        held = None if self.action is None else (self.kb.position(self.action), self.kb.target_name(self.action))
        had = None if self.action is None else self.kb.facets_of(self.action)
        self.kb, self.tables, self.revision = kb, tables, revision
        if neighbours is not None:
            self.neighbours, self.diameter = neighbours, max(self.diameter, diameter)
        self.model = reread(self.model, tables, kb)
        if held is not None:
            self.action = action_at(kb, *held)
            if self.action is None:  # an object stands where I do now, or my target is gone: I must move
                self.action, self.forced = self._displaced(*held), True
            if self.action is not None and not np.array_equal(had, kb.facets_of(self.action)):
                self._tell_changed_view()
        if self.phase == Phase.DONE and self.living:
            self._reconsider(f"scene revision {revision}")
        return self.effects.drain()

    def router_lost(self, now: float) -> list:
        """Nothing can be negotiated any more: the best arrangement so far, for the launcher."""
        if self.phase != Phase.DONE:
            self._finish(EXIT_INFRA, "the router was lost")
        self._leave(force=True)
        return self.effects.drain()

    # ---- what the carrier sends ------------------------------------------------------------
    def _send(self, receiver: str, content, round_: int | None = None, copies: int = 0) -> Send:
        """Send ``content``; replies pass the round of the message they answer, so that a trace does not
        depend on when the answer happened to be sent."""
        send = Send(receiver, content, self.round if round_ is None else round_, self.new_msg_id(), self.round, copies)
        self.effects.items.append(send)
        return send

    def _broadcast(self, content) -> Send:
        return self._send(BROADCAST, content)

    def _begin_round(self, round_: int) -> None:
        self.round = round_
        if round_ % FORGET_EVERY == 0:
            self.model.forget_before(round_ - 1)
        self.effects.items.append(NewRound(round_))

    # ---- events of the negotiation -----------------------------------------------------
    def _on_joined(self, peer: str) -> None:
        returning = peer in self.lost
        self.lost.discard(peer)  # a peer whose token comes back is taken back: lost is not forever
        if returning:
            self._forget_answers(peer)
            if self.rnr_id is not None and peer not in self.rnd_from:
                # it was away when I asked for seniority numbers: its number is known, or it is asked again
                if self.model.peer(peer).seniority is not None:
                    self.rnd_from.add(peer)
                else:
                    self.rnr_id, self.rnd_from = self._broadcast(RNR()).msg_id, set()
        if self.phase == Phase.WAITING and not self.joining and peer not in self.listed:
            self.unwelcomed.add(peer)
        if self.phase not in (Phase.NEGOTIATING, Phase.FINISHING) or self.action is None:
            return
        # a camera joined (or came back to) a running negotiation: it needs my intention and my round (the
        # welcome), and my final position may change
        self._welcome(peer)
        log.info("%s %s at round %d", "READMITTED" if returning else "JOINED", peer, self.round)
        self._team_changed()

    def _on_lost(self, peer: str, reason: str) -> None:
        if self._ended(peer) and not self.living:
            return  # it left after its TERM: its final position stands, and it answers nothing any more
        self.lost.add(peer)  # in a living session a camera leaves when stopped: what it inspected is free
        self.greetings.forget(peer)
        self.model.drop(peer)
        self.term_round.pop(peer, None)
        self.term_msg.pop(peer, None)
        self.status_msg.pop(peer, None)  # one started again numbers its messages from 0
        log.info("LOST %s %s", peer, reason)
        if self.local and not any(self.entry_of.get(p) == self.entry_of.get(peer) for p in self._live()):
            # the last camera of its entry I know of: the graph may have lost a node, and its diameter
            # grown past what the scene server said; the number of cameras bounds any diameter
            self.diameter = max(self.diameter, len(set(self.entry_of) | self.peers | self.lost))
        self._team_changed()

    def _team_changed(self) -> None:
        """A camera joined or was lost: FPs decided before do not count, and an agreed end is reopened."""
        self.team_round = self.round
        if self.phase == Phase.FINISHING:
            self.phase = Phase.NEGOTIATING
            self._play_round()

    def _on_message(self, envelope: Envelope, now: float) -> None:
        if self.living and self._finished_news(envelope):
            return
        if self.living and self._behind(envelope):
            self.buffer.append(envelope)
            self._catch_up(envelope)
            return
        if envelope.type == "RNR":  # the answer is fixed: reply at once
            self._send(envelope.sender, RND(in_reply_to=envelope.msg_id, value=self.seniority), envelope.round)
        elif envelope.type == "RND":  # seniority numbers never change: no need to wait for the round
            self.model.peer(envelope.sender).seniority = envelope.content.value
            if self.rnr_id is not None and envelope.content.in_reply_to == self.rnr_id:
                self.rnd_from.add(envelope.sender)
        elif envelope.type in ("ACK", "NAK") and envelope.receiver == self.agent_id:
            self._on_answer(envelope)
        elif envelope.type == "FP":  # a status of its round, and (global protocol) a query to answer
            if not self.local:
                self.pending_fp.append(envelope)
            self.buffer.append(envelope)
        elif envelope.type != "PING":
            welcome = envelope.type == "FVL" and envelope.receiver == self.agent_id
            negotiating = self.phase in (Phase.NEGOTIATING, Phase.FINISHING)
            # an answer to my welcome says so (reply): two cameras that took each other's for a welcome
            # answered each other for as long as the run lasted (90 FVLs each way, a joiner and a peer
            # that had heard its first status before its answer)
            answer = welcome and (envelope.sender in self.welcomed or bool(envelope.content.reply))
            if envelope.type == "FVL":
                self.welcomed.discard(envelope.sender)
            if welcome and negotiating and envelope.round > self.round:
                self._rejoin(envelope, now)
            elif answer:
                self._set_intention(envelope.sender, envelope.content)
            elif welcome and negotiating:
                self._welcomed_back(envelope)
            elif self.joining and self.phase == Phase.WAITING and welcome:
                self._keep_welcome(envelope)  # an intention, not that peer's status of its round
            else:
                self.buffer.append(envelope)

    def _behind(self, envelope: Envelope) -> bool:
        """Whether ``envelope`` shows a neighbour two rounds or more ahead of my negotiation."""
        return (self.phase == Phase.NEGOTIATING and self.action is not None and envelope.receiver == BROADCAST
                and envelope.type in ("FVL", "ALU", "FP") and envelope.round >= self.round + 2)

    def _finished_news(self, envelope: Envelope) -> bool:
        """A living session: news of a finished neighbour, taken at once (True), not at a round: its welcome
        (its final pose, given), or a TERM of a round this camera has passed (it re-entered the negotiation
        after that neighbour had finished, and waits for no status of it)."""
        if envelope.type == "FVL" and envelope.receiver == self.agent_id:
            content = envelope.content
            if self.joining and self.phase == Phase.WAITING:
                self._keep_welcome(envelope)
                return True
            if not (content.final or content.reply) and envelope.round > self.round:
                return False  # welcomed back by peers that went on without me: I rejoin at their round
            self._take_intention(envelope)
            return True
        if envelope.type == "TERM" and not self.round <= envelope.round <= self.round + 1:
            # a neighbour in lockstep ends at my round or the next: this one ended in a negotiation I was
            # not in step with (I came back behind it, or it re-entered ahead of me); it waits for nobody
            self._apply(envelope)
            self._check_intention(envelope.sender, envelope.content.position)
            return True
        return False

    def _check_intention(self, peer: str, position) -> None:
        """A finished peer's pose, as its TERM says: if it is not the intention I hold of it, I missed its
        last move, and ask for it (my intention, which a finished camera answers with its final one)."""
        intention = self.model.peer(peer).intention
        if self.action is not None and (intention is None or not np.allclose(intention.position, position)):
            self._send(peer, self._current_intention(), self.round)

    def _take_intention(self, envelope: Envelope) -> None:
        """A living session: a peer's intention sent to me alone, taken; answered with mine (final, if I
        have finished) unless it is itself an answer. Only events send the first (a camera appearing, a
        TERM at a pose I do not hold): no two cameras answer each other for ever."""
        self._take_welcome(envelope)
        if not envelope.content.reply and self.action is not None:
            self._send(envelope.sender, self._current_intention(final=self.phase == Phase.DONE, reply=True),
                       envelope.round)

    def _keep_welcome(self, welcome: Envelope) -> None:
        """A joiner's welcome from a peer: its newest intention, at the latest round the peer was heard at.
        An answer carries the round of what it answers, not its sender's: it took the place of a welcome of
        round 63, the joiner started at round 58, and waited for statuses sent while it was cut off (a
        simulated cut, plant_16)."""
        known = self.welcomes.get(welcome.sender)
        if known is not None and known.round > welcome.round:
            if welcome.msg_id < known.msg_id:
                return
            # the newer intention, at the round the older one said (an answer's own round says nothing)
            content = welcome.content.model_copy(update={"reply": known.content.reply})
            welcome = welcome.model_copy(update={"round": known.round, "content": content})
        self.welcomes[welcome.sender] = welcome

    def _take_welcome(self, welcome: Envelope) -> None:
        """A peer's intention sent to me alone (a welcome); one that says final also says its sender waits
        for nothing (it lingers, finished)."""
        if self._newest(welcome):
            self._set_intention(welcome.sender, welcome.content)
        if welcome.content.final:
            # finished in a negotiation of its own, not of mine: no sign that mine has ended
            self._ended_with(welcome, -1)

    def _ended_with(self, envelope: Envelope, round_: int) -> None:
        """A TERM (of ``round_``) or a final welcome (-1): its sender has finished, unless I hold a newer
        end of its or, in a living session, a newer status (it re-entered since). One sender's messages
        come out of order on several paths: an answer of round 50 that came after the TERM of round 85
        made that TERM's sender finished as of round 50, and its statuses of round 82-83, come later still,
        made it negotiate again; its neighbour waited for it until negotiation.timeout_s (simulated cut)."""
        sender = envelope.sender
        if envelope.msg_id < max(self.term_msg.get(sender, -1), self.status_msg.get(sender, -1)):
            return
        self.model.terminated.add(sender)
        self.term_round[sender] = round_
        self.term_msg[sender] = envelope.msg_id

    # ---- a living session: a finished camera follows what changes -------------------------------
    def _displaced(self, position, target: str) -> int | None:
        """Where a camera whose viewpoint is gone stands now: its nearest candidate looking at the same
        target, or, if its target is gone, its best action."""
        if target in self.kb.targets.names:
            return snap(self.kb, position, target)
        return self._evaluate().best()

    def _tell_changed_view(self) -> None:
        """What I inspect from where I stand changed with the scene: the neighbours that do not hold my table
        (thesis mode: the others' entries) hear my intention anew, as an answer (answered by nobody)."""
        if self.spec.mode == "coverage":
            return  # every neighbour holds my table, and has read my intention again in it
        for peer in self._live():
            if self.entry_of.get(peer) != self.camera.entry:
                self._send(peer, self._current_intention(final=self.phase == Phase.DONE, reply=True), self.round)

    def _while_finished(self, envelope: Envelope) -> None:
        """A neighbour's message to a finished, lingering camera: taken at once (no round of mine is
        waiting for it). An intention heard (a neighbour moved, came back, or joined), or a neighbour's
        plea to make room (NAK blocked), is reconsidered."""
        if envelope.type == "RNR":
            self._send(envelope.sender, RND(in_reply_to=envelope.msg_id, value=self.seniority), envelope.round)
        elif envelope.type == "RND":
            self.model.peer(envelope.sender).seniority = envelope.content.value
        elif envelope.type == "FVL" and envelope.receiver == self.agent_id:
            self._take_intention(envelope)
            self._reconsider(f"{envelope.sender} is at {list(envelope.content.position)}")
        elif envelope.type in STATUS_TYPES:
            self._apply(envelope)
            if envelope.type == "FVL":
                self._reconsider(f"{envelope.sender} moved")
        elif envelope.type == "NAK" and envelope.receiver == self.agent_id and envelope.content.reason == "blocked":
            self.forced = True
            self._reconsider(f"{envelope.sender} is blocked by me")

    def _greet(self, peer: str) -> None:
        """A neighbour appeared while I linger, finished (a newcomer, or one back from a partition or a
        pause): it gets my final pose, which it plans around."""
        returning = peer in self.lost
        self.peers.add(peer)
        self.lost.discard(peer)
        self._forget_answers(peer)
        log.info("%s %s while finished, at round %d", "READMITTED" if returning else "JOINED", peer, self.round)
        self._welcome(peer)

    def _welcome(self, peer: str, again: bool = False) -> None:
        """My intention to a peer that came (back), all it learns of where I stand: final if I have finished
        (a greeting), else a welcome, whose answer I await; sent ``again`` while unanswered
        (agents/greetings.py)."""
        self._send(peer, self._current_intention(final=self.phase == Phase.DONE), self.round)
        if self.phase != Phase.DONE:
            self.welcomed.add(peer)
        due = self.greetings.waiting[peer].due if again else self.greetings.sent(peer, self.now, self.round)
        self.effects.items.append(Wake(due, busy=False))

    def _greet_again(self) -> None:
        for peer in self.greetings.due(self.now):
            if peer in self.peers and peer not in self.lost and self.action is not None:
                self._welcome(peer, again=True)

    def _reconsider(self, why: str, due: bool = False) -> None:
        """Re-enter the negotiation if what this finished camera now knows leaves it in conflict, forced
        to make room, or (``due``: at a deferred re-entry's moment; else deferred) able to gain more than
        phi; else say its changed view (a refreshed report)."""
        if self.action is None:
            return
        evaluation = self._evaluate()
        best, utility = evaluation.best(), float(evaluation.utility[self.action])
        gain = float(evaluation.utility[best]) - utility if best is not None else 0.0
        conflicts = self._conflicts()
        self.reentry_at, self.reentry_held = None, False
        if conflicts or self.forced:
            cause = f"in conflict with {', '.join(sorted(conflicts))}" if conflicts else "asked to make room"
            self._reopen(f"{why}: {cause}", utility)
        elif gain > self.spec.phi and due:
            self._reopen(f"{why}: could gain {gain:.4f}", utility)
        elif gain > self.spec.phi:
            self._defer_reentry(gain, why)
        else:
            self.effects.items.append(Final(self.final_code, self._report(self.final_code, utility), refresh=True))

    def _defer_reentry(self, gain: float, why: str) -> None:
        """A gain alone is no hurry: re-enter after REENTRY_S x (phi / gain + seniority), the larger gain
        first, equal ones spread by seniority. Every neighbour an event lets gain the same facets would
        re-enter at once and negotiate who takes them (19 cameras of a 64-camera plant for one moved
        fixture); deferred, the first one's entry holds the others (:meth:`_reentry_due`) until it has
        finished, and most then find the gain taken."""
        delay = REENTRY_S * (self.spec.phi / gain + self.seniority)
        self.reentry_at, self.reentry_why = self.now + delay, why
        self.effects.items.append(Wake(self.reentry_at))

    def _reentry_due(self) -> None:
        """A deferred re-entry, held while a neighbour negotiates (it may take the gain), reconsidered from
        scratch once none does, and taken when its moment comes if the gain is still there."""
        negotiating = bool(set(self._live()) - self.model.terminated)
        if negotiating and (self.reentry_at is not None or self.reentry_held):
            self.reentry_at, self.reentry_held = None, True
        elif self.reentry_held:
            self._reconsider("a neighbour finished")
        elif self.reentry_at is not None and self.now >= self.reentry_at:
            self._reconsider(self.reentry_why, due=True)

    def _reopen(self, why: str, utility: float) -> None:
        """Back into the negotiation, at a round past every round heard, with my intention marked
        ``entered``: those behind know I skipped their rounds (:meth:`_arrived`) and reach mine on their
        own; I wait for the neighbours still negotiating, whose statuses of the rounds between I have.
        Quiet counts start over; my first decision is the next round's."""
        at = max([self.round] + [e.round for e in self.buffer]
                 + [max(self.model.peer(p).status, default=0) for p in self._live()]) + 1
        log.info("REOPENED at round %d (finished at round %d): %s", at, self.round, why)
        self.phase, self.reopened_at, self.started = Phase.NEGOTIATING, at, self.now
        self.reopenings += 1
        self._enter(at, utility)

    def _enter(self, at: int, utility: float) -> None:
        """Take round ``at``, announcing my intention marked ``entered``; quiet counts start over."""
        self.team_round = at
        self._begin_round(at)
        self._apply_buffer(at - 1)
        self._status(self._intention(utility, entered=True), Status("FVL"))

    def _catch_up(self, heard: Envelope) -> None:
        """A living session: a neighbour is two rounds or more ahead of me, which no neighbour in lockstep
        is: it went on without me while I could not hear it (its welcome back may be lost with my link's
        return). I enter at its round, as a camera that re-enters does."""
        log.info("CAUGHT UP from round %d to round %d: %s is there", self.round, heard.round, heard.sender)
        # its negotiation's time starts over, as a re-entry's does: counted from a round 0 before a long cut,
        # negotiation.timeout_s stopped cameras that had only just come back (test_partition under load)
        self.started = self.now
        self._enter(heard.round, float(self._evaluate().utility[self.action]))

    def _welcomed_back(self, welcome: Envelope) -> None:
        """A peer took me in (back) at my round or an earlier one: it holds no intention of mine (it never
        had one, or dropped it with my token), and may have moved while I could not hear it. Its intention
        replaces what I held, and mine goes to it, as the answer to its welcome."""
        self._set_intention(welcome.sender, welcome.content)
        if self.action is not None:
            self._send(welcome.sender, self._current_intention(reply=True), welcome.round)

    def _rejoin(self, welcome: Envelope, now: float) -> None:
        """A peer welcomed me back at a round ahead of mine: the others went on without me (they lost my
        token: I was stopped, or cut off, for longer than the lease). I join them as a late joiner does,
        from their intentions at their round, instead of waiting for rounds that are gone."""
        log.info("REJOINING at round %d (was at round %d), welcomed by %s", welcome.round, self.round, welcome.sender)
        self.phase, self.joining, self.waiting_since = Phase.WAITING, True, now
        self.join_wait_s = self.lease_s  # every peer that lost my token welcomes me as it comes back
        self.welcomes = {welcome.sender: welcome}
        self.initial_action = self.action  # where this camera stands: the others hear it at once
        self.lost.clear()
        for peer in list(self.peers):
            self._forget_answers(peer)
        self.rnr_id, self.rnd_from = None, set()  # the answers to my RNR went by while I was away

    def _forget_answers(self, peer: str) -> None:
        """Answers to FPs exchanged with ``peer`` before it was cut off may never have arrived (they were
        on the way while it was stopped): each side answers the other's FPs afresh."""
        self.answers = {key: answer for key, answer in self.answers.items() if key[0] != peer}
        self.answered = {key: sent for key, sent in self.answered.items() if key[0] != peer}

    def _on_tick(self, now: float) -> None:
        self._answer_fps()
        if self.phase == Phase.WAITING:
            if self.joining:
                if (self.peers and self.peers <= set(self.welcomes)) or now - self.waiting_since > self.join_wait_s:
                    self.started = self.started if self.started is not None else now
                    self._round_zero(self._joining_round())
            elif self.assembled(self.waiting_since, now):
                self.started = now
                self._round_zero()
        elif self.phase == Phase.NEGOTIATING:
            negotiation = self.scenario.spec.negotiation
            if now - self.started > negotiation.timeout_s:
                self._finish(EXIT_UNCONVERGED, f"negotiation.timeout_s ({negotiation.timeout_s:g} s)")
            elif self.round - self.reopened_at >= negotiation.max_rounds:
                self._finish(EXIT_UNCONVERGED, f"negotiation.max_rounds ({negotiation.max_rounds})")
            elif self._round_complete():
                self._begin_round(self.round + 1)
                self._play_round()
        elif self.phase == Phase.FINISHING and all(self.answers.get((p, self._position_key())) == "ACK"
                                               for p in self._live()):
            self._send(BROADCAST, TERM(position=self._position()), copies=TERM_COPIES - 1)
            self._finish(EXIT_OK)

    def _joining_round(self) -> int:
        """The round a late joiner starts at: the earliest among the others' (those ahead take my status as
        a past one); in a living session whose welcomes all say final, past them all (nobody waits for me,
        as for a camera that re-enters)."""
        rounds = [e.round for e in self.welcomes.values()]
        if self.living and rounds:
            # an answer's round is that of what it answers, not its sender's: no round to start at (one of
            # round 81 made a camera that others awaited at round 151 start at 81, simulated cut, 64 cameras);
            # and a peer may have gone on since its welcome (its later statuses wait in my buffer: one went
            # from round 90 to 102 while I waited, alone with finished neighbours, and then waited for me)
            heard = {}
            for envelope in self.buffer:
                if envelope.receiver == BROADCAST and envelope.type in STATUS_TYPES:
                    heard[envelope.sender] = max(heard.get(envelope.sender, -1), envelope.round)
            negotiating = [max(e.round, heard.get(name, -1)) for name, e in self.welcomes.items()
                           if not (e.content.final or e.content.reply)]
            return min(negotiating) if negotiating else max(rounds) + 1
        return min(rounds, default=0)

    def awaited(self) -> set[str]:
        """Only a peer this agent is waiting for can be suspiciously quiet: one whose status of the
        current round, seniority number, or ACK of my final position, has not arrived."""
        if self.phase == Phase.NEGOTIATING:  # asked after every message: the unheard, in place
            awaited = self.peers - self._arrived()
            awaited -= self.model.terminated
        elif self.phase == Phase.FINISHING:
            key = self._position_key()
            awaited = {p for p in self.peers if self.answers.get((p, key)) != "ACK"}
        else:
            awaited = set()
        if self.rnr_id is not None and self.phase in (Phase.NEGOTIATING, Phase.FINISHING):
            awaited |= self.peers - self.rnd_from
        return awaited

    # ---- bookkeeping ---------------------------------------------------------------------
    def is_neighbour(self, peer: str) -> bool:
        if peer not in self.entry_of:
            self._meet(peer)
        return not self.local or peer not in self.entry_of or self.entry_of[peer] in self.neighbours

    def _meet(self, peer: str) -> None:
        """A camera the scenario does not list (one added to the running session): its id names its entry
        (scene/camera_ids.py), which gives its body, its table and whether it is my neighbour."""
        entry = camera_entry(self.scenario, peer)
        if entry is None:
            return
        if not self._met_own:  # the roster is shared: mine from now on
            self.entry_of, self.radius_of, self._met_own = dict(self.entry_of), dict(self.radius_of), True
        self.entry_of[peer] = entry
        like = next(c for c in self.scenario.cameras if c.entry == entry)
        self.radius_of[peer] = like.body_radius
        if like.id in self.tables:
            self.tables[peer] = self.tables[like.id]

    def _live(self) -> list[str]:
        return sorted(self.peers - self.lost)

    def _active(self) -> list[str]:
        return sorted(self.peers - self.lost - self.model.terminated)

    def _position(self) -> tuple[float, float, float]:
        return tuple(map(float, self.kb.position(self.action)))

    def _position_key(self) -> tuple:
        return tuple(round(v, 9) for v in self._position())

    def _arrived(self) -> set[str]:
        """The peers whose status of this round is here: buffered, or (a living session) taken while I was
        finished, before I re-entered at this round; or that (re-)entered the negotiation at a later round,
        sending nothing of this one. Not to be changed by the caller: it may be the buffer's own."""
        arrived = self.buffer.status_senders(self.round)
        if self.living:
            arrived = arrived | {p for p in self.peers
                                 if self.round in self.model.peer(p).status or self.entered_at.get(p, -1) > self.round}
        return arrived

    def _round_complete(self) -> bool:
        arrived = self._arrived()
        # fewer statuses than the fewest that could be awaited: asked after every message, this spares
        # building the set of those awaited (as large as the neighbourhood) until the last ones come
        if len(arrived) < len(self.peers) - len(self.lost) - len(self.model.terminated):
            return False
        # a peer that ended (TERM) has no status of this round to wait for
        if not self.peers - self.lost - self.model.terminated <= arrived:
            return False
        return self.rnr_id is None or self.peers - self.lost <= self.rnd_from

    def _apply_buffer(self, up_to_round: int) -> None:
        """Apply buffered messages of rounds <= ``up_to_round`` in (round, sender, msg_id) order."""
        for envelope in self.buffer.take(up_to_round):
            self._apply(envelope)

    def _apply(self, envelope: Envelope) -> None:
        if envelope.sender in self.lost:
            return
        peer, content = self.model.peer(envelope.sender), envelope.content
        if envelope.type in STATUS_TYPES:
            peer.status[envelope.round] = envelope.type
            peer.last_status_id = envelope.msg_id
        if self.living and envelope.type in STATUS_TYPES and envelope.type != "TERM":
            self.status_msg[envelope.sender] = max(self.status_msg.get(envelope.sender, -1), envelope.msg_id)
            if envelope.sender in self.model.terminated and envelope.msg_id > self.term_msg.get(envelope.sender, -1):
                # it re-entered the negotiation after its TERM: it counts again, and the quiet counts start over
                self.model.terminated.discard(envelope.sender)
                self.team_round = self.round
        if envelope.type == "FVL" and self._newest(envelope):
            self._set_intention(envelope.sender, content)
        elif envelope.type == "ALU":
            peer.contribution, peer.gain, peer.proposal = content.contribution, content.gain, content.proposal
        elif envelope.type == "FP":
            peer.gain, peer.proposal = 0.0, None
            peer.quiet[envelope.round] = content.quiet or 0
        elif envelope.type == "TERM":
            self._ended_with(envelope, envelope.round)
        elif envelope.type == "NAK" and content.reason == "blocked":
            self.forced = True

    def _newest(self, envelope: Envelope) -> bool:
        """Whether an intention is its sender's newest yet, by msg_id (its sender's own order; a welcome
        carries the round of what it answers): always, but in a living session, where a finished camera
        takes what it hears at once, and an older one may come after it, on another path."""
        if not self.living:
            return True
        newest = self.intention_msg.get(envelope.sender, -1)
        self.intention_msg[envelope.sender] = max(newest, envelope.msg_id)
        return envelope.msg_id >= newest

    def _set_intention(self, sender: str, content: FVL) -> None:
        peer = self.model.peer(sender)
        self.model.intend(sender, content.position, content.target, content.visible, content.inspected)
        peer.contribution, peer.gain, peer.proposal = content.utility, 0.0, None
        if content.seniority is not None:
            peer.seniority = content.seniority

    def _on_answer(self, envelope: Envelope) -> None:
        if envelope.type == "NAK" and envelope.content.reason == "blocked":
            self.buffer.append(envelope)  # a forced move, decided at the next round like any state change
            return
        key = self.fp_positions.get(envelope.content.in_reply_to)
        if key is not None:
            self.answers[(envelope.sender, key)] = envelope.type

    def _answer_fps(self) -> None:
        """Answer each FP once my status for its round is known (see the module docstring for which)."""
        still = []
        for fp in self.pending_fp:
            if fp.round > self.round or fp.round not in self.status:
                still.append(fp)
                continue
            mine = self.status[fp.round].kind
            answer = "ACK" if mine == "FP" else "NAK"
            sent = self.answered.setdefault((fp.sender, tuple(round(v, 9) for v in fp.content.position)), set())
            if answer not in sent and "ACK" not in sent:
                sent.add(answer)
                content = ACK(in_reply_to=fp.msg_id) if answer == "ACK" else NAK(in_reply_to=fp.msg_id, reason=f"{mine.lower()}")
                self._send(fp.sender, content, fp.round)
        self.pending_fp = still

    # ---- the coordination algorithm --------------------------------------------------------
    def _evaluate(self) -> Evaluation:
        # cameras are only ever added to what a core knows: the count says whether the radius can have changed
        if self._widest[0] != len(self.radius_of):
            self._widest = (len(self.radius_of), max(self.radius_of.values()))
        return evaluate_actions(self.kb, self.model, self.history, self.spec, self.camera.body_radius,
                                self._widest[1], len(self._live()) + 1)

    def _round_zero(self, at_round: int = 0) -> None:
        self.phase = Phase.NEGOTIATING
        self.round = at_round
        for welcome in self.welcomes.values():  # a late joiner starts from the others' intentions
            self._take_welcome(welcome)
        evaluation = self._evaluate()
        start = self.initial_action if self.initial_action is not None else evaluation.best()
        if start is None:
            self._finish(EXIT_UNCONVERGED, "no candidate action of any utility")
            return
        self._move(start, float(evaluation.utility[start]), entered=self.living and self.joining)
        for peer in sorted(self.unwelcomed & (self.peers - self.lost)):
            self._welcome(peer)
        self.unwelcomed.clear()

    def _contribution(self, utility: float) -> float:
        return utility * (self.camera.weight if self.spec.mode == "thesis" else 1.0)

    def _designated_mover(self) -> str | None:
        """The agent with the largest gain above phi reported in the previous round (under local: among my
        neighbours and me). Ties: under global the lowest id (thesis 4.7, kept bit-identical); under local
        the most senior (the FVLs carry the numbers), so that no camera wins every tie by its name, then
        the lowest id."""
        bids = [(self.model.peer(p).gain, self.model.peer(p).seniority, p) for p in self._active()
                if self.model.peer(p).status.get(self.round - 1) == "ALU"]
        mine = self.status.get(self.round - 1)
        if mine is not None and mine.kind == "ALU":
            bids.append((mine.gain, self.seniority, self.agent_id))
        bids = [bid for bid in bids if bid[0] > self.spec.phi]
        if not bids:
            return None
        if not self.local:
            return min(bids, key=lambda bid: (-bid[0], bid[2]))[2]
        return min(bids, key=lambda bid: self._bid_rank(*bid))[2]

    def _wins(self) -> bool:
        """Several movers a round: whether my bid of last round beats every neighbour's bid whose move
        would touch a facet mine touches (the facets of its current and proposed actions against mine, but
        for those a still neighbour holds: :meth:`_held_still`) or come within conflict distance of mine
        (ties as :meth:`_designated_mover`). Two bids so entangled never both win, and the winners' moves
        touch disjoint counted facets: each one's gain is exact."""
        mine = self.status.get(self.round - 1)
        if mine is None or mine.kind != "ALU" or mine.proposal is None or mine.gain <= self.spec.phi:
            return False
        rank = self._bid_rank(mine.gain, self.seniority, self.agent_id)
        return not any(self._bid_rank(peer.gain, peer.seniority, p) < rank
                       for p, peer in self._entangled_bids(mine.proposal))

    def _neighbour_bids(self) -> list[tuple[str, object]]:
        """(peer, its state) of each neighbour that bid last round (an ALU above phi)."""
        bids = [(p, self.model.peer(p)) for p in self._active()]
        return [(p, peer) for p, peer in bids if peer.status.get(self.round - 1) == "ALU" and peer.gain > self.spec.phi]

    def _held_still(self) -> list[IntArray]:
        """The facets (ids) neighbours inspect that will not move this round (a neighbour sent FP last round,
        or TERM). Such a facet stays covered whoever else moves, so it counts in no bidder's gain and
        cannot make two moves' gains add up wrong: two bids that share only such facets are not
        entangled. (A still camera moves only when a NAK forces it, which no bid accounts for, under this
        rule or without it: gains take the others where they stand.) 1,024-camera plant: 29 -> 27 rounds,
        30.0 -> 28.0 messages a camera, same coverage."""
        return [peer.intention.inspected for p in sorted(self.peers - self.lost)
                if (peer := self.model.peer(p)).intention is not None
                and (p in self.model.terminated or peer.status.get(self.round - 1) == "FP")]

    def _entangled_bids(self, action: int) -> list[tuple[str, object]]:
        """The neighbours' bids of last round entangled with a move of mine to ``action``."""
        position = self.kb.position(action)
        touched = [self.kb.facets_of(self.action), self.kb.facets_of(action)]
        with marked(self.kb.targets.n_faces, touched, self._held_still()) as facets:
            return [(p, peer) for p, peer in self._neighbour_bids() if self._entangled(p, peer, facets, position)]

    @staticmethod
    def _bid_rank(gain: float, seniority: float | None, agent_id: str) -> tuple:
        """The order of bids under the local protocol: the largest gain, then the most senior, then the id."""
        return -gain, -(seniority if seniority is not None else -1.0), agent_id

    def _entangled(self, peer_id: str, peer, facets: BoolArray, position: FloatArray) -> bool:
        """Whether the peer's bid and mine (``facets`` touched, (>= F,) bool; ``position`` proposed) may not both
        move: unknown counts as entangled (its proposal, or its entry's table, or its intention is not known)."""
        table = self.tables.get(peer_id)
        if peer.proposal is None or table is None or peer.intention is None or peer.proposal >= table.n_actions:
            return True
        if conflict(table.position(peer.proposal), position, self.camera.body_radius, self.radius_of.get(peer_id, 0.0),
                    self.spec.min_separation):
            return True
        return bool(facets[peer.intention.inspected].any() or facets[table.facets_of(peer.proposal)].any())

    def _all_final(self) -> bool:
        """Every active agent sent FP last round, and the team has not changed since those FPs were decided."""
        return self._calm() and self.team_round < self.round - 1

    def _fixpoint_known(self) -> bool:
        """Local protocol: every camera sent FP in one round, so none will move again (docs/protocol.md,
        "Termination"): the quiet count my FP would carry this round passes the graph's diameter, or a
        neighbour knew it first (it sent TERM)."""
        if self.living:  # never from a neighbour's TERM alone: it may have ended before I re-entered
            mine = self.status.get(self.round - 1)
            if mine is None or mine.kind != "FP" or self._conflicts():
                return False
        ended = (self.peers - self.lost) & self.model.terminated
        return self._quiet() > self.diameter or any(self.term_round.get(p, 0) >= self.reopened_at for p in ended)

    def _quiet(self) -> int:
        """The quiet count of an FP of mine this round: 1 + the least of my and my active neighbours'
        counts of the last round (a status that was not FP counts 0); 1 if the team changed since (the
        counting starts over). By induction, a count of k means every camera within k - 1 hops sent FP
        in round r - (k - 1)."""
        if self.team_round >= self.round - 1:
            return 1
        last = [self.quiet.get(self.round - 1, 0)] + [self.model.peer(p).quiet.get(self.round - 1, 0)
                                                       for p in self._active()]
        return 1 + min(last)

    def _calm(self) -> bool:
        """I and every active peer (under the local protocol: neighbour) sent FP last round."""
        mine = self.status.get(self.round - 1)
        return (mine is not None and mine.kind == "FP"
                and all(self.model.peer(p).status.get(self.round - 1) in ("FP", "TERM") for p in self._active()))

    def _play_round(self) -> None:
        self._apply_buffer(self.round - 1)
        if self.rnr_id is not None and set(self._live()) <= self.rnd_from:
            self.rnr_id = None
        if self.local and self._fixpoint_known():
            self._send(BROADCAST, TERM(position=self._position()), copies=TERM_COPIES - 1)
            self._finish(EXIT_OK)
            return
        if not self.local and self._all_final():
            self.phase = Phase.FINISHING
            return
        evaluation = self._evaluate()
        current = float(evaluation.utility[self.action])
        best = evaluation.best()
        gain = float(evaluation.utility[best]) - current if best is not None else 0.0
        conflicts = self._conflicts()
        self.history.note_conflicts(conflicts)
        move = self._resolve(conflicts, best) if conflicts else None
        mover = self._designated_mover()
        # pair moves only where no agent alone can gain: at a (unilateral) equilibrium, or when mine was the
        # bid; never in a round after everyone (under local: every neighbour) sent FP, where the global
        # protocol ends. A pair bid names no proposal: with several movers a round it is entangled with
        # every bid, so it moves only as the neighbourhood's designated mover, alone
        settled = mover is None and (not self.local or not self._calm())
        pair = self._pair_move() if not conflicts and gain <= self.spec.phi and (settled or mover == self.agent_id) else None
        if self.simultaneous and not conflicts and not self.forced and self._wins():
            # the move I bid; a fresh best only where no neighbour bid (then none moves with me): another
            # winner's move was weighed against my bid, not against my fresh best (a stale bid that no
            # longer gained cost small teams a round)
            proposal = self.status[self.round - 1].proposal
            if best is not None and best != proposal and gain > self.spec.phi and not self._neighbour_bids():
                move = best
            elif float(evaluation.utility[proposal]) - current > self.spec.phi:
                move = proposal
        elif not conflicts and (self.forced or mover == self.agent_id) and best is not None:
            if self.forced or gain > self.spec.phi:
                move = best
            elif pair is not None:
                log.info("PAIR %s -> %s, then %s -> %s: +%.3f", self.agent_id, describe(self.kb, pair.action), pair.peer,
                         pair.peer_action, pair.gain)
                move = pair.action
                self.pair_moves += 1
        if pair is not None:
            gain = pair.gain
        self.forced = False
        self.last_conflicts = conflicts
        if move is not None and move != self.action:
            self._move(move, float(evaluation.utility[move]))
        elif conflicts or gain > self.spec.phi:
            proposal = best if self.simultaneous and best is not None and pair is None else None
            self._status(ALU(position=self._position(), adjusted_utility=current,
                             contribution=self._contribution(current), gain=gain, proposal=proposal),
                         Status("ALU", gain, proposal))
        elif self.local:
            self.quiet[self.round] = self._quiet()
            self._status(FP(position=self._position(), quiet=self.quiet[self.round]), Status("FP"))
        else:
            self._status(FP(position=self._position()), Status("FP"))

    def _pair_move(self) -> PairMove | None:
        """Coverage mode, when no move of mine alone gains: a joint move with one peer that would."""
        if self.spec.mode != "coverage" or self.pair_moves >= MAX_PAIR_MOVES:
            return None
        if self.local and not self._team_is_near():
            # a pair move pays only if the partner answers the dip before anyone else does, which one mover
            # a round guarantees; under local only a neighbourhood that is the whole team has that. Tried
            # on a 64-camera plant anyway, they came one per three rounds for 120 rounds, and ended lower
            return None
        live = {p: self.tables[p] for p in self._active() if p in self.tables}
        return best_pair_move(self.kb, self.action, self.model, live, self.spec, self.camera.body_radius,
                              self.radius_of)

    def _team_is_near(self) -> bool:
        """Whether every entry I know of is a neighbour's (the neighbourhood is the whole team)."""
        key = (len(self.entry_of), self.neighbours)
        if self._team_near[0] != key:
            self._team_near = (key, set(self.entry_of.values()) <= self.neighbours)
        return self._team_near[1]

    def _conflicts(self) -> set[str]:
        """The peers whose intentions conflict with mine (SPEC 3.6), all at once: one call of
        :func:`conflict` a neighbour a round was a tenth of a 1,024-camera simulation."""
        names = [name for name in self.model.intentions() if name not in self.lost]
        if not names:
            return set()
        positions = np.array([self.model.peers[name].intention.position for name in names])
        radii = np.array([self.radius_of.get(name, 0.0) for name in names])
        apart = np.linalg.norm(positions - self.kb.position(self.action), axis=1)
        close = apart < conflict_limit(self.spec.min_separation, self.camera.body_radius, radii)
        return {name for name, near in zip(names, close.tolist()) if near}

    def _resolve(self, conflicts: set[str], best: int | None) -> int | None:
        """The action to take because of a conflict, or None to stay (eqs 4.8-4.10, seniority)."""
        alpha = float(self.rng.random())
        verdict = "undecided"
        if not conflicts & self.last_conflicts:
            # like against like: what each agent last reported, not my fresh estimate against their old one
            verdict = confidence(self.reported, alpha, [self.model.peer(p).contribution for p in sorted(conflicts)],
                                 self.spec.epsilon)
        if verdict == "confident":
            return None
        if verdict == "lacking":
            return best if best is not None else self._blocked(conflicts)
        unknown = [p for p in sorted(conflicts) if self.model.peer(p).seniority is None]
        if unknown:
            if self.rnr_id is None:
                self.rnr_id = self._broadcast(RNR()).msg_id
                self.rnd_from = set()
            return None
        ranking = sorted([(self.seniority, self.agent_id)] + [(self.model.peer(p).seniority, p) for p in conflicts])
        if ranking[0][1] != self.agent_id:
            return None
        return best if best is not None else self._blocked(conflicts, ranking[-1][1])

    def _blocked(self, conflicts: set[str], senior: str | None = None) -> None:
        senior = senior or max(sorted(conflicts), key=lambda p: self.model.peer(p).contribution)
        self._send(senior, NAK(in_reply_to=self.model.peer(senior).last_status_id, reason="blocked"))
        return None

    def _move(self, action: int, utility: float, entered: bool = False) -> None:
        self.action = action
        self.history.record(self.round, action, self.kb.position(action), utility)
        self.effects.items.append(Moved(tuple(map(float, self.kb.position(action))),
                                        tuple(map(float, self.kb.look_at(action)))))
        self._status(self._intention(utility, entered=entered), Status("FVL"))

    def _current_intention(self, **flags) -> FVL:
        """My current action as an FVL, at its utility given what I know now (a welcome's content;
        ``flags``: :meth:`_intention`'s)."""
        return self._intention(float(self._evaluate().utility[self.action]), **flags)

    def _intention(self, utility: float, final: bool = False, reply: bool = False, entered: bool = False) -> FVL:
        """My current action as an FVL (``final``: a finished camera's; ``reply``: an answer; ``entered``:
        my first status since I (re-)entered the negotiation)."""
        return FVL(position=self._position(), target=self.kb.target_name(self.action),
                   visible=self.kb.reported_vertices(self.action).tolist(),
                   inspected=self.kb.facets_of(self.action).tolist(), utility=utility,
                   seniority=self.seniority if self.local else None, final=True if final else None,
                   reply=True if reply else None, entered=True if entered else None)

    def _status(self, content, status: Status) -> None:
        self.status[self.round] = status
        if isinstance(content, FVL):
            self.reported = content.utility
        elif isinstance(content, ALU):
            self.reported = content.contribution
        envelope = self._broadcast(content)
        if status.kind == "FP":
            self.fp_positions[envelope.msg_id] = self._position_key()

    def _finish(self, code: int, stopped_by: str = "") -> None:
        self.phase, self.final_code, self.done_at = Phase.DONE, code, None
        self.stopped_by = stopped_by
        self.effects.items.append(Final(code, self._report(code)))
        if not self.stay:  # a lingering camera leaves only when stopped
            self._leave(force=code != EXIT_OK)
        elif self.living:
            # statuses of rounds not played yet, of neighbours that re-entered after their TERM (nobody
            # waits for those): taken now, as a finished camera takes what it hears
            for envelope in self.buffer.take():
                if self.phase == Phase.DONE:
                    self._while_finished(envelope)
                else:
                    self.buffer.append(envelope)

    def _report(self, code: int, utility: float | None = None) -> dict | None:
        """FINAL's fields the core knows (None: it never took an action); ``utility``: my action's, if
        just evaluated."""
        if self.action is None:
            return None
        if utility is None:
            utility = float(self._evaluate().utility[self.action])
        report = {"id": self.agent_id, "status": "final" if code == EXIT_OK else "stopped",
                  "stopped_by": self.stopped_by, "round": self.round, "position": list(self._position()),
                  "target": self.kb.target_name(self.action), "look_at": self.kb.look_at(self.action).tolist(),
                  "action": int(self.action), "expected_utility": utility,
                  "view": self._view(), "ignored": self.ignored}
        if self.stay:
            report |= {"reopenings": self.reopenings, "inspected": self.kb.facets_of(self.action).tolist(),
                       "revision": self.revision}
        return report

    def _ended(self, peer: str) -> bool:
        """``peer`` sent TERM: applied, or still buffered (of a round this camera has not played)."""
        return peer in self.model.terminated or any(e.sender == peer and e.type == "TERM" for e in self.buffer)

    def _unfinished(self) -> list[str]:
        """The live neighbours a finished camera lingers for."""
        return [p for p in self._live() if not self._ended(p)]

    def _leave(self, force: bool = False) -> None:
        """Leave once every live neighbour has sent TERM (or at once, ``force``), once."""
        if not self.left and (force or not self._unfinished()):
            self.left = True
            self.effects.items.append(Leave())

    def arrangement(self) -> list[tuple[str, tuple, str]]:
        """Every camera's (id, position, target) as this agent ends: its own and the others' it knows."""
        mine = [(self.agent_id, self._position(), self.kb.target_name(self.action))]
        return mine + [(name, tuple(map(float, i.position)), i.target)
                       for name, i in self.model.intentions().items() if name not in self.lost]

    def _view(self) -> dict[str, list[float] | None]:
        """Where this agent last knew each camera it negotiated with (None: dropped), for the launcher to
        check against what each of them reports."""
        intentions = self.model.intentions()
        return {peer: (None if peer in self.lost or peer not in intentions
                       else list(map(float, intentions[peer].position)))
                for peer in sorted(self.peers | self.lost | set(intentions))}
