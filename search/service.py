"""The scene server's answers for a ``task: search`` scenario (``main``; served by scene/server.py's loop).

Queryables under ``vantage/<session>/scene/``:

- ``laser``: JSON ``{"position": [x, y, z]}`` -> JSON ``{"ranges": [...]}``, one per patch of the
  scenario's sensed-sphere tessellation, in the order of :meth:`search.sphere.Tessellation.centres`.
- ``influence``: JSON ``{"position", "pan", "tilt", "zoom"}`` -> JSON ``{"cubes": [...]}``: the cubes the
  look really can examine (true occlusion, b > 0); for checking a searcher's own idea of it.
- ``detect``: JSON ``{"searcher", "look", "position", "pan", "tilt", "zoom"}`` -> JSON ``{"detected": bool}``,
  drawn from b at the true target's cube with the seeded RNG. The true position is never sent.
"""
from __future__ import annotations

import json
import time

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from protocol.transport import exit_on_sigterm
from scene.queries import RequestError
from scene.fields import Point3
from scene.scenario import Scenario, load_scenario
from scene.server import serve_forever
from search.detection import angle_sizes_at, detection_values
from search.knowledge import SensedSphere
from search.sphere import Tessellation
from search.world import SearchWorld, load_triangles


class _Request(BaseModel):
    model_config = ConfigDict(extra="forbid")


class LaserRequest(_Request):
    position: Point3


class LookRequest(_Request):
    position: Point3
    pan: float = Field(allow_inf_nan=False)
    tilt: float = Field(allow_inf_nan=False)
    zoom: int = Field(ge=0)


class DetectRequest(LookRequest):
    searcher: int = Field(ge=0)
    look: int = Field(ge=0)


class SearchService:
    QUERIES = ("laser", "influence", "detect")

    def __init__(self, scenario: Scenario):
        self.spec = scenario.spec.search
        self.world = SearchWorld(self.spec, load_triangles(scenario), scenario.seed)
        self.directions = SensedSphere.directions(Tessellation.of(self.spec.sphere_divisions))

    def _inside(self, position) -> np.ndarray:
        point = np.asarray(position, dtype=float)
        if not self.spec.region.contains(point):
            raise RequestError("bad_request", f"position {list(position)} is outside the search region")
        return point

    def _size(self, origin: np.ndarray, zoom: int):
        sizes = angle_sizes_at(self.spec.detection, self.spec.region.min, self.spec.region.max, origin)
        if zoom >= len(sizes):
            raise RequestError("bad_request", f"zoom {zoom} does not exist here; there are {len(sizes)} angle sizes")
        return sizes[zoom]

    def laser(self, payload: bytes) -> bytes:
        origin = self._inside(LaserRequest.model_validate_json(payload).position)
        return json.dumps({"ranges": self.world.laser(origin, self.directions).tolist()}).encode()

    def influence(self, payload: bytes) -> bytes:
        request = LookRequest.model_validate_json(payload)
        origin = self._inside(request.position)
        centres = self.world.grid.centres()
        b = detection_values(centres - origin, request.pan, request.tilt, self._size(origin, request.zoom),
                             self.spec.detection)
        candidates = np.flatnonzero(b > 0)
        seen = candidates[self.world.sees(origin, centres[candidates])]
        return json.dumps({"cubes": seen.tolist()}).encode()

    def detect(self, payload: bytes) -> bytes:
        request = DetectRequest.model_validate_json(payload)
        origin = self._inside(request.position)
        detected = self.world.detect(request.searcher, request.look, origin, request.pan, request.tilt,
                                     self._size(origin, request.zoom))
        return json.dumps({"detected": detected}).encode()


def main(scenario_path: str, connect: str, session_id: str, agents: int | None = None,
         seed: int | None = None, config_file: str | None = None) -> int:
    """The scene server of a ``task: search`` scenario (``vantage scene-server`` on such a file)."""
    exit_on_sigterm()
    started = time.monotonic()
    scenario = load_scenario(scenario_path, agents=agents, seed=seed)
    return serve_forever(SearchService(scenario), scenario, connect, session_id, config_file, started)
