"""A planning problem: the scenario with its scene, candidates and feature tables built.

Cameras of the same scenario entry share optics and range of motion, hence
one candidate set and one feature table per entry.
"""
from __future__ import annotations

import dataclasses
import functools
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING

from scene.candidates import CollisionWorld, candidate_positions
from scene.errors import InputError
from scene.feature_table import FeatureTable
from scene.inspected_rows import InspectedRows
from scene.model import SceneModel, load_scene
from scene.optics import OpticsModel
from scene.resources import check_room, check_tables
from scene.scenario import Camera, Scenario
from scene.table_cache import TableCache, key_prefix, table_key

ROWS = ".rows"
"""The table cache's suffix of an entry's inspected rows."""
from scene.types import FloatArray, Progress

if TYPE_CHECKING:
    from scene.visibility import SegmentOccluder


@dataclass(frozen=True)
class CameraModel:
    """What one scenario camera entry can do: optics and feasible candidates."""

    entry: int
    optics: OpticsModel
    body_radius: float
    weight: float
    candidates: FloatArray
    """(C, 3) float, metres."""


@dataclass
class Problem:
    scenario: Scenario
    scene: SceneModel
    collisions: CollisionWorld
    models: dict[int, CameraModel]
    _features: dict[int, FeatureTable]
    _rows: dict[int, InspectedRows] = field(default_factory=dict)
    placed: dict[int, dict[tuple, tuple]] = field(default_factory=dict)
    """entry -> (position, target index) -> (visible, inspected, counts) of an evaluated placement
    (scene/evaluation.py), kept for the next evaluation of the same places."""
    revision: int = 0
    """The scene revision this problem is of (scene/revision.py; 0: the scenario's scene)."""
    frame: tuple[FloatArray, float] | None = None
    """The float32 frame of the ray casts (origin, diagonal: scene/visibility.py); a revision keeps the
    first one's: a fixture moved past the floor's edge would shift every ray's rounding, and change rows
    it never touched."""

    @cached_property
    def occluder(self) -> SegmentOccluder:
        """Built when a table is first computed, not before: a scene server or launcher whose tables all come
        from the cache never casts a ray (its Embree scene and convex-vertex planes took 0.2 s a process)."""
        from scene.visibility import SegmentOccluder  # numba and Embree: 0.25 s of imports a process

        return SegmentOccluder(self.scene, self.frame)

    @cached_property
    def reach_index(self):
        """scene.coverage_table.ReachIndex of the target set: built with the first inspected rows computed,
        once for every entry."""
        from scene.coverage_table import ReachIndex  # scipy and numba: where rows are computed

        return ReachIndex.of(self.scene.targets)

    def model_of(self, camera: Camera) -> CameraModel:
        return self.models[camera.entry]

    def features(self, entry: int, progress: Progress | None = None) -> FeatureTable:
        """The feature table of a camera entry, computed on first use (or read from the table cache)."""
        if entry not in self._features:
            model = self.models[entry]
            cache = TableCache.in_force()
            key = self._table_key(model) if cache is not None else ""
            table = cache.get(key) if cache is not None else None
            if table is None:
                table = self.features_at(model, model.candidates, progress)
                if cache is not None:
                    cache.put(key, table)
            elif progress is not None:
                progress(len(model.candidates), len(model.candidates))
            self._features[entry] = table
        return self._features[entry]

    def agents_tables(self, progress_of: Callable[[str], Progress] | None = None) -> None:
        """Compute (or read from the cache) every entry's tables its agents read: in coverage mode the
        inspected facets only, in thesis mode the full feature tables."""
        self.tables(self.scenario.utility.mode == "coverage", progress_of)

    def tables(self, coverage: bool, progress_of: Callable[[str], Progress] | None = None) -> None:
        """Every entry's inspected facets (``coverage``) or full feature table, with one progress over
        all entries: ``progress_of`` makes it from a label."""
        entries = list(self.models)
        label = f"{'inspected facets' if coverage else 'feature tables'}, {len(entries)} camera entries"
        overall = None if progress_of is None else progress_of(label)
        for k, entry in enumerate(entries):
            part = None if overall is None else functools.partial(_part_of, overall, k, len(entries))
            if coverage:
                self.inspected_rows(entry, part)
            else:
                self.features(entry, part)
            if overall is not None:
                overall(k + 1, len(entries))

    def inspected_rows(self, entry: int, progress: Progress | None = None) -> InspectedRows:
        """The facets each action of a camera entry inspects (scene/coverage_table.py), all a planner of
        coverage needs: from its full table when that is loaded, else from the table cache, else computed on
        what each candidate reaches (a 256-camera plant's: 6 s and 9 MB, against 80 s and 3.6 GB in full)."""
        if entry in self._rows:
            return self._rows[entry]
        if entry in self._features:
            self._rows[entry] = InspectedRows.of_table(self._features[entry])
            return self._rows[entry]
        model = self.models[entry]
        cache = TableCache.in_force()
        key = self._table_key(model, "inspected rows") if cache is not None else ""
        payload = cache.get_bytes(key, ROWS) if cache is not None else None
        if payload is not None:
            rows = InspectedRows.from_bytes(payload)
        else:
            from scene.coverage_table import compute_inspected  # numba: only where a table is computed

            rows = compute_inspected(self.scene.targets, model.optics, self.occluder, model.candidates,
                                     self.scenario.utility.orientation_threshold_deg, progress, self.reach_index)
            if cache is not None:
                cache.put_bytes(key, rows.to_bytes(), ROWS)
        self._rows[entry] = rows
        return rows

    def _table_inputs(self, model: CameraModel) -> list:
        """Everything a camera entry's feature table is computed from (see scene/table_cache.py): the
        scene's part (:attr:`_scene_inputs`), then the entry's."""
        return [*self._scene_inputs, *self._entry_inputs(model)]

    @property
    def _scene_inputs(self) -> list:
        return [self.scene.triangles, self.scene.triangle_object, self.scene.targets.to_bytes(geometry_only=True),
                [(obj.name, obj.is_target) for obj in self.scene.objects]]

    def _entry_inputs(self, model: CameraModel) -> list:
        return [model.optics, model.candidates, self.scenario.utility.orientation_threshold_deg]

    @cached_property
    def _scene_key(self):
        """The table keys' digest of :attr:`_scene_inputs`, once for every entry."""
        return key_prefix(self._scene_inputs)

    def _table_key(self, model: CameraModel, *more) -> str:
        """table_key(self._table_inputs(model) + more), the scene's part hashed once."""
        return table_key([*self._entry_inputs(model), *more], prefix=self._scene_key)

    def features_at(self, model: CameraModel, positions: FloatArray, progress: Progress | None = None,
                    aim: int | None = None) -> FeatureTable:
        """Feature table of arbitrary positions (n, 3) for a camera model; with ``aim`` (a target index),
        of the actions aimed at that target only (its one target column; the rows still cover every
        target's vertices and facets, bit for bit the full table's: an action's arithmetic depends on its
        own target's centroid alone)."""
        from scene.features import compute_features  # numba: not imported by a process reading cached tables

        targets = self.scene.targets
        if aim is not None:
            targets = dataclasses.replace(targets, names=(targets.names[aim],), centroids=targets.centroids[[aim]])
        theta = self.scenario.utility.orientation_threshold_deg
        return compute_features(targets, model.optics, self.occluder, positions, theta, progress=progress)


