"""Asking the scene server (see :mod:`scene.server`) over Zenoh; failures raise :class:`SceneError`."""
from __future__ import annotations

import json
import logging
import threading
import time

import numpy as np
import zenoh

from protocol import keys
from protocol.transport import ServiceError
from scene.feature_table import ARRAY_NAMES, FeatureTable
from scene.target_set import TargetSet
from scene.npz import npz_arrays
from scene.signature import Signature

log = logging.getLogger(__name__)

BATCH = 512
SERVER_WAIT_S = 300.0
"""How long a process waits for its session's scene server to come up: as long as a launcher gives any
process it starts to be ready (an agent started by hand, on another host, may come before the server)."""


class SceneError(ServiceError):
    """The scene server answered with an error, or not at all."""

    def __init__(self, kind: str, message: str):
        super().__init__(f"scene server: {kind}: {message}")
        self.kind = kind


class SceneClient:
    def __init__(self, session: zenoh.Session, session_id: str, timeout_s: float = 30.0):
        self.session, self.session_id, self.timeout_s = session, session_id, timeout_s

    def wait_until_up(self, timeout_s: float = SERVER_WAIT_S) -> bool:
        """Whether the session's scene server is up (its liveliness token), waiting for it at most
        ``timeout_s``; if it is not, the first question says so."""
        up = threading.Event()

        def on_token(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.PUT:
                up.set()

        subscriber = self.session.liveliness().declare_subscriber(keys.scene_alive(self.session_id), on_token,
                                                                  history=True)
        try:
            if not up.wait(0.5):
                log.info("waiting for the scene server of session %s", self.session_id)
            return up.wait(timeout_s)
        finally:
            subscriber.undeclare()

    def ask(self, name: str, request: dict | None = None) -> bytes:
        payload = json.dumps(request or {}).encode()
        asked = time.monotonic()
        for reply in self.session.get(keys.scene(self.session_id, name), payload=payload, timeout=self.timeout_s):
            if reply.ok is not None:
                return reply.ok.payload.to_bytes()
            try:
                error = json.loads(reply.err.payload.to_bytes())
                raise SceneError(str(error["error"]), str(error["message"]))
            except (ValueError, KeyError, TypeError):
                raise SceneError("unreadable", repr(reply.err.payload.to_bytes()[:200])) from None
        if time.monotonic() - asked < self.timeout_s / 2:  # the router knew at once that nobody would answer
            raise SceneError("no answer", f"nobody answers {name!r} in session {self.session_id}: no scene server "
                             "runs in it, or the router's access list does not let this process ask (a secure "
                             "session's certificates made without this camera: run vantage certs again and "
                             "restart the router)")
        raise SceneError("timeout", f"no reply to {name!r} within {self.timeout_s:.0f} s (is the scene server up?)")

    def targets(self) -> TargetSet:
        return TargetSet.from_bytes(self.ask("targets"))

    def candidates(self, entry: int) -> np.ndarray:
        return npz_arrays(self.ask("candidates", {"entry": entry}))["positions"]

    def features(self, entry: int, n_candidates: int) -> FeatureTable:
        """The whole feature table of a camera entry."""
        targets = self.targets()
        return FeatureTable(look_at=targets.centroids, n_vertices=targets.n_vertices, n_edges=targets.n_edges,
                            n_faces=targets.n_faces, **self.feature_arrays(entry, n_candidates, ARRAY_NAMES))

    def feature_arrays(self, entry: int, n_candidates: int, names: tuple[str, ...]) -> dict[str, np.ndarray]:
        """``positions`` and the arrays ``names`` of an entry's feature table (:data:`ARRAY_NAMES`),
        fetched in batches of candidates into arrays allocated once: no second copy of a table is held."""
        arrays: dict[str, np.ndarray] = {}
        for start in range(0, n_candidates, BATCH):
            stop = min(start + BATCH, n_candidates)
            request = {"entry": entry, "candidates": list(range(start, stop)), "fields": list(names)}
            for name, values in npz_arrays(self.ask("features", request)).items():
                if name not in arrays:
                    arrays[name] = np.empty((n_candidates, *values.shape[1:]), dtype=values.dtype)
                arrays[name][start:stop] = values
        return arrays

    def inspected(self, entry: int, n_candidates: int, n_targets: int) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """The inspected facets of an entry's actions (a = c * T + t) in the scene server's layout for it:
        packed bits (C * T, ceil(F / 8)) uint8, into an array allocated once as :meth:`feature_arrays`
        does, or compressed rows: offsets (C * T + 1,) int64, facets (nnz,) int32."""
        packed, offsets, facets = None, [np.zeros(1, np.int64)], []
        for start in range(0, n_candidates, BATCH):
            stop = min(start + BATCH, n_candidates)
            part = npz_arrays(self.ask("inspected", {"entry": entry, "candidates": list(range(start, stop))}))
            if "packed" in part:
                if packed is None:
                    packed = np.empty((n_candidates * n_targets, part["packed"].shape[-1]), dtype=np.uint8)
                packed[start * n_targets:stop * n_targets] = part["packed"].reshape(-1, packed.shape[1])
            else:
                offsets.append(part["offsets"][1:] + offsets[-1][-1])
                facets.append(part["facets"])
        if packed is not None:
            return packed
        return np.concatenate(offsets), np.concatenate(facets)

    def neighbours(self) -> tuple[dict[int, frozenset[int]], int]:
        """Each camera entry's neighbour entries, and the neighbour graph's diameter (the local protocol's)."""
        answer = json.loads(self.ask("neighbours"))
        return {int(e): frozenset(near) for e, near in answer["entries"].items()}, int(answer["diameter"])

    def revision(self) -> int:
        """The number of the scene revision the server answers for (scene/event_feed.py)."""
        return int(json.loads(self.ask("revision"))["revision"])

    def signature(self) -> Signature:
        """The scene's signature (thesis 4.9), for recalling cases."""
        return Signature.from_json(json.loads(self.ask("signature")))

    def feasible(self, positions, body_radius: float) -> list[bool]:
        answer = json.loads(self.ask("collision", {"positions": np.asarray(positions).tolist(), "body_radius": body_radius}))
        return answer["feasible"]

