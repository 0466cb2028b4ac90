"""The scene server: loads a scenario's scene once and answers geometry queries over Zenoh.

``vantage scene-server SCENARIO --connect ENDPOINT --session ID``. Queryables
under ``vantage/<session>/scene/``:

- ``targets``: the target set (npz of :class:`~scene.model.TargetSet`).
- ``candidates``: JSON ``{"entry": e}`` -> npz ``positions`` of that entry's candidates.
- ``features``: JSON ``{"entry": e, "candidates": [ids]}`` or ``{"entry": e, "positions": [[x, y, z]]}``
  -> npz of a :class:`~scene.feature_table.FeatureTable` (per vertex in view / visible / in focus, per
  edge resolved, per facet oriented / inspected, counts for the utilities); with ``"fields": [names]``
  only ``positions`` and those arrays.
- ``inspected``: JSON ``{"entry": e, "candidates": [ids]}`` -> npz of those candidates' actions'
  inspected facets, in the layout that is smaller for the whole entry (the same for every batch):
  ``packed`` bits as ``features`` has them, or compressed rows ``offsets`` and ``facets``
  (scene/inspected_rows.py). All a coverage-mode agent needs: computed without the full tables.
- ``focus``: JSON ``{"entry": e, "camera": [x, y, z], "look_at": [x, y, z], "points": [[x, y, z]]}``
  -> JSON depths and in-focus flags.
- ``collision``: JSON ``{"positions": [[x, y, z]], "body_radius": r}`` -> JSON feasible flags (python-fcl).
- ``signature``: JSON of the scene's :class:`~scene.signature.Signature` (thesis 4.9), for the case bases.
- ``revision``: JSON ``{"revision": n}``, the scene revision every answer is of (scene/event_feed.py applies
  events: a put on ``vantage/<s>/control/event``, a notice on ``vantage/<s>/scene/revised``).

Every failure is a typed error reply ``{"error": KIND, "message": TEXT}``, never a timeout
(scene/queries.py). A ``task: search`` scenario is served by search/service.py instead.
"""
from __future__ import annotations

import json
import time
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from protocol import keys
from protocol.transport import client_config, exit_on_sigterm, lease_for, open_session, wait_for_signal
from scene.candidates import feasible_mask
from scene.event_feed import EventApplier
from scene.feature_table import ARRAY_NAMES
from scene.neighbours import NeighbourGraph, neighbour_graph
from scene.npz import arrays_to_npz
from scene.problem import Problem, build_problem
from scene.queries import RequestError, serve
from scene.fields import Point3
from scene.scenario import load_scenario
from scene.signature import signature_of

MAX_BATCH = 4096


class _Request(BaseModel):
    model_config = ConfigDict(extra="forbid")


class CandidatesRequest(_Request):
    entry: int = 0


class FeaturesRequest(_Request):
    entry: int = 0
    candidates: list[int] | None = Field(default=None, max_length=MAX_BATCH)
    positions: list[Point3] | None = Field(default=None, max_length=MAX_BATCH)
    fields: list[Literal[ARRAY_NAMES]] | None = None
    """Only these arrays (and ``positions``): an agent holds two of the six bit arrays."""


class InspectedRequest(_Request):
    entry: int = 0
    candidates: list[int] = Field(max_length=MAX_BATCH)


class FocusRequest(_Request):
    entry: int = 0
    camera: Point3
    look_at: Point3
    points: list[Point3] = Field(max_length=100_000)


class CollisionRequest(_Request):
    positions: list[Point3] = Field(max_length=100_000)
    body_radius: float = Field(ge=0)


