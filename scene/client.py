"""Asking the scene server (see :mod:`scene.server`) over Zenoh; failures raise :class:`SceneError`."""
from __future__ import annotations

import json

import numpy as np
import zenoh

from protocol import keys
from scene.feature_table import FeatureTable
from scene.target_set import TargetSet
from scene.npz import npz_arrays
from scene.signature import Signature

BATCH = 512


class SceneError(Exception):
    """The scene server answered with an error, or not at all."""

    def __init__(self, kind: str, message: str):
        super().__init__(f"scene server: {kind}: {message}")
        self.kind = kind


class SceneClient:
    def __init__(self, session: zenoh.Session, session_id: str, timeout_s: float = 30.0):
        self.session, self.session_id, self.timeout_s = session, session_id, timeout_s

    def ask(self, name: str, request: dict | None = None) -> bytes:
        payload = json.dumps(request or {}).encode()
        for reply in self.session.get(keys.scene(self.session_id, name), payload=payload, timeout=self.timeout_s):
            if reply.ok is not None:
                return reply.ok.payload.to_bytes()
            try:
                error = json.loads(reply.err.payload.to_bytes())
                raise SceneError(str(error["error"]), str(error["message"]))
            except (ValueError, KeyError, TypeError):
                raise SceneError("unreadable", repr(reply.err.payload.to_bytes()[:200])) from None
        raise SceneError("timeout", f"no reply to {name!r} within {self.timeout_s:.0f} s (is the scene server up?)")

    def targets(self) -> TargetSet:
        return TargetSet.from_bytes(self.ask("targets"))

    def candidates(self, entry: int) -> np.ndarray:
        return npz_arrays(self.ask("candidates", {"entry": entry}))["positions"]

    def features(self, entry: int, n_candidates: int) -> FeatureTable:
        """The whole feature table of a camera entry, fetched in batches of candidates."""
        parts = [FeatureTable.from_bytes(self.ask("features", {"entry": entry, "candidates": list(range(start, min(start + BATCH, n_candidates)))}))
                 for start in range(0, n_candidates, BATCH)]
        return concatenate_tables(parts)

    def signature(self) -> Signature:
        """The scene's signature (thesis 4.9), for recalling cases."""
        return Signature.from_json(json.loads(self.ask("signature")))

    def feasible(self, positions, body_radius: float) -> list[bool]:
        answer = json.loads(self.ask("collision", {"positions": np.asarray(positions).tolist(), "body_radius": body_radius}))
        return answer["feasible"]


def concatenate_tables(parts: list[FeatureTable]) -> FeatureTable:
    first = parts[0]
    stacked = {name: np.concatenate([getattr(part, name) for part in parts])
               for name in ("positions", "in_view", "visible", "in_focus", "resolved", "oriented", "inspected", "counts")}
    return FeatureTable(look_at=first.look_at, n_vertices=first.n_vertices, n_edges=first.n_edges,
                        n_faces=first.n_faces, **stacked)
