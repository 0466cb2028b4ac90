"""What coverage mode needs of a camera entry's feature table, and only that: the facets each action
inspects, computed where inspection is possible at all and kept as compressed rows (issue 29 item 2).

A corner P of an inspected facet is in view and in focus for the aim: its depth z along the viewing
direction has z >= |P - r0| cos(half angle) and z <= far, so |P - r0| <= far / cos(half angle), the
*reach*, whatever the aim. Candidates are taken in spatial groups; a group is computed on the target facets
whose corners all lie within reach of some candidate of it (a k-d tree finds them), with the kernels and
the arithmetic of the full table (scene/features.py), element for element: the bits are the full table's,
and the work follows what a group can reach, not the whole floor (a plant's camera reaches a few of its
dozens of work cells). Segments are cast only to corners in view and in focus of some aim.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from scene import facet_kernels, threads
from scene.optics import OpticsModel
from scene.inspected_rows import InspectedRows
from scene.target_set import TargetSet
from scene.types import FloatArray, IntArray, Progress
from scene.visibility import SegmentOccluder

GROUP_EDGE = 2.0
"""Metres: candidates in one cube of this edge are computed together (their reach is one ball): with a
plant's 1 m voxels one a group, most of the time went to finding patches."""
SLACK = 1e-9
"""Metres added to the reach: the kernels' own tolerances (1e-12) are inside it."""


def reach(optics: OpticsModel) -> float:
    """Metres: no target point farther than this from a camera is in view and in focus for any aim."""
    return (optics.far + SLACK) / math.cos(optics.fov_full_angle / 2.0) + SLACK


@dataclass(frozen=True)
class _Patch:
    """The target facets a group of candidates can reach, renumbered: ``vertices`` are the target set's
    ``vertex_ids``, ``faces`` its ``face_ids``; edges, faces and face_edges index the patch's own rows."""

    vertex_ids: IntArray
    face_ids: IntArray
    vertices: FloatArray
    edges: IntArray
    faces: IntArray
    face_edges: IntArray
    face_normals: FloatArray


