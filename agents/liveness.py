"""PING/ACK liveness of peers (thesis 4.6.3): after ``timeout_s`` of silence a peer is PINGed;
after ``max_unanswered`` unanswered PINGs it is dropped from the mental model."""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class _Peer:
    last_heard: float
    unanswered: int = 0
    last_ping: float | None = None


@dataclass
class LivenessMonitor:
    timeout_s: float
    max_unanswered: int = 3
    peers: dict[str, _Peer] = field(default_factory=dict)

    def heard(self, peer: str, now: float) -> None:
        """Any message from ``peer`` (an ACK to a PING included) proves it alive."""
        self.peers[peer] = _Peer(last_heard=now)

    def forget(self, peer: str) -> None:
        self.peers.pop(peer, None)

    def due(self, now: float) -> tuple[list[str], list[str]]:
        """Peers to PING now, and peers to drop now (sorted, for reproducible traces)."""
        ping, drop = [], []
        for name in sorted(self.peers):
            peer = self.peers[name]
            quiet_since = peer.last_heard if peer.last_ping is None else peer.last_ping
            if now - quiet_since < self.timeout_s:
                continue
            if peer.unanswered >= self.max_unanswered:
                drop.append(name)
            else:
                peer.unanswered += 1
                peer.last_ping = now
                ping.append(name)
        for name in drop:
            self.forget(name)
        return ping, drop
