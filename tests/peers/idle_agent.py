"""A test peer: the agent base with no negotiation, reporting presence events on stdout."""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from agents.base import AgentBase  # noqa: E402


class IdleAgent(AgentBase):
    def on_peer_joined(self, peer: str) -> None:
        print(f"JOINED {peer} {time.time():.6f}", flush=True)

    def on_peer_lost(self, peer: str, reason: str) -> None:
        print(f"LOST {peer} {time.time():.6f} {reason}", flush=True)

    def on_message(self, envelope) -> None:
        print(f"GOT {envelope.type} from {envelope.sender}", flush=True)


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--id", required=True)
    parser.add_argument("--session", required=True)
    parser.add_argument("--connect", required=True)
    parser.add_argument("--liveness", type=float, default=2.0)
    parser.add_argument("--lease", type=float, default=None)
    args = parser.parse_args()
    agent = IdleAgent(args.id, args.session, args.connect, args.liveness, args.lease, sensor={"kind": "idle"})
    sys.exit(agent.start())