@dataclass(frozen=True)
class ReachIndex:
    """Where target facets are: a k-d tree of the vertices and each vertex's facets (CSR), so that a
    group's patch costs what it holds, not the whole floor. One per target set: every entry's table
    asks it (rebuilt per entry, a 1,024-camera plant built it 256 times)."""

    tree: cKDTree
    face_offsets: IntArray
    vertex_faces: IntArray

    @classmethod
    def of(cls, targets: TargetSet) -> "ReachIndex":
        corner_of = targets.faces.reshape(-1)
        order = np.argsort(corner_of, kind="stable")
        offsets = np.concatenate([[0], np.cumsum(np.bincount(corner_of, minlength=targets.n_vertices))])
        return cls(cKDTree(targets.vertices), offsets.astype(np.int64), (order // 3).astype(np.int64))


def _patch(targets: TargetSet, index: ReachIndex, centre: FloatArray, radius: float) -> _Patch:
    """The facets whose three corners lie within ``radius`` of ``centre``. Renumbered by search in the
    patch's own sorted ids: arrays as long as the target set's vertices and edges, a few of them a
    group, made a table's time grow with the floor."""
    near_ids = np.sort(np.asarray(index.tree.query_ball_point(centre, radius), dtype=np.int64))
    starts = index.face_offsets[near_ids]
    lengths = index.face_offsets[near_ids + 1] - starts
    slots = np.repeat(starts - np.cumsum(lengths) + lengths, lengths) + np.arange(lengths.sum())
    touching = np.unique(index.vertex_faces[slots])
    corners = targets.faces[touching]
    found = np.minimum(np.searchsorted(near_ids, corners), max(len(near_ids) - 1, 0))
    face_ids = touching[(near_ids[found] == corners).all(axis=1)]
    vertex_ids = np.unique(targets.faces[face_ids])
    edge_ids = np.unique(targets.face_edges[face_ids])
    return _Patch(vertex_ids, face_ids, targets.vertices[vertex_ids],
                  np.searchsorted(vertex_ids, targets.edges[edge_ids]), np.searchsorted(vertex_ids, targets.faces[face_ids]),
                  np.searchsorted(edge_ids, targets.face_edges[face_ids]), targets.face_normals[face_ids])


def _aims(targets: TargetSet, patch: _Patch, r0: FloatArray, half_angle: float) -> IntArray:
    """The targets some candidate r0 (m, 3) of the group may look at and have a patch corner in view:
    for the others the viewing cone misses the bounding ball of every target's part of the patch (the
    aims of a plant's camera at its far cells see nothing within reach)."""
    owner = targets.face_target[patch.face_ids]
    balls = []
    for k in np.unique(owner):
        corners = patch.vertices[np.unique(patch.faces[owner == k])]
        centre = corners.mean(axis=0)
        balls.append((centre, float(np.linalg.norm(corners - centre, axis=1).max())))
    look = targets.centroids[None, :, :] - r0[:, None, :]  # (m, T, 3)
    look /= np.maximum(np.linalg.norm(look, axis=2, keepdims=True), 1e-300)
    wanted = np.zeros(len(targets.names), dtype=bool)
    for centre, radius in balls:
        to_ball = centre[None, :] - r0  # (m, 3)
        distance = np.linalg.norm(to_ball, axis=1)
        inside = distance <= radius + SLACK
        spread = np.arcsin(np.clip(radius / np.maximum(distance, 1e-300), 0.0, 1.0))
        cosine = np.einsum("mtk,mk->mt", look, to_ball) / np.maximum(distance, 1e-300)[:, None]
        angle = np.arccos(np.clip(cosine, -1.0, 1.0))
        wanted |= (inside[:, None] | (angle <= half_angle + spread[:, None] + 1e-6)).any(axis=0)
    return np.flatnonzero(wanted)


def _group_rows(targets: TargetSet, optics: OpticsModel, occluder: SegmentOccluder, patch: _Patch,
                r0: FloatArray, min_cosine: float, only: IntArray | None) -> tuple[IntArray, IntArray, IntArray]:
    """(candidate in group, target, facet id) of every inspected facet of a group's candidates r0 (m, 3),
    as scene/features.py's _chunk_features decides them (a look's arithmetic depends on its own target's
    centroid only: computed for the aims that can see the patch, it is the same); ``only``: of these
    aims alone."""
    aims = _aims(targets, patch, r0, optics.fov_full_angle / 2.0)
    if only is not None:
        aims = np.intersect1d(aims, only)
    if not len(aims):
        return (np.zeros(0, np.int64),) * 3
    look, depth, in_view, in_focus = facet_kernels.view_geometry(
        patch.vertices, targets.centroids[aims], r0, math.cos(optics.fov_full_angle / 2.0), optics.near, optics.far)
    good = in_view & in_focus
    cand, vert = np.nonzero(good.any(axis=1))  # only these can be corners of an inspected facet
    blocked = np.zeros(good.shape[::2], dtype=bool)
    blocked[cand, vert] = occluder.occluded(r0, cand, patch.vertex_ids[vert])
    good &= ~blocked[:, None, :]
    resolved = facet_kernels.resolved_edges_between(patch.vertices, patch.edges, r0, look, depth,
                                                    optics.image_distance, optics.min_image_length, good)
    oriented = facet_kernels.oriented_facets(patch.vertices, patch.faces, patch.face_normals, r0, min_cosine)
    inspected = facet_kernels.inspected_facets(patch.faces, patch.face_edges, good, resolved, oriented)
    c, t, f = np.nonzero(inspected)
    return c, aims[t], patch.face_ids[f]


def _groups(positions: FloatArray) -> list[IntArray]:
    """Candidate ids by the GROUP_EDGE cube they lie in."""
    cells = np.floor(positions / GROUP_EDGE).astype(np.int64)
    _, group_of = np.unique(cells, axis=0, return_inverse=True)
    order = np.argsort(group_of.reshape(-1), kind="stable")
    return np.split(order, np.flatnonzero(np.diff(group_of.reshape(-1)[order])) + 1) if len(order) else []


def compute_inspected(targets: TargetSet, optics: OpticsModel, occluder: SegmentOccluder, positions: FloatArray,
                      theta_deg: float, progress: Progress | None = None,
                      index: ReachIndex | None = None, aims: IntArray | None = None) -> InspectedRows:
    """The inspected facets of every (candidate, target) action, the full table's to the bit.

    positions : (C, 3) float, metres, feasible candidate viewpoints
    theta_deg : orientation threshold, degrees
    index : the target set's :class:`ReachIndex`, if built already
    aims : (k,) int, target indices: the rows of actions aimed at these only (the others' empty)
    """
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    index, limit = index if index is not None else ReachIndex.of(targets), reach(optics)
    min_cosine = math.cos(math.radians(theta_deg)) - 1e-12
    groups = _groups(positions)
    rows: list[tuple[IntArray, IntArray, IntArray]] = []

    def compute(first: int, stop: int) -> list:
        found = []
        for members in groups[first:stop]:
            r0 = positions[members]
            centre = r0.mean(axis=0)
            radius = float(np.linalg.norm(r0 - centre, axis=1).max()) + limit + SLACK
            patch = _patch(targets, index, centre, radius)
            if len(patch.face_ids):
                c, t, f = _group_rows(targets, optics, occluder, patch, r0, min_cosine, aims)
                found.append((members[c], t, f))
        return found

    step = threads.workers() * 4  # groups a step: the workers share them, and progress moves
    for start in range(0, len(groups), step):
        block = threads.map_ranges(lambda a, b, s=start: compute(s + a, s + b), min(step, len(groups) - start))
        rows.extend(found for part in block for found in part)
        if progress is not None:
            progress(min(start + step, len(groups)), len(groups))
    return _assemble(rows, positions, len(targets.names), targets.n_faces)


def _assemble(rows: list, positions: FloatArray, n_targets: int, n_faces: int) -> InspectedRows:
    """Compressed rows in action order from (candidate, target, facet) triples in any order."""
    if rows:
        candidate, target, facet = (np.concatenate(column) for column in zip(*rows))
    else:
        candidate = target = facet = np.zeros(0, dtype=np.int64)
    action = candidate.astype(np.int64) * n_targets + target
    order = np.lexsort((facet, action))
    return InspectedRows.from_pairs(positions, n_targets, n_faces, action[order], facet[order])
