"""The agent base: a fixed lifecycle with hooks, liveness and presence built in.

``start()`` opens the Zenoh session, subscribes to its messages, calls
``on_start``, registers the agent (record and liveliness token), prints
``READY agent <id> after <t> s of CPU`` and runs the loop until ``stop()``; ``on_stop`` runs on the way out, whatever the reason.
Messages that arrive before the loop runs wait in the bus inbox, so none is
lost to a slow start. PINGs are answered here, on a thread of their own so
that an agent busy computing a long round still answers. A peer is dropped
only when its liveliness token vanishes (the Zenoh runtime keeps it alive
while the process lives, busy or not); a peer this agent waits for and that
stays quiet for long, by its own pace, is PINGed (agents/liveness.py).
"""
from __future__ import annotations

import logging
import os
import queue
import signal
import threading
import time
from collections import deque

from agents.liveness import LivenessMonitor
from protocol import keys
from protocol.bus import MessageBus
from protocol.exits import EXIT_INFRA
from protocol.faults import LAUNCHER_PID, LinkFaults, cut_own_link, cut_round, kill_round, pause_round
from protocol.messages import ACK, BROADCAST, PING, TERM, TERM_COPIES, Envelope
from protocol.transport import ROUTER_GONE, RouterWatch, client_config, exit_on_sigterm, lease_for, open_session
from registry.registry import LaunchedWatcher, PresenceWatcher, Registration, new_record, token_there
from scene.errors import InputError

log = logging.getLogger(__name__)

TICK_S = 0.1
"""The longest wait for a message before the timers are looked at (a message ends the wait at once). At
0.02 s an idle agent cost 19 ms of CPU a second in wake-ups alone: 64 of them kept both cores busy."""
LEAVE_GRACE_S = 0.2
ROUTER_PATIENCE = 3
"""Leases without a router before an agent gives up on it (chaos: with one lease, an agent cut off for 10 s
on a loaded machine gave up before its client had reconnected)."""
ROUND_WINDOW = 9
"""Rounds whose lower median length sets when a round is late."""
LATE_CAP_TIMEOUTS = 4
"""A round is late after this many liveness timeouts at most, whatever the pace learned."""


