"""The message bus: the Zenoh router process, and an agent's endpoint on it.

``vantage bus --listen tcp/127.0.0.1:PORT`` runs the router. An agent's
:class:`MessageBus` publishes envelopes under ``vantage/<session>/msg/<to>/<from>``
and queues every valid message addressed to it or to all; everything else is
dropped and counted by its :class:`~protocol.codec.Decoder`.
"""
from __future__ import annotations

import json
import queue
import threading
from collections.abc import Callable

import psutil
import zenoh

from protocol import keys
from protocol.codec import Decoder, encode
from protocol.faults import FaultyLink, LinkFaults
from protocol.messages import BROADCAST, Envelope
from protocol.transport import Unreachable, exit_on_sigterm, wait_for_signal, zenoh_config

READY = "READY"
MAX_SESSIONS = 10_000
"""Clients a router takes: Zenoh's default is 1,000, fewer than a region of a large floor has (every
camera, and its launcher's and scene server's sessions, is one); 256 agents here used 258."""
ACCEPT_PENDING = 1_000
"""Connections a router lets wait in their handshake: Zenoh's default is 100, and cameras started by hand
all at once (a host of a floor restarting) come faster than a loaded router shakes hands; a run starts
at most twice the cores of agents at a time (launch/session.py)."""


def main(listen: str, lease_s: float = 2.0, config_file: str | None = None, connect: list[str] = ()) -> int:
    """Run a Zenoh router on ``listen`` until SIGTERM or SIGINT; READY names the endpoint it listens on
    (with port 0, the port the OS gave it: a port probed free and bound later may be taken between).
    ``connect``: other routers to join; Zenoh routers so joined route among themselves (link state), so
    each host's processes are clients of their own router and a message crosses to another router only
    where a subscriber of it is attached (docs/operations.md)."""
    exit_on_sigterm()
    config = zenoh_config("router", listen=[listen], connect=list(connect), lease_s=lease_s, config_file=config_file)
    config.insert_json5("transport/unicast/max_sessions", json.dumps(MAX_SESSIONS))
    config.insert_json5("transport/unicast/accept_pending", json.dumps(ACCEPT_PENDING))
    try:
        router = zenoh.open(config)
    except zenoh.ZError as error:  # a port in use, an unreadable certificate: Zenoh's first line says which
        raise Unreachable(f"cannot listen on {listen}: {str(error).split(' at ')[0].strip()}") from None
    try:
        with router:
            print(f"{READY} bus {bound_endpoint(listen)}", flush=True)
            wait_for_signal()
    except KeyboardInterrupt:
        return 0


def bound_endpoint(listen: str) -> str:
    """``listen`` (``SCHEME/HOST:PORT``) with the port this process listens on in place of port 0."""
    scheme, address = listen.split("/", 1)
    host, port = address.rsplit(":", 1)
    if port != "0":
        return listen
    ports = sorted({s.laddr.port for s in psutil.Process().net_connections("tcp") if s.status == psutil.CONN_LISTEN})
    if len(ports) != 1:
        raise Unreachable(f"cannot tell the port the router bound for {listen}: it listens on {ports or 'none'}")
    return f"{scheme}/{host}:{ports[0]}"