class SceneService:
    """The answers, independent of Zenoh (the queryables only move bytes)."""

    QUERIES = ("targets", "candidates", "features", "inspected", "focus", "collision", "signature", "neighbours",
               "revision")

    def __init__(self, problem: Problem):
        self.problem = problem
        self._graph: NeighbourGraph | None = None
        self._targets: bytes | None = None
        self.number = 0
        """The number of the scene revision answered for (scene/revision.py, scene/event_feed.py)."""

    def take(self, revision) -> frozenset[int]:
        """Answer for a new scene revision from now on (its graph and target set made before: a query
        meanwhile gets the old revision's, whole); the camera entries whose neighbourhood it changed (every
        one if the diameter did: each camera's termination waits that long), which ask again."""
        before = self._graph
        graph = neighbour_graph(revision.problem) if before is not None else None
        targets = revision.problem.scene.targets.to_bytes()
        self.problem, self._graph, self._targets, self.number = revision.problem, graph, targets, revision.number
        if before is None:
            return frozenset()
        if graph.diameter != before.diameter:
            return frozenset(graph.entries)
        return frozenset(e for e, near in graph.entries.items() if before.entries.get(e) != near)

    def revision(self, _: bytes) -> bytes:
        return json.dumps({"revision": self.number}).encode()

    def _model(self, entry: int):
        if entry not in self.problem.models:
            raise RequestError("bad_request", f"no camera entry {entry}; entries are {sorted(self.problem.models)}")
        return self.problem.models[entry]

    def targets(self, _: bytes) -> bytes:
        """Serialised once a revision: every agent asks (a 256-camera plant's target set is 2 MB of npz)."""
        if self._targets is None:
            self._targets = self.problem.scene.targets.to_bytes()
        return self._targets

    def candidates(self, payload: bytes) -> bytes:
        request = CandidatesRequest.model_validate_json(payload or b"{}")
        return arrays_to_npz(positions=self._model(request.entry).candidates)

    def features(self, payload: bytes) -> bytes:
        request = FeaturesRequest.model_validate_json(payload)
        model = self._model(request.entry)
        if (request.candidates is None) == (request.positions is None):
            raise RequestError("bad_request", "give exactly one of candidates or positions")
        names = None if request.fields is None else tuple(request.fields)
        if request.positions is not None:
            return self.problem.features_at(model, np.asarray(request.positions, dtype=np.float64)).to_bytes(names)
        return self.problem.features(request.entry).subset(_candidate_ids(request.candidates, model)).to_bytes(names)

    def inspected(self, payload: bytes) -> bytes:
        request = InspectedRequest.model_validate_json(payload)
        ids = _candidate_ids(request.candidates, self._model(request.entry))
        return arrays_to_npz(**self.problem.inspected_rows(request.entry).served(ids))

    def focus(self, payload: bytes) -> bytes:
        request = FocusRequest.model_validate_json(payload)
        optics = self._model(request.entry).optics
        camera, look_at = np.asarray(request.camera), np.asarray(request.look_at)
        axis = look_at - camera
        if not np.linalg.norm(axis) > 0:
            raise RequestError("bad_request", "camera and look_at coincide")
        depth = (np.asarray(request.points).reshape(-1, 3) - camera) @ (axis / np.linalg.norm(axis))
        in_focus = (depth >= optics.near) & (depth <= optics.far)
        return json.dumps({"near": optics.near, "far": optics.far, "depth": depth.tolist(),
                           "in_focus": in_focus.tolist()}).encode()

    def neighbours(self, _: bytes) -> bytes:
        """Each camera entry's neighbour entries and the graph's diameter (scene/neighbours.py), computed
        once: an agent tells its neighbours by their entries, also cameras started by hand."""
        if self._graph is None:
            self._graph = neighbour_graph(self.problem)
        return json.dumps({"entries": {str(e): sorted(near) for e, near in self._graph.entries.items()},
                           "diameter": self._graph.diameter}).encode()

    def signature(self, _: bytes) -> bytes:
        return json.dumps(signature_of(self.problem.scene).to_json()).encode()

    def collision(self, payload: bytes) -> bytes:
        request = CollisionRequest.model_validate_json(payload)
        positions = np.asarray(request.positions, dtype=np.float64).reshape(-1, 3)
        feasible = feasible_mask(self.problem.scene, self.problem.collisions, positions, request.body_radius)
        return json.dumps({"feasible": feasible.tolist()}).encode()


def _candidate_ids(candidates: list[int], model) -> np.ndarray:
    ids = np.asarray(candidates, dtype=np.int64)
    if len(ids) and (ids.min() < 0 or ids.max() >= len(model.candidates)):
        raise RequestError("bad_request", f"candidate ids must lie in [0, {len(model.candidates)})")
    return ids


def main(scenario_path: str, connect: str, session_id: str, agents: int | None = None,
         seed: int | None = None, mode: str | None = None, config_file: str | None = None,
         warm_events: bool = False) -> int:
    """The scene server of an inspection scenario: what its agents fetch computed once, before anyone
    asks: in coverage mode the inspected facets of every action (a 256-camera plant's: 7 s and 9 MB, its
    full tables 80 s and 3.6 GB), in thesis mode the feature tables."""
    exit_on_sigterm()
    started = time.monotonic()
    scenario = load_scenario(scenario_path, agents=agents, seed=seed, mode=mode)
    problem = build_problem(scenario)
    problem.agents_tables()
    return serve_forever(SceneService(problem), scenario, connect, session_id, config_file, started, events=True,
                         warm_events=warm_events)


def serve_forever(service, scenario, connect: str, session_id: str, config_file: str | None, started: float,
                  events: bool = False, warm_events: bool = False) -> int:
    """Answer ``service``'s queries under the session's scene keys, with the scene's liveliness token held,
    until SIGTERM; READY once answering (``started``: when the process began, monotonic seconds). With
    ``events``, scene events are applied as they come (scene/event_feed.py); ``warm_events``: the
    geometry they need is loaded beforehand."""
    lease = lease_for(scenario.spec.negotiation.liveness_timeout_s)
    with open_session(client_config(connect, lease, config_file), connect) as session:
        serve(session, session_id, service)
        applier = EventApplier(session, session_id, service, warm=warm_events) if events else None
        token = session.liveliness().declare_token(keys.scene_alive(session_id))
        print(f"READY scene-server {session_id} ready in {time.monotonic() - started:.2f}s", flush=True)
        try:
            wait_for_signal()
        except KeyboardInterrupt:
            pass
        finally:
            token.undeclare()
            if applier is not None:
                applier.close()
    return 0
