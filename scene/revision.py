"""A scene revision: a planning problem after an event (scene/events.py) moved, added or removed an object,
with only the table rows the event can change computed again.

Which rows can change: a candidate's inspected facets depend on the scene within its *reach* (no target
point farther is in view and in focus, scene/coverage_table.py), so a candidate whose reach ball misses the
event's region (the object's bounds before and after) keeps its rows, renumbered if the target set was; an
action aimed at a moved or new target looks another way, and is computed again for every candidate. Where
the event touched an obstacle only, what it can change is which target corners are hidden: of the
candidates that reach the region, only those whose sight lines to a reachable target may cross it are
computed again (a fixture moved in a 64-camera plant: 236 candidates, not 640). The
rows are the full computation's, bit for bit (tests/test_revision.py compares them). Candidates are
recomputed for the camera entries whose range of motion comes within a body radius of the region.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from scene.candidates import CollisionWorld, candidate_positions
from scene.coverage_table import reach
from scene.errors import InputError
from scene.events import AddEvent, MoveEvent, RemoveEvent, SceneEvent, WeightEvent, describe_event
from scene.inspected_rows import InspectedRows
from scene.loading import read_scene_file
from scene.model import SceneObject, build_scene, clean_mesh, with_weights, world_from_scene
from scene.problem import CameraModel, Problem
from scene.ragged import differing_rows
from scene.scenario import Transform
from scene.target_set import TargetSet
from scene.types import FloatArray, IntArray
from scene.units import metres_per_file_unit

REGION_SLACK = 1e-6
"""Metres an event's region is widened by before sight lines are tested against it: a corner on its face
counts as crossing it."""


@dataclass(frozen=True)
class Revision:
    """What an event made of a problem: ``changed`` the camera entries whose tables changed (their cameras
    and those holding their tables fetch them again), ``targets_changed`` whether the target set did."""

    number: int
    event: str
    problem: Problem
    changed: frozenset[int]
    targets_changed: bool
    recomputed: int
    """Candidates whose rows were computed again (the others' were kept)."""
    seconds: float
    changed_candidates: dict[int, IntArray] = dataclasses.field(default_factory=dict)
    """For the entries of ``changed`` whose candidates and target numbering are as before: the candidates
    whose rows changed, increasing (a moved fixture changes a few percent of them: those holding the
    table fetch only these rows). The other changed entries' tables are fetched whole."""
    weights: dict[str, float] | None = None
    """Every target's weight, if this revision changed one (a weight event: no row changed; ``changed``
    holds the entries whose actions can inspect the target, whose actions' worth changed)."""


@dataclass(frozen=True)
class KnownRows:
    """What a revision's notice says of its rows (scene/event_feed.py): the entries whose rows changed and,
    for those whose candidates stayed, the changed candidates' rows. Enough to make the revision again
    without a ray for them: the launcher's, which checks each arrangement in the revision it was planned
    for (casting its rays again took 0.5 s of a 64-camera plant's two cores, while the cameras took it)."""

    changed: frozenset[int]
    rows: dict[int, tuple[IntArray, IntArray, np.ndarray]]
    """entry -> (candidates, offsets, facets): their rows, as InspectedRows.with_rows takes them."""


def revise(problem: Problem, event: SceneEvent, number: int, field: str = "event",
           known: KnownRows | None = None) -> Revision:
    """Apply ``event`` as revision ``number``; InputError (``field`` names the event) if it cannot be.
    ``known``: the rows its notice gives, taken where they apply instead of computed."""
    started = time.monotonic()
    if isinstance(event, WeightEvent):
        return _reweighed(problem, event, number, field, started)
    objects, region = _edited(problem.scene.objects, event, Path(problem.scenario.path), field)
    if not any(obj.is_target for obj in objects):
        raise InputError(problem.scenario.path, field, "the scene would have no target object left")
    scene = build_scene(objects)
    weighed = {name: w for name, w in problem.scene.targets.weight_of().items() if w != 1.0 and name in scene.targets.names}
    scene = with_weights(scene, weighed)  # a target moved or added keeps (or gets) its weight
    frame = problem.frame or (problem.scene.centre, problem.scene.diagonal)
    revised = Problem(problem.scenario, scene, CollisionWorld.from_scene(scene), {}, {}, frame=frame, revision=number)
    moved_targets = _moved_targets(problem.scene.targets, scene.targets, event)
    renumbered = problem.scene.targets.names != scene.targets.names
    obstacle = all(event.object not in targets.names for targets in (problem.scene.targets, scene.targets))
    boxes = _target_boxes(problem.scene.targets) if obstacle else None  # an obstacle leaves the targets as they were
    changed, recomputed, changed_candidates = set(), 0, {}
    for entry, model in problem.models.items():
        candidates = _candidates(problem, revised, model, region)
        revised.models[entry] = dataclasses.replace(model, candidates=candidates)
        if entry in problem._rows:
            old = problem._rows[entry]
            rows, count = None, 0
            if known is not None and not renumbered and not len(moved_targets):
                rows = _known_rows(old, candidates, entry, known)
            if rows is None:
                rows, count = _revised_rows(problem, revised, entry, region, moved_targets, boxes)
            revised._rows[entry] = rows
            recomputed += count
            if renumbered or not _same_rows(old, rows):
                changed.add(entry)
                if not renumbered and np.array_equal(old.positions, rows.positions):
                    changed_candidates[entry] = np.unique(
                        differing_rows(old.offsets, old.facets, rows.offsets, rows.facets) // rows.n_targets)
        elif entry in problem._features:
            # a thesis-mode table holds vertex and edge bits too: computed again whole where anything can change
            if not (renumbered or len(moved_targets) or _reaches(model.candidates, model, region).any()
                    or len(candidates) != len(model.candidates)):
                revised._features[entry] = problem._features[entry]
            else:
                changed.add(entry)
                recomputed += len(candidates)
    targets_changed = renumbered or len(moved_targets) > 0
    return Revision(number, describe_event(event), revised, frozenset(changed), targets_changed, recomputed,
                    time.monotonic() - started, changed_candidates)


def _reweighed(problem: Problem, event: WeightEvent, number: int, field: str, started: float) -> Revision:
    """A target's new weight: every table is kept (no ray depends on it); what changes is the worth of the
    actions of the entries that can inspect some facet of it, and only those (and their neighbours) need
    to negotiate again."""
    targets = problem.scene.targets
    path = problem.scenario.path
    if problem.scenario.utility.mode != "coverage":
        raise InputError(path, field, "target weights value covered area: they need utility.mode: coverage")
    if event.target not in targets.names:
        raise InputError(path, f"{field}.target", f"no target {event.target!r}; targets are {', '.join(targets.names)}")
    weights = targets.weight_of() | {event.target: event.weight}
    if not any(w > 0 for w in weights.values()):
        raise InputError(path, f"{field}.weight", "every target would weigh 0: nothing would be worth inspecting")
    scene = with_weights(problem.scene, {event.target: event.weight})
    revised = dataclasses.replace(problem, scene=scene, models=dict(problem.models), _features=dict(problem._features),
                                  _rows=dict(problem._rows), revision=number)
    facet_target = targets.face_target
    index = targets.target_index(event.target)
    changed = frozenset(entry for entry in problem.models
                        if np.any(facet_target[problem.inspected_rows(entry).facets] == index))
    return Revision(number, describe_event(event), revised, changed, False, 0, time.monotonic() - started,
                    weights=scene.targets.weight_of())


def warm_up(problem: Problem) -> float:
    """Make a revision of ``problem`` that changes nothing (an obstacle, or else a target, moved by zero):
    the compiled kernels a revision needs are loaded, and the first event's revision costs what the
    next ones do (0.3-0.4 s less); its seconds. An obstacle if there is one: a target's zero move
    computes its column again for every candidate."""
    began = time.monotonic()
    still = next((o.name for o in problem.scene.objects if not o.is_target), problem.scene.targets.names[0])
    revise(problem, MoveEvent(kind="move", object=still), problem.revision)
    return time.monotonic() - began


def check_scene_events(problem: Problem, events: list) -> None:
    """The object names and mesh files of a scenario's scene events hold, in order (each one against the
    scene the ones before it leave); InputError naming the event if not. Before anything starts: a typo
    found mid-session would leave it half-played."""
    names = {obj.name for obj in problem.scene.objects}
    targets = set(problem.scene.targets.names)
    for index, event in enumerate(events):
        field = f"events[{index}]"
        if isinstance(event, WeightEvent):
            if problem.scenario.utility.mode != "coverage":
                raise InputError(problem.scenario.path, field, "target weights need utility.mode: coverage")
            if event.target not in targets:
                raise InputError(problem.scenario.path, f"{field}.target",
                                 f"no target {event.target!r} at this point; targets are {', '.join(sorted(targets))}")
        elif isinstance(event, AddEvent):
            if event.object in names:
                raise InputError(problem.scenario.path, f"{field}.object", f"an object named {event.object!r} exists already")
            mesh = _mesh_path(event, Path(problem.scenario.path))
            if not mesh.is_file():
                raise InputError(problem.scenario.path, f"{field}.mesh", f"no such file: {mesh}")
            names.add(event.object)
            if event.target:
                targets.add(event.object)
        elif isinstance(event, (MoveEvent, RemoveEvent)):
            if event.object not in names:
                raise InputError(problem.scenario.path, f"{field}.object",
                                 f"no object {event.object!r} at this point; objects are {', '.join(sorted(names))}")
            if isinstance(event, RemoveEvent):
                names.discard(event.object)
                targets.discard(event.object)


def _edited(objects: tuple[SceneObject, ...], event: SceneEvent, scenario_path: Path,
            field: str) -> tuple[list[SceneObject], FloatArray]:
    """The objects after the event (targets first, as build_scene wants them) and the event's region:
    (2, 3) float, metres, the bounds of what it touched, before and after."""
    by_name = {obj.name: obj for obj in objects}
    if isinstance(event, AddEvent):
        if event.object in by_name:
            raise InputError(scenario_path, f"{field}.object", f"an object named {event.object!r} exists already")
        added = SceneObject(event.object, _mesh_of(event, scenario_path, field), event.target)
        last_target = max((k for k, obj in enumerate(objects) if obj.is_target), default=-1)
        at = last_target + 1 if added.is_target else len(objects)
        return [*objects[:at], added, *objects[at:]], added.mesh.bounds
    if event.object not in by_name:
        raise InputError(scenario_path, f"{field}.object",
                         f"no object {event.object!r}; objects are {', '.join(sorted(by_name))}")
    before = by_name[event.object]
    if isinstance(event, RemoveEvent):
        return [obj for obj in objects if obj.name != event.object], before.mesh.bounds
    mesh = before.mesh.copy()
    mesh.apply_transform(_moved_about_centre(mesh.bounds.mean(axis=0), event))
    after = SceneObject(before.name, mesh, before.is_target)
    region = np.stack([np.minimum(before.mesh.bounds[0], mesh.bounds[0]), np.maximum(before.mesh.bounds[1], mesh.bounds[1])])
    return [after if obj.name == event.object else obj for obj in objects], region


def _moved_about_centre(centre: FloatArray, event: MoveEvent) -> FloatArray:
    """(4, 4): turn about ``centre`` (x, y, z order), then translate."""
    to_origin, back = np.eye(4), np.eye(4)
    to_origin[:3, 3], back[:3, 3] = -centre, centre + np.asarray(event.translate)
    return back @ world_from_scene(Transform(rotate_deg=event.rotate_deg)) @ to_origin


def _mesh_path(event: AddEvent, scenario_path: Path) -> Path:
    """An added object's mesh file: relative paths are the scenario's, as its scene file's are."""
    return Path(event.mesh) if Path(event.mesh).is_absolute() else scenario_path.parent / event.mesh


def _mesh_of(event: AddEvent, scenario_path: Path, field: str) -> trimesh.Trimesh:
    """Every object of the event's mesh file as one mesh, in metres, placed by the event's transform."""
    path = _mesh_path(event, scenario_path)
    if not path.is_file():
        raise InputError(scenario_path, f"{field}.mesh", f"no such file: {path}")
    scale = metres_per_file_unit(path, event.units, (scenario_path, f"{field}.units"))
    world_from_file = world_from_scene(Transform(translate=event.translate, rotate_deg=event.rotate_deg)) @ \
        np.diag([scale, scale, scale, 1.0])
    meshes = [clean_mesh(raw, world_from_file) for raw in read_scene_file(path)]
    meshes = [mesh for mesh in meshes if len(mesh.faces)]
    if not meshes:
        raise InputError(path, "objects", "the file holds no facet of non-zero area")
    return meshes[0] if len(meshes) == 1 else trimesh.util.concatenate(meshes)


def _moved_targets(before: TargetSet, after: TargetSet, event: SceneEvent) -> IntArray:
    """Indices (in ``after``) of the targets whose actions look elsewhere: the moved or added one."""
    if isinstance(event, RemoveEvent) or event.object not in after.names:
        return np.zeros(0, dtype=np.int64)
    return np.array([after.names.index(event.object)], dtype=np.int64)


def _reaches(positions: FloatArray, model: CameraModel, region: FloatArray) -> np.ndarray:
    """(n,) bool: the candidates at ``positions`` (n, 3) whose reach comes to the region's box."""
    outside = np.maximum(np.maximum(region[0] - positions, positions - region[1]), 0.0)
    return np.linalg.norm(outside, axis=1) <= reach(model.optics)


def _target_boxes(targets: TargetSet) -> FloatArray:
    """(m, 2, 3) float, metres: each target's bounds (low, high corners), from its facets' corners."""
    corners = targets.vertices[targets.faces].reshape(-1, 3)
    owner = np.repeat(targets.face_target, 3)  # one pass over the facets, not one a target
    low, high = np.full((len(targets.names), 3), np.inf), np.full((len(targets.names), 3), -np.inf)
    np.minimum.at(low, owner, corners)
    np.maximum.at(high, owner, corners)
    return np.stack([low, high], axis=1)


def _sight_lines_cross(positions: FloatArray, boxes: FloatArray, limit: float, region: FloatArray) -> np.ndarray:
    """(n,) bool: the candidates at ``positions`` (n, 3) some of whose sight lines to a target's corner
    within ``limit`` metres may pass through the ``region`` box: those whose hull with such a target's box
    (``boxes``, (m, 2, 3)) meets it. Only for them can an obstacle moved there change what is visible. The
    hull of p and box [lo, hi] is the union over t in [0, 1] of [p + t (lo - p), p + t (hi - p)]; it meets
    [a, b] where, on every axis, p + t (lo - p) <= b and p + t (hi - p) >= a: an interval of t."""
    p, low, high = positions[:, None, :], boxes[None, :, 0, :], boxes[None, :, 1, :]
    t_min, t_max = np.zeros((len(positions), len(boxes))), np.ones((len(positions), len(boxes)))
    meets = np.ones_like(t_min, dtype=bool)
    for slope, room in ((low - p, region[1] - p), (p - high, p - region[0])):  # slope * t <= room, per axis
        with np.errstate(divide="ignore", invalid="ignore"):
            bound = room / slope
        t_max = np.minimum(t_max, np.where(slope > 0, bound, np.inf).min(axis=2))
        t_min = np.maximum(t_min, np.where(slope < 0, bound, -np.inf).max(axis=2))
        meets &= ~((slope == 0) & (room < 0)).any(axis=2)
    within = np.linalg.norm(np.maximum(np.maximum(low - p, p - high), 0.0), axis=2) <= limit
    return (meets & (t_min <= t_max) & within).any(axis=1)


def _candidates(before: Problem, after: Problem, model: CameraModel, region: FloatArray) -> FloatArray:
    """The entry's feasible candidates in the revised scene: those before, unless its range of motion comes
    within a body radius of the region (only there can feasibility change)."""
    camera = next(c for c in before.scenario.cameras if c.entry == model.entry)
    low, high = np.asarray(camera.range_of_motion.min), np.asarray(camera.range_of_motion.max)
    if np.any(low - model.body_radius > region[1]) or np.any(high + model.body_radius < region[0]):
        return model.candidates
    return candidate_positions(after.scene, after.collisions, camera.range_of_motion, camera.voxel_size,
                               model.body_radius)


def _revised_rows(before: Problem, after: Problem, entry: int, region: FloatArray,
                  moved_targets: IntArray, boxes: FloatArray | None) -> tuple[InspectedRows, int]:
    """The entry's rows in the revised scene, and how many candidates were computed again whole.
    ``boxes``: the targets' bounds if the event touched an obstacle only (then only the candidates whose
    sight lines may cross its region are computed again), else None (all those that reach the region)."""
    from scene.coverage_table import compute_inspected  # numba: where rows are computed

    old, model = before._rows[entry], after.models[entry]
    positions, targets = model.candidates, after.scene.targets
    was = {tuple(p): k for k, p in enumerate(old.positions)}
    old_id = np.array([was.get(tuple(p), -1) for p in positions], dtype=np.int64)
    affected = _reaches(positions, model, region)
    if boxes is not None:
        padded = region + np.array([[-REGION_SLACK], [REGION_SLACK]])
        affected[affected] = _sight_lines_cross(positions[affected], boxes, reach(model.optics), padded)
    again = np.flatnonzero((old_id < 0) | affected)
    kept = np.setdiff1d(np.arange(len(positions)), again)
    theta = after.scenario.utility.orientation_threshold_deg
    compute = lambda ids, aims=None: compute_inspected(  # noqa: E731
        targets, model.optics, after.occluder, positions[ids], theta, index=after.reach_index, aims=aims)
    parts = [_pairs(compute(again), again, len(targets.names))]
    if len(moved_targets) and len(kept):
        parts.append(_pairs(compute(kept, moved_targets), kept, len(targets.names)))
    parts.append(_renumbered(old, old_id[kept], kept, before.scene.targets, targets, moved_targets))
    action, facet = (np.concatenate(column) for column in zip(*parts))
    order = np.lexsort((facet, action))
    return InspectedRows.from_pairs(positions, len(targets.names), targets.n_faces, action[order], facet[order]), len(again)


def _known_rows(old: InspectedRows, candidates: FloatArray, entry: int, known: KnownRows) -> InspectedRows | None:
    """The entry's revised rows as a notice gives them; None where it cannot (the candidates changed, or the
    changed rows did not come)."""
    if not np.array_equal(candidates, old.positions):
        return None
    if entry not in known.changed:
        return old
    if entry in known.rows:
        return old.with_rows(*known.rows[entry])
    return None


def _pairs(rows: InspectedRows, candidates: IntArray, n_targets: int) -> tuple[IntArray, IntArray]:
    """(action, facet) pairs of ``rows`` (computed for ``candidates``, ids of the revised entry)."""
    local = np.repeat(np.arange(rows.n_actions), np.diff(rows.offsets))
    return candidates[local // n_targets] * n_targets + local % n_targets, rows.facets.astype(np.int64)


def _renumbered(old: InspectedRows, old_ids: IntArray, new_ids: IntArray, before: TargetSet, after: TargetSet,
                moved_targets: IntArray) -> tuple[IntArray, IntArray]:
    """(action, facet) pairs of the kept candidates' old rows in the revised numbering: candidate
    ``old_ids[k]`` is ``new_ids[k]`` now; rows of removed targets, facets of removed targets and actions
    aimed at ``moved_targets`` (computed again) dropped."""
    target_of = np.array([after.index_of.get(n, -1) for n in before.names], dtype=np.int64)
    facet_of = np.full(before.n_faces, -1, dtype=np.int64)
    for k, name in enumerate(before.names):
        if target_of[k] >= 0:
            facet_of[before.face_target == k] = np.flatnonzero(after.face_target == target_of[k])
    part = old.subset(old_ids)
    local = np.repeat(np.arange(part.n_actions), np.diff(part.offsets))
    target = target_of[local % old.n_targets]
    facet = facet_of[part.facets]
    keep = (target >= 0) & (facet >= 0) & ~np.isin(target, moved_targets)
    n_targets = len(after.names)
    return new_ids[local[keep] // old.n_targets] * n_targets + target[keep], facet[keep]


def _same_rows(before: InspectedRows, after: InspectedRows) -> bool:
    return (before.positions.shape == after.positions.shape and np.array_equal(before.positions, after.positions)
            and np.array_equal(before.offsets, after.offsets) and np.array_equal(before.facets, after.facets))