def _part_of(overall: Progress, k: int, parts: int, done: int, total: int) -> None:
    """Progress ``done/total`` of part ``k`` of ``parts`` as the whole's."""
    overall(k + done / max(total, 1), parts)


def build_problem(scenario: Scenario, on_entry: Callable[[int, int], None] | None = None) -> Problem:
    """Load the scene and the feasible candidates of every camera entry; raises InputError."""
    if scenario.spec.task != "inspect":
        raise InputError(scenario.path, "task", f"this is a task: {scenario.spec.task} scenario; only vantage run "
                                                "takes it (placement commands need task: inspect)")
    scene = load_scene(scenario)
    targets = scene.targets
    check_tables(scenario, targets)
    collisions = CollisionWorld.from_scene(scene)
    models: dict[int, CameraModel] = {}
    cameras_of = Counter(camera.entry for camera in scenario.cameras)
    for camera in scenario.cameras:
        if camera.entry in models:
            continue
        candidates = candidate_positions(scene, collisions, camera.range_of_motion, camera.voxel_size, camera.body_radius)
        if len(candidates) == 0:
            raise InputError(
                scenario.path,
                f"cameras[{camera.entry}].range_of_motion",
                "no feasible candidate viewpoint: the box holds no voxel centre clear of the scene",
            )
        check_room(scenario.path, camera.entry, cameras_of[camera.entry],
                   len(candidates), "feasible candidate viewpoints")
        models[camera.entry] = CameraModel(
            camera.entry, OpticsModel.from_spec(camera.optics), camera.body_radius, camera.weight, candidates
        )
        if on_entry is not None:
            on_entry(camera.entry, len(candidates))
    return Problem(scenario, scene, collisions, models, {})