class MessageBus:
    """One agent's endpoint: send envelopes, receive decoded ones in arrival order.

    Received messages wait in :attr:`inbox` (a thread-safe queue) so that the
    agent's own thread, never a Zenoh callback thread, acts on them. What was
    sent in recent rounds is kept, so that it can be sent again, to one peer
    that may have missed it (receivers drop what they already have). PINGs are also
    handed to ``on_ping`` as they arrive, so that an agent busy computing still
    proves itself alive; ``send`` may be called from several threads.
    """

    KEEP_ROUNDS = 2

    def __init__(self, session: zenoh.Session, session_id: str, agent_id: str, faults: LinkFaults | None = None,
                 fault_seed: tuple[int, ...] = (), on_ping: Callable[[Envelope], None] | None = None,
                 keep_rounds: int | None = KEEP_ROUNDS):
        """``keep_rounds``: how many of my rounds what I sent is kept to be sent again; None: all of it."""
        self.session, self.session_id, self.agent_id = session, session_id, agent_id
        self.keep_rounds = keep_rounds
        self.decoder = Decoder(session_id)
        self.inbox: queue.Queue[Envelope] = queue.Queue()
        self.sent = 0
        self.received = 0
        """Valid messages of the session from others that reached this agent, each once (a copy of one
        already had is dropped as a duplicate)."""
        self.resent = 0
        self._faults = FaultyLink(self._put, faults, fault_seed) if faults and faults.any else None
        self._recent: list[tuple[int, str, bytes]] = []
        """(the round it is kept as of, receiver, payload) of the last ``keep_rounds`` rounds."""
        self.on_ping = on_ping
        self._lock = threading.Lock()
        self._send_lock = threading.Lock()
        # The router delivers only what is addressed to this agent or to all: with one subscriber to
        # every message, each of 64 agents took in the ~8,000 FP answers the others exchange. The two
        # subscribers call back on two threads, so a peer's unicast and its next broadcast may arrive
        # swapped: nothing depends on their order (statuses are applied by round, answers by the FP
        # they answer, seniority numbers never change).
        self.group: str | None = None
        """The group this agent's broadcasts go to (its neighbours listen to it), None: to all."""
        self.heard: set[str] | None = None
        """The broadcast groups subscribed to (local protocol); None: the broadcasts to all."""
        self._subscribers = [session.declare_subscriber(expression, self._handler())
                             for expression in (keys.inbox(session_id, agent_id), keys.broadcasts(session_id))]

    def listen_nearby(self, group: str, groups: list[str]) -> None:
        """Broadcast to ``group`` and hear the broadcasts of ``groups`` only (the local protocol: one's own
        and the neighbour entries'), and of cameras of no known entry; one of those (``group`` is
        keys.ANY_GROUP) hears every group. Called before this agent's token is declared: no neighbour
        sends it a status before that; called again (a scene revision widened the neighbourhood), it hears
        the new groups too."""
        wanted = {"*"} if group == keys.ANY_GROUP else {*groups, keys.ANY_GROUP}
        if self.heard is None:
            self._subscribers.pop().undeclare()  # the broadcasts to all
            self.heard = set()
        self._subscribers += [self.session.declare_subscriber(keys.nearby(self.session_id, g), self._handler())
                              for g in sorted(wanted - self.heard)]
        self.heard |= wanted
        self.group = group

    def _handler(self) -> zenoh.handlers.Callback:
        """``_on_sample`` run on the Zenoh thread that received the sample: a Python callback gets a Python
        thread of its own per subscriber otherwise, and a camera of a plant subscribes to ~20 groups
        (the decoding is short, and only what it shares with the agent's thread is locked)."""
        return zenoh.handlers.Callback(self._on_sample, indirect=False)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        with self._lock:
            envelope = self.decoder.decode(sample.payload.to_bytes(), str(sample.key_expr))
            mine = envelope is not None and envelope.sender != self.agent_id
            self.received += mine
        if mine:
            if envelope.type == "PING" and self.on_ping is not None:
                self.on_ping(envelope)
            self.inbox.put(envelope)

    def send(self, envelope: Envelope, epoch: int = 0, timed: bool = False) -> None:
        """Publish ``envelope``; ``timed``: timing made it (a PING, its ACK), not the negotiation, which
        matters to injected faults (protocol/faults.py). ``epoch`` is the sender's round now (replies may carry an older one, or
        a newer one: an RND sent in round 1 answers an RNR of round 2, and is kept as of round 2, since
        its asker waits for it as long as that round lasts; kept as of round 1, it was gone from the
        copies when lost, and its asker waited for ever)."""
        payload = encode(envelope)
        with self._send_lock:
            if self.keep_rounds is not None:
                self._recent = [entry for entry in self._recent if entry[0] > epoch - self.keep_rounds]
            self._recent.append((max(epoch, envelope.round), envelope.receiver, payload))
            identity = None if timed else (envelope.receiver, envelope.type, envelope.round)
            self._publish(keys.message(self.session_id, envelope.receiver, self.agent_id, self.group), payload, identity)
            self.sent += 1

    def resend_recent(self, to: str = BROADCAST) -> None:
        """Publish again what was sent in the last KEEP_ROUNDS rounds: to one peer, what was sent to it
        or to all (a copy only it receives); to all, the broadcasts."""
        with self._send_lock:
            key = keys.message(self.session_id, to, self.agent_id, self.group)
            for _, receiver, payload in self._recent:
                if receiver in (BROADCAST, to):
                    self._publish(key, payload, None)  # sent again because a round was slow: timing
                    self.resent += 1

    def _publish(self, key: str, payload: bytes, identity: tuple[str, str, int] | None) -> None:
        if self._faults is not None:
            self._faults.send(key, payload, identity)
        else:
            self._put(key, payload)

    def _put(self, key: str, payload: bytes) -> None:
        self.session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)

    def close(self) -> None:
        if self._faults is not None:
            self._faults.close()
        for subscriber in self._subscribers:
            subscriber.undeclare()
        self._subscribers.clear()
