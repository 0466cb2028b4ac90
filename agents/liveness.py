"""Suspicion of quiet peers, which never drops one: slow is not dead.

A peer is dead when its Zenoh liveliness token vanishes; the Zenoh runtime keeps that token alive on
threads of its own, so a peer that is merely busy (a long round, 64 agents on 2 cores) keeps it, and a
peer that is stopped or gone loses it after the lease. Everything short of that is suspicion: each
peer's messages so far give the mean time between them, and the peer is suspected once the silence is
long in those terms (phi accrual, Hayashibara et al. 2004, with exponential inter-arrival times as
Cassandra uses: phi = silence / (mean x ln 10)), and never before ``timeout_s``. A suspected peer is
PINGed (its ACK, or anything it sends, clears the suspicion), then PINGed again only after twice the
wait, up to ``MAX_BACKOFF`` timeouts, so that many slow peers cost few messages.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

PHI_SUSPECT = 8.0
"""Suspect at phi 8: a silence of 18 mean gaps, which regular traffic is ~1e-8 likely to leave."""
WINDOW = 100
MAX_BACKOFF = 8
BURST_S = 0.1
"""Messages closer than this are one burst (a round's statuses and answers): the pace is burst to burst."""


@dataclass
class _Peer:
    last_heard: float
    gaps: deque = field(default_factory=lambda: deque(maxlen=WINDOW))
    next_ping: float | None = None
    """When the next PING may go (None: not suspected)."""
    wait: float = 0.0


@dataclass
class LivenessMonitor:
    timeout_s: float
    peers: dict[str, _Peer] = field(default_factory=dict)
    pings: int = 0
    calm_until: float = math.inf
    """No peer can be due before then (a lower bound, kept as peers are heard): every tick asks, and most
    ticks come long before any silence could count."""

    def heard(self, peer: str, now: float) -> None:
        """Any message from ``peer`` (an ACK to a PING included): its silence ends."""
        known = self.peers.get(peer)
        if known is None:
            self.peers[peer] = _Peer(last_heard=now)
            self._may_be_due(now)
            return
        if now - known.last_heard >= BURST_S:
            known.gaps.append(now - known.last_heard)
            known.last_heard = now
        known.next_ping, known.wait = None, 0.0
        self._may_be_due(known.last_heard)

    def quiet_is_normal(self, peer: str, now: float) -> None:
        """Nothing is expected from ``peer`` now: its silence does not count (and teaches nothing)."""
        known = self.peers.get(peer)
        if known is None:
            self.peers[peer] = _Peer(last_heard=now)
        else:
            known.last_heard, known.next_ping, known.wait = now, None, 0.0
        self._may_be_due(now)

    def _may_be_due(self, last_heard: float) -> None:
        # a margin far above the rounding of ``now - last_heard < timeout_s`` against ``now < last_heard + timeout_s``
        self.calm_until = min(self.calm_until, last_heard + self.timeout_s - 1e-9)

    def forget(self, peer: str) -> None:
        self.peers.pop(peer, None)

    def phi(self, peer: str, now: float) -> float:
        """Suspicion of ``peer``: -log10 of the chance that a live peer stays this quiet."""
        known = self.peers[peer]
        mean = max(sum(known.gaps) / len(known.gaps), 1e-3) if known.gaps else self.timeout_s
        return (now - known.last_heard) / (mean * math.log(10))

    def due(self, now: float, awaited: set[str]) -> list[str]:
        """Peers to PING now, of those ``awaited`` (sorted, for reproducible traces): the others are
        expected to be quiet, and looking at them every tick made each agent's tick grow with the team."""
        if now < self.calm_until:
            return []
        ping = []
        for name in sorted(awaited & self.peers.keys()):
            peer = self.peers[name]
            if now - peer.last_heard < self.timeout_s or self.phi(name, now) < PHI_SUSPECT:
                continue
            if peer.next_ping is None or now >= peer.next_ping:
                peer.wait = self.timeout_s if peer.next_ping is None else min(2 * peer.wait, MAX_BACKOFF * self.timeout_s)
                peer.next_ping = now + peer.wait
                ping.append(name)
        self.pings += len(ping)
        self.calm_until = math.inf
        for peer in self.peers.values():  # a peer is due once silent a timeout, and not before its next PING
            since = peer.last_heard if peer.next_ping is None else max(peer.last_heard, peer.next_ping - self.timeout_s)
            self._may_be_due(since)
        return ping
