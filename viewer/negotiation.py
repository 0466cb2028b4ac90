"""One negotiation as a rerun recording, on a ``round`` timeline.

Entities (rerun's log_time timeline comes with every row):

- ``world/scene/targets/<name>``, ``world/scene/occluders/<name>``: meshes; targets in their own colours,
  at the end their facets coloured by the camera that inspects them (uninspected: dark grey)
- ``world/candidates/entry-<k>``: candidate viewpoints coloured by their best local utility (eq 4.3)
- ``world/agents/<id>``: each agent's current intention, one pose per round, under a static pinhole
  with the camera's real field of view; ``world/agents/<id>/view``: the final view, ray cast
- ``world/conflicts``: red segments between conflicting intentions, each round
- ``messages``: one text row per message (type, from, to, position, utility)
- ``utility/<id>``, ``utility/global``, ``coverage/percent``: scalar plots, each round
"""
from __future__ import annotations

import numpy as np
import rerun as rr

from protocol.trace import message_data
from scene.camera_frame import world_from_camera
from scene.conflict import conflict
from scene.evaluation import Placement, evaluate
from scene.problem import Problem
from scene.render import PinholeView, SceneRenderer, colour_image
from viewer import palette
from viewer.layout import negotiation_layout

ROUND = "round"
VIEW_SIZE = (320, 240)
LEVELS = {"NAK": rr.TextLogLevel.WARN, "TERM": rr.TextLogLevel.DEBUG, "PING": rr.TextLogLevel.TRACE}


def agent_path(camera_id: str) -> str:
    return f"world/agents/{rr.escape_entity_path_part(camera_id)}"


def target_path(name: str) -> str:
    return f"world/scene/targets/{rr.escape_entity_path_part(name)}"


