"""The rerun recording of an object search (SPEC 8), built from its trace.

Entities: ``world/room`` (the meshes), ``world/belief`` (the most probable cubes, coloured by
probability, after each look), ``world/searchers/<id>/path`` (the platform's path so far),
``world/searchers/<id>/sensed`` (the laser's hit points at the current position) and
``world/searchers/<id>/view`` (the view volume of the current look, from near to far of its angle
size), and the scalar ``search/detection`` (P[F] after each look). Timeline ``look``: the looks in the
order they were decided.
"""
from __future__ import annotations

import math

import numpy as np
import rerun as rr

from search.belief import Belief, CubeGrid
from search.detection import angle_sizes_at, camera_axes
from search.knowledge import SensedSphere
from search.sphere import Tessellation
from search.team import DetectionCurve, starts_of
from search.world import SearchWorld, load_meshes, load_triangles
from viewer import palette
from viewer.layout import search_layout

LOOK = "look"
BELIEF_CUBES = 3000
"""The most probable cubes drawn at each step: enough to see the distribution, few enough to scrub."""


def searcher_path(searcher: str) -> str:
    return f"world/searchers/{rr.escape_entity_path_part(searcher)}"


class SearchLog:
    def __init__(self, scenario, stream: rr.RecordingStream):
        self.scenario, self.stream = scenario, stream
        self.spec = scenario.spec.search
        self.ids = [camera.id for camera in scenario.cameras]
        self.grid = CubeGrid.of(self.spec)
        self.centres = self.grid.centres()
        self.belief = Belief.prior(self.spec, self.grid)
        self.curve = DetectionCurve(self.spec, self.grid)
        self.meshes = load_meshes(scenario)
        self.world = SearchWorld(self.spec, load_triangles(scenario, self.meshes), scenario.seed)
        self.directions = SensedSphere.directions(Tessellation.of(self.spec.sphere_divisions))
        self.paths: dict[str, list] = {}

    def log_room(self) -> None:
        stream = self.stream
        stream.send_blueprint(search_layout([searcher_path(searcher) for searcher in self.ids]))
        stream.set_time(LOOK, sequence=0)
        for name, mesh in self.meshes.items():
            stream.log(f"world/room/{rr.escape_entity_path_part(name)}",
                       rr.Mesh3D(vertex_positions=mesh.vertices, triangle_indices=mesh.faces,
                                 albedo_factor=(*palette.OCCLUDER, 60 if name == "Room" else 255)), static=True)
        self._log_belief()

    def log(self, messages: list[dict]) -> None:
        """Every searcher's start, then each action in the order it was decided."""
        results = {(m["sender"], m["content"]["seq"]): m["content"]["detected"] for m in messages if m["type"] == "RESULT"}
        for searcher, (x, y) in zip(self.ids, starts_of(self.spec, len(self.ids))):
            self._arrive(searcher, [x, y, self.spec.camera_height])
        actions = sorted((m for m in messages if m["type"] in ("LOOK", "MOVE")),
                         key=lambda m: (m["content"]["start_s"], self.ids.index(m["sender"]), m["content"]["seq"]))
        for step, message in enumerate(actions, start=1):
            self.stream.set_time(LOOK, sequence=step)
            content = message["content"]
            if message["type"] == "MOVE":
                self._arrive(message["sender"], content["position"])
                continue
            self._log_view(message["sender"], content)
            cubes, b = np.asarray(content["cubes"], dtype=np.int64), np.asarray(content["b"], dtype=float)
            self.stream.log("search/detection", rr.Scalars(self.curve.add(cubes, b)))
            if not results.get((message["sender"], content["seq"]), False):
                self.belief.fail(cubes, b)
            self._log_belief()

    def _arrive(self, searcher: str, position) -> None:
        self.paths.setdefault(searcher, []).append(list(position))
        colour = palette.cycle(self.ids.index(searcher))
        base = searcher_path(searcher)
        self.stream.log(f"{base}/path", rr.LineStrips3D([self.paths[searcher]], colors=colour))
        hits = np.asarray(position) + self.directions * self.world.laser(np.asarray(position, float), self.directions)[:, None]
        self.stream.log(f"{base}/sensed", rr.Points3D(hits, colors=colour, radii=0.02))

    def _log_view(self, searcher: str, look: dict) -> None:
        position = np.asarray(look["position"], dtype=float)
        size = angle_sizes_at(self.spec.detection, self.spec.region.min, self.spec.region.max, position)[look["zoom"]]
        x, y, axis = camera_axes(look["pan"], look["tilt"])
        corners = []
        for distance in (size.near, size.far):
            half_w, half_h = distance * math.tan(size.w / 2), distance * math.tan(size.h / 2)
            centre = position + axis * distance
            corners.append([centre + sx * half_w * x + sy * half_h * y for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
        near, far = corners
        strips = [[*near, near[0]], [*far, far[0]]] + [[position, c] for c in far]
        self.stream.log(f"{searcher_path(searcher)}/view",
                        rr.LineStrips3D(strips, colors=palette.cycle(self.ids.index(searcher))))

    def _log_belief(self) -> None:
        top = np.argsort(-self.belief.p, kind="stable")[:BELIEF_CUBES]
        top = top[self.belief.p[top] > 0]
        self.stream.log("world/belief", rr.Points3D(self.centres[top], colors=palette.ramp(self.belief.p[top]),
                                                    radii=float(self.grid.edge.min()) / 2))