class AgentBase:
    pull_when_late = False
    """Pull what awaited peers sent whenever a late round sends its copies, instead of on evidence (a peer
    heard in a later round): for agents whose rounds are not the team's lockstep rounds. Pulled only after
    a whole liveness timeout, each message a searcher lost cost two seconds (a lossy search of 90 looks:
    24 s); a PING is a liveness message, which no count of the negotiation includes."""
    keep_rounds: int | None = MessageBus.KEEP_ROUNDS
    """How many of its rounds an agent keeps what it sent, to send again to a peer that lost it."""

    def __init__(self, agent_id: str, session_id: str, connect: str, liveness_timeout_s: float = 2.0,
                 lease_s: float | None = None, sensor: dict | None = None, config_file: str | None = None,
                 faults: LinkFaults | None = None, fault_seed: tuple[int, ...] = (),
                 start_timeout_s: float = 30.0, scenario_faults: list = ()):
        self.agent_id, self.session_id, self.connect = agent_id, session_id, connect
        self.kill_round = kill_round(scenario_faults, agent_id)
        """An injected kill: this process SIGKILLs itself as it begins that round."""
        self.cut_round = cut_round(scenario_faults, agent_id)
        """An injected partition, (round, seconds): this process has its link cut as it begins that round."""
        self.pause_round = pause_round(scenario_faults, agent_id)
        """An injected pause: this process stops itself as it begins that round (its launcher resumes it)."""
        self.lease_s = lease_s if lease_s is not None else lease_for(liveness_timeout_s)
        self.config_file = config_file
        self.sensor = sensor or {}
        self.liveness = LivenessMonitor(liveness_timeout_s)
        self.peers: set[str] = set()
        """The live agents this one deals with (:meth:`concerns`)."""
        self.alive: set[str] = set()
        """Every agent of the session whose token is here, this one's peers or not."""
        self._awaited: set[str] = set()
        self.unreachable: set[str] = set()
        """Peers whose token is gone but whose process a launcher reports as living."""
        self.expected: set[str] = set()
        """The other cameras of the scenario, whom round 0 waits for."""
        self.start_timeout_s = start_timeout_s
        self.round = 0
        self.exit_code = 0
        self._next_msg_id = 0
        self._running = False
        self.unknown_senders = 0
        self.bus: MessageBus | None = None
        self.faults, self.fault_seed = faults, fault_seed
        self._pings: queue.Queue[Envelope | None] = queue.Queue()
        self._router_gone = threading.Event()
        self._send_lock = threading.Lock()
        self._presence: list = []
        """Join and leave events not acted on yet, in arrival order."""
        self._connected_since: float | None = None
        """Since when a router is connected (None: not now)."""
        self.retransmit_s = liveness_timeout_s / 4
        self._progress = (0, 0.0, self.retransmit_s)
        """(round, when it or the last resend began, wait before the next resend)."""
        self._round_began = 0.0
        self._round_times: deque[float] = deque(maxlen=ROUND_WINDOW)
        """How long the last rounds with every peer reachable took, seconds: a round is late only by that measure."""
        self._round_disturbed = False
        self._latest_round: dict[str, int] = {}
        """The latest round each peer has broadcast in: its broadcasts arrive in the order it sent them."""
        self._pulled: set[str] = set()
        """Peers PINGed in this round for what they sent and I lost."""
        self._ahead_since: dict[str, float] = {}
        """When each awaited peer was first seen ahead of this round."""
        self.wake_at: float | None = None
        """When the owner wants its next tick (monotonic seconds), if sooner than TICK_S from now."""

    # ---- hooks ---------------------------------------------------------------------------
    def on_start(self) -> None: ...
    def on_message(self, envelope: Envelope) -> None: ...
    def on_tick(self, now: float) -> None: ...
    def on_peer_joined(self, peer: str) -> None: ...
    def on_peer_lost(self, peer: str, reason: str) -> None: ...
    def on_stop(self) -> None: ...

    def on_router_lost(self) -> None:
        """The router has been gone for ROUTER_PATIENCE leases, or the launcher says it is: nothing can be
        negotiated any more."""
        self.stop(EXIT_INFRA)

    def accepts_sender(self, sender: str) -> bool:
        """Whether a message from ``sender``, not (yet) seen as a live peer, is taken."""
        return True

    def concerns(self, agent_id: str) -> bool:
        """Whether this agent deals with ``agent_id`` at all (its peers; under the local protocol, its
        neighbours only): every other agent's joins and leaves only count as presence. Each of 256
        agents watching the liveness of all the others was 1.3 cores of a 2-core machine."""
        return True

    def dropped(self) -> dict[str, int]:
        """Messages dropped so far, by reason."""
        return self.bus.decoder.counters() | {"unknown_sender": self.unknown_senders}

    def awaited(self) -> set[str]:
        """The peers whose silence is suspicious now (only they are PINGed): those this agent waits for.
        Asked once a tick."""
        return set(self.peers)

    def can_act(self) -> bool:
        """Whether ``on_tick`` would act at once: the next tick then takes what has arrived without waiting
        for more (a searcher whose turn it is again waited a whole tick for nothing, 0.1 s a look)."""
        return False

    # ---- fixed lifecycle -------------------------------------------------------------------
    def start(self) -> int:
        exit_on_sigterm()
        config = client_config(self.connect, self.lease_s, self.config_file)
        with open_session(config, self.connect) as session:
            if token_there(session, keys.alive(self.session_id, self.agent_id)):
                # two processes of one id would speak for one camera: the others could not tell their
                # messages apart, and the arrangement they agree on would place it twice
                raise InputError("vantage agent", "--id", f"camera {self.agent_id!r} is live in session "
                                 f"{self.session_id!r} already: stop it first, or start another id")
            self.session = session
            self.bus = MessageBus(session, self.session_id, self.agent_id, self.faults, self.fault_seed,
                                  on_ping=self._pings.put, keep_rounds=self.keep_rounds)
            responder = threading.Thread(target=self._answer_pings, name=f"{self.agent_id}-pings", daemon=True)
            responder.start()
            # ROUTER_PATIENCE leases without a router, not a liveness timeout: a cut link comes back, and the
            # client's reconnection may come seconds after it on a loaded machine (the launcher, which
            # watches its router, says at once when it is gone)
            self.router = RouterWatch(session, ROUTER_PATIENCE * self.lease_s)
            signal.signal(ROUTER_GONE, lambda *_: self._router_gone.set())
            presence = PresenceWatcher(session, self.session_id)
            self.launched = LaunchedWatcher(session, self.session_id)
            registration = None
            try:
                self.on_start()
                # the token says "ready to negotiate": declared after on_start, so that nobody PINGs an
                # agent still loading its knowledge base (it could not answer, and would be dropped)
                router = next(iter(session.info.routers_zid()), None)
                record = new_record(self.agent_id, self.session_id, os.getpid(), self.sensor,
                                    None if router is None else str(router))
                registration = Registration(session, record)
                self._running = True
                # the CPU this process took to be ready (from its fork, for one forked from the agent template)
                print(f"READY agent {self.agent_id} after {sum(os.times()[:2]):.3f} s of CPU", flush=True)
                while self._running:
                    self._step(presence)
            finally:
                self._running = False
                self.on_stop()
                presence.close()
                self.launched.close()
                self._pings.put(None)
                responder.join(timeout=1.0)
                self.bus.close()  # delayed messages leave before the token goes, so peers get them first
                if registration is not None:
                    registration.close()
        return self.exit_code

    def await_scene_server(self, client) -> None:
        """Wait for the session's scene server if it is not up yet (an agent started by hand, on another
        host, may come first); not under a Zenoh config of one's own: its access list may let this process
        see nothing, and a camera left out of it is told so at once (its first question gets no answer)."""
        if self.config_file is None:
            client.wait_until_up()

    def stop(self, exit_code: int = 0) -> None:
        self.exit_code = exit_code
        self._running = False

    def team_assembled(self, since: float, now: float) -> bool:
        """Whether round 0 may begin: every expected camera is here and every camera a launcher reports
        as started is ready, or those missing have been awaited for ``start_timeout_s`` (since ``since``)
        and no launcher reports their processes as living. A launcher starting 256 agents on 2 cores takes
        minutes: a neighbourhood that began at once waited for the rest through its neighbours' rounds and
        ran out of negotiation.timeout_s, and slowed the starts; a camera someone forgot to start never comes."""
        launched = self.launched.names() - {self.agent_id}
        missing = (self.expected - self.peers) | (launched - self.alive)
        return not missing or (now - since > self.start_timeout_s and not missing & launched)

    def begin_round(self, round_: int) -> None:
        """Enter ``round_``, before anything of it is sent."""
        self.round = round_
        if round_ == self.kill_round:
            log.info("fault: SIGKILL %s (itself, at round %d)", self.agent_id, round_)
            logging.shutdown()  # what is logged is written before the kill
            os.kill(os.getpid(), signal.SIGKILL)
        if round_ == self.pause_round and os.environ.get(LAUNCHER_PID):  # no launcher: nobody would resume it
            log.info("fault: SIGSTOP %s (itself, at round %d)", self.agent_id, round_)
            os.kill(os.getpid(), signal.SIGSTOP)
        if self.cut_round is not None and round_ == self.cut_round[0]:
            log.info("fault: link of %s cut for %g s (itself, at round %d)", self.agent_id, self.cut_round[1], round_)
            cut_own_link(self.cut_round[1])

    def new_msg_id(self) -> int:
        """The next msg_id of this agent (the PING responder takes them too)."""
        with self._send_lock:
            self._next_msg_id += 1
            return self._next_msg_id - 1

    def send(self, receiver: str, content, round_: int | None = None, timed: bool = False) -> Envelope:
        """Send ``content``; replies pass the round of the message they answer, so that a trace does not
        depend on when the answer happened to be sent. ``timed``: sent because of timing (PINGs and their
        ACKs), not the negotiation."""
        return self.transmit(receiver, content, self.round if round_ is None else round_, self.new_msg_id(),
                             self.round, timed or isinstance(content, PING))

    def transmit(self, receiver: str, content, round_: int, msg_id: int, epoch: int, timed: bool = False) -> Envelope:
        """Send ``content`` as message ``msg_id`` of ``round_``; ``epoch``: this agent's round as it decided to."""
        envelope = Envelope(msg_id=msg_id, sender=self.agent_id, receiver=receiver, session=self.session_id,
                            round=round_, content=content)
        self.bus.send(envelope, epoch=epoch, timed=timed)
        return envelope

    def broadcast(self, content) -> Envelope:
        return self.send(BROADCAST, content)

    def broadcast_term(self, position, round_: int | None = None) -> None:
        """The last message: TERM (of ``round_``, None: this agent's round), sent TERM_COPIES times with
        what went out just before it."""
        self.send(BROADCAST, TERM(position=tuple(map(float, position))), round_)
        for _ in range(TERM_COPIES - 1):
            self.bus.resend_recent()

    # ---- the loop --------------------------------------------------------------------------
    def _step(self, presence: PresenceWatcher) -> None:
        now = time.monotonic()
        if self._router_gone.is_set() or self.router.lost(now):
            # stdout, like READY and FINAL: the launcher reads it and says it once for everyone
            why = ("its launcher says it is gone" if self._router_gone.is_set()
                   else f"none for {self.router.timeout_s:g} s")
            print(f"ROUTER-LOST agent {self.agent_id}: no router at {self.connect} ({why})", flush=True)
            self.on_router_lost()
            return
        # everything that has arrived is taken at once: a message left queued would look like silence
        try:
            envelope = self.bus.inbox.get(block=False) if self.can_act() else self.bus.inbox.get(timeout=self._wait_s(now))
            while True:
                self._receive(envelope, time.monotonic())
                envelope = self.bus.inbox.get_nowait()
        except queue.Empty:
            pass
        self._presence_events(presence, now)
        now = time.monotonic()
        awaited = self.awaited()
        for peer in awaited - self._awaited:
            self.liveness.quiet_is_normal(peer, now)  # the clock starts when something is awaited
        progressed = bool(self._awaited - awaited)
        self._awaited = awaited
        self._retransmit_if_stalled(now, awaited, progressed)
        for peer in self.liveness.due(now, awaited & self.peers) if self.router.connected() else []:
            self.send(peer, PING())
        self.on_tick(now)

    def _wait_s(self, now: float) -> float:
        """How long the loop waits for a message: TICK_S, or less if the owner asked to be woken sooner."""
        if self.wake_at is None or self.wake_at <= now:
            self.wake_at = None
            return TICK_S
        return min(TICK_S, self.wake_at - now)

    def _presence_events(self, presence: PresenceWatcher, now: float) -> None:
        """Joins at once; a leave only after LEAVE_GRACE_S, since a peer's last messages and its token's
        end reach us on different threads; none while there is no router (every token vanishes then),
        nor until LEAVE_GRACE_S after it is back; a leave followed by a join of the same peer is a flap of
        this agent's own link (it was stopped or cut off), not a peer that went: the peer is kept."""
        while True:
            try:
                self._presence.append(presence.events.get_nowait())
            except queue.Empty:
                break
        if not self.router.connected():
            self._connected_since = None
            return
        self._connected_since = self._connected_since or now
        while self._presence:
            event = self._presence[0]
            if not event.joined and now - max(event.at, self._connected_since) < LEAVE_GRACE_S:
                break
            self._presence.pop(0)
            if event.agent_id == self.agent_id:
                continue
            (self.alive.add if event.joined else self.alive.discard)(event.agent_id)
            if not self.concerns(event.agent_id):
                continue
            rejoin = next((e for e in self._presence if e.agent_id == event.agent_id and e.joined), None)
            if not event.joined and rejoin is not None and event.agent_id in self.peers:
                self._presence.remove(rejoin)
                continue
            if event.joined and event.agent_id not in self.peers:
                self.peers.add(event.agent_id)
                self.liveness.heard(event.agent_id, now)
                self.on_peer_joined(event.agent_id)
            elif event.joined and event.agent_id in self.unreachable:
                self.unreachable.discard(event.agent_id)
                log.info("REACHABLE %s again", event.agent_id)
            elif not event.joined and event.agent_id in self.peers:
                self.unreachable.add(event.agent_id)
        # a peer whose token is gone is dropped only once no launcher reports its process as living: one
        # stopped, starved or cut off for longer than the lease is waited for, like any slow peer
        for peer in sorted(p for p in self.unreachable if self.launched.gone(p)):
            self.unreachable.discard(peer)
            self._lose(peer, "liveliness token vanished")

    def _retransmit_if_stalled(self, now: float, awaited: set[str], progressed: bool) -> None:
        """A round that does not end may wait for a peer that lost a message of mine (it is a round
        behind because of it): send the recent ones again to each peer I wait for, once the round has
        gone without progress (``progressed``: something awaited arrived since the last tick) for twice as
        long as rounds usually take here (at least retransmit_s, at most LATE_CAP_TIMEOUTS liveness
        timeouts), then after twice as long each time (up to that cap). A round whose statuses still
        arrive is slow, not stalled: 256 cameras' round 0 takes a loaded router tens of seconds to deliver,
        and copies by the clock from the round's start were 60 an original. Copies go only to those peers,
        and only when the round is late by this team's own pace: 64 agents on 2 cores take 5 s a round, and
        copies every half second were most of the traffic. The pace is the lower median of the last rounds in
        which no peer was unreachable: one that waited out a paused or cut-off peer says nothing of it
        (after a 19 s pause, each round waited 8-38 s for the repair of one lost message).
        What a peer sent and I lost I pull (a PING, answered with its recent messages) once there is
        evidence that it exists: the peer has broadcast in a later round than mine, so it has finished mine
        (_pull_from_ahead). PINGing every awaited peer of a long round instead stormed:
        40,202 of 44,294 messages at 64 agents, whose rounds are merely slow."""
        round_, since, wait = self._progress
        self._round_disturbed |= bool(self.unreachable)
        if round_ != self.round:
            if self._round_began and not self._round_disturbed:
                self._round_times.append(now - self._round_began)
            self._round_began, self._round_disturbed = now, bool(self.unreachable)
            self._pulled.clear()
            self._ahead_since.clear()
            self._progress = (self.round, now, min(max(self.retransmit_s, 2 * self._usual_round()),
                                                   LATE_CAP_TIMEOUTS * self.liveness.timeout_s))
        elif progressed:
            self._progress = (round_, now, wait)
        elif now - since > wait:
            for peer in sorted(awaited & self.peers):
                self.bus.resend_recent(to=peer)
                if self.pull_when_late:
                    self.send(peer, PING())
            # twice as long each time, up to the cap (copies every liveness timeout fed the router that
            # was behind already)
            self._progress = (self.round, now, max(min(2 * wait, LATE_CAP_TIMEOUTS * self.liveness.timeout_s), wait))
        if not self.pull_when_late:
            self._pull_from_ahead(awaited, now)

    def _pull_from_ahead(self, awaited: set[str], now: float) -> None:
        """PING, once a round, each peer still awaited half a liveness timeout after it was heard in a
        later round: what it sent me of this round was lost (a paused receiver, a dropped message), and
        its answer carries it again. The wait lets a reply of its (an RND, on the other subscriber) that
        its next broadcast overtook arrive first: a fault-free run must not PING."""
        for peer in sorted(awaited & self.peers):
            if self._latest_round.get(peer, -1) <= self.round or peer in self._pulled:
                self._ahead_since.pop(peer, None)
                continue
            since = self._ahead_since.setdefault(peer, now)
            if now - since >= self.liveness.timeout_s / 2:
                self._pulled.add(peer)
                self.send(peer, PING())

    def _usual_round(self) -> float:
        """Seconds: the lower median of the recent undisturbed rounds (of two, the quicker; 0 for none)."""
        times = sorted(self._round_times)
        return times[(len(times) - 1) // 2] if times else 0.0

    def _receive(self, envelope: Envelope, now: float) -> None:
        if envelope.receiver not in (BROADCAST, self.agent_id):
            return
        if envelope.sender not in self.peers and not self.accepts_sender(envelope.sender):
            self.unknown_senders += 1  # well-formed, but from nobody in this negotiation
            return
        if envelope.sender in self._awaited:  # of the others, nothing is expected: their silence is normal
            self.liveness.heard(envelope.sender, now)
        if envelope.sender in self.peers:
            if envelope.receiver == BROADCAST:  # a unicast may overtake a broadcast sent before it (two subscribers)
                self._latest_round[envelope.sender] = max(self._latest_round.get(envelope.sender, 0), envelope.round)
        self.on_message(envelope)

    def _answer_pings(self) -> None:
        """ACK every PING from a peer (or an expected one) as it arrives, until ``None`` is queued, and
        send the pinger again what I sent it lately: it waits for something of mine, which may be lost."""
        while (ping := self._pings.get()) is not None:
            if ping.receiver == self.agent_id and (ping.sender in self.peers or self.accepts_sender(ping.sender)):
                self.send(ping.sender, ACK(in_reply_to=ping.msg_id), ping.round, timed=True)
                self.bus.resend_recent(to=ping.sender)

    def _lose(self, peer: str, reason: str) -> None:
        self.peers.discard(peer)
        self.liveness.forget(peer)
        self.on_peer_lost(peer, reason)