class NegotiationLog:
    """Feeds messages (in trace order or as they arrive) and the final placement into a recording stream.

    A round is logged once a message of a later round arrives, or at :meth:`finish`.
    """

    def __init__(self, problem: Problem, stream: rr.RecordingStream):
        self.problem, self.stream = problem, stream
        self.cameras = {camera.id: camera for camera in problem.scenario.cameras}
        self.camera_index = {camera_id: k for k, camera_id in enumerate(self.cameras)}
        self.intentions: dict[str, Placement] = {}
        self.final_views: dict[str, np.ndarray] = {}
        """camera id -> (h, w, 3) uint8 ray-cast view, filled by :meth:`finish`."""
        self.facet_colours: np.ndarray | None = None
        """(F, 3) uint8 colour of each target facet by the camera inspecting it, filled by :meth:`finish`."""
        self._open_round = 0

    # -- static content -------------------------------------------------------------------------
    def log_scene(self) -> None:
        stream, scene = self.stream, self.problem.scene
        stream.send_blueprint(negotiation_layout([agent_path(camera_id) for camera_id in self.cameras]))
        stream.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        stream.set_time(ROUND, sequence=0)
        self._log_objects()
        self._log_candidates()
        for camera_id, camera in self.cameras.items():
            view = self._view_of(camera_id, np.zeros(3), np.array([1.0, 0.0, 0.0]))
            depth = min(self.problem.model_of(camera).optics.focus_distance, scene.diagonal / 4)
            stream.log(agent_path(camera_id), rr.Pinhole(focal_length=view.focal_pixels, width=view.width,
                                                         height=view.height, image_plane_distance=depth,
                                                         color=palette.cycle(self.camera_index[camera_id])),
                       static=True)

    def _log_objects(self) -> None:
        """The targets and occluders as the scene has them now."""
        stream, scene = self.stream, self.problem.scene
        for k, name in enumerate(scene.targets.names):
            self._log_target_facets(k, np.tile(self._target_colour(k), (self._faces_of(k).sum(), 1)))
        for obj in scene.objects:
            if not obj.is_target:
                stream.log(f"world/scene/occluders/{rr.escape_entity_path_part(obj.name)}",
                           rr.Mesh3D(vertex_positions=obj.mesh.vertices, triangle_indices=obj.mesh.faces,
                                     albedo_factor=palette.OCCLUDER), static=True)

    def revised(self, problem: Problem, lines: list[str]) -> None:
        """A living session's new arrangement: what happened since (events, cameras gone or added) on the
        timeline at the current round, and the scene's objects as its latest revision has them."""
        self.stream.set_time(ROUND, sequence=self._open_round)
        for line in lines:
            self.stream.log("messages", rr.TextLog(line, level=rr.TextLogLevel.WARN))
        if problem.scene is not self.problem.scene:
            self.problem = problem
            self._log_objects()

    def _log_candidates(self) -> None:
        beta = self.problem.scenario.utility.beta
        for entry, model in self.problem.models.items():
            best = self.problem.features(entry).local_utility(beta).max(axis=1)
            radius = 0.08 * self.problem.scenario.cameras[0].voxel_size
            self.stream.log(f"world/candidates/entry-{entry}",
                            rr.Points3D(model.candidates, colors=palette.ramp(best), radii=radius), static=True)

    # -- the negotiation --------------------------------------------------------------------------
    def add(self, message: dict) -> None:
        """One trace record (a wire envelope as :func:`protocol.codec.to_wire` gives it)."""
        if message["round"] > self._open_round:
            self._close_rounds(message["round"])
        self.stream.set_time(ROUND, sequence=message["round"])
        text = f"{message['type']:<4} {message['sender']} -> {message['receiver']}  {message_data(message)}"
        self.stream.log("messages", rr.TextLog(text, level=LEVELS.get(message["type"], rr.TextLogLevel.INFO)))
        self._apply(message)

    def _apply(self, message: dict) -> None:
        sender, content = message["sender"], message["content"]
        if message["type"] == "FVL":
            self.intentions[sender] = Placement(sender, tuple(content["position"]), content["target"])
        elif "position" in content and sender in self.intentions:
            self.intentions[sender] = Placement(sender, tuple(content["position"]), self.intentions[sender].target)

    def _close_rounds(self, until: int) -> None:
        for round_index in range(self._open_round, until):
            self._log_round(round_index)
        self._open_round = until

    def _log_round(self, round_index: int) -> None:
        stream = self.stream
        stream.set_time(ROUND, sequence=round_index)
        placements = list(self.intentions.values())
        for placement in placements:
            position = np.asarray(placement.position)
            stream.log(agent_path(placement.camera_id), rr.Transform3D(
                translation=position, mat3x3=world_from_camera(position, self._look_at(placement))))
        stream.log("world/conflicts", rr.LineStrips3D(self._conflicting_segments(placements), colors=palette.CONFLICT))
        if not placements:
            return
        report = evaluate(self.problem, placements)
        for agent in report["agents"]:
            stream.log(f"utility/{rr.escape_entity_path_part(agent['id'])}", rr.Scalars(agent["utility"]))
        stream.log("utility/global", rr.Scalars(report["global_utility"]))
        # in percent, as the global utility of coverage mode is: one scale for the two lines of their plot
        stream.log("coverage/percent", rr.Scalars(100.0 * report["coverage"]["all"]))

    def _conflicting_segments(self, placements: list[Placement]) -> list[np.ndarray]:
        min_separation = self.problem.scenario.utility.min_separation
        segments = []
        for i, a in enumerate(placements):
            for b in placements[i + 1:]:
                radius_a, radius_b = (self.cameras[p.camera_id].body_radius for p in (a, b))
                if conflict(np.asarray(a.position), np.asarray(b.position), radius_a, radius_b, min_separation):
                    segments.append(np.array([a.position, b.position]))
        return segments

    # -- the end ----------------------------------------------------------------------------------
    def finish(self) -> None:
        """Log the last round, the inspected facets by camera, and each final camera's view."""
        self._log_round(self._open_round)
        placements = list(self.intentions.values())
        self._log_inspected_by(placements)
        renderer = SceneRenderer(self.problem.scene)
        colours = self._triangle_colours()
        for placement in placements:
            view = self._view_of(placement.camera_id, np.asarray(placement.position), self._look_at(placement))
            image = colour_image(renderer.render(view), colours)
            self.final_views[placement.camera_id] = image
            self.stream.log(f"{agent_path(placement.camera_id)}/view", rr.Image(image))

    def _log_inspected_by(self, placements: list[Placement]) -> None:
        targets = self.problem.scene.targets
        face_colour = np.tile(np.array(palette.UNINSPECTED, dtype=np.uint8), (targets.n_faces, 1))
        done = np.zeros(targets.n_faces, dtype=bool)
        for placement in placements:
            camera = self.cameras[placement.camera_id]
            table = self.problem.features_at(self.problem.model_of(camera), np.asarray([placement.position]))
            mine = table.bits("inspected", 0, targets.target_index(placement.target)) & ~done
            face_colour[mine] = palette.cycle(self.camera_index[placement.camera_id])
            done |= mine
        self.facet_colours = face_colour
        for k in range(len(targets.names)):
            self._log_target_facets(k, face_colour[self._faces_of(k)])

    def _log_target_facets(self, k: int, face_colours: np.ndarray) -> None:
        """Target k as unshared triangles, so that every facet can take its own colour."""
        targets = self.problem.scene.targets
        corners = targets.vertices[targets.faces[self._faces_of(k)]].reshape(-1, 3)
        self.stream.log(target_path(targets.names[k]), rr.Mesh3D(
            vertex_positions=corners, vertex_colors=np.repeat(face_colours, 3, axis=0)))

    def _faces_of(self, k: int) -> np.ndarray:
        return self.problem.scene.targets.face_target == k

    def _target_colour(self, k: int) -> tuple[int, int, int]:
        return palette.cycle(len(self.cameras) + k)

    def _triangle_colours(self) -> np.ndarray:
        """(N, 3) uint8 colour of each scene triangle: its target's colour, occluders grey."""
        scene = self.problem.scene
        by_object = np.array([self._target_colour(scene.targets.names.index(obj.name)) if obj.is_target
                              else palette.OCCLUDER for obj in scene.objects], dtype=np.uint8)
        return by_object[scene.triangle_object]

    def coverage_colours(self) -> np.ndarray:
        """(N, 3) uint8 per scene triangle: target facets by inspecting camera (after :meth:`finish`)."""
        colours = self._triangle_colours()
        colours[:len(self.facet_colours)] = self.facet_colours  # target facets come first (SceneModel)
        return colours

    def _look_at(self, placement: Placement) -> np.ndarray:
        targets = self.problem.scene.targets
        return targets.centroids[targets.target_index(placement.target)]

    def _view_of(self, camera_id: str, position: np.ndarray, look_at: np.ndarray) -> PinholeView:
        optics = self.problem.model_of(self.cameras[camera_id]).optics
        return PinholeView(position, look_at, optics.fov_full_angle, *VIEW_SIZE)
