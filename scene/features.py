"""Per-action feature data (thesis 4.4, tables 4.1/4.2; SPEC 3.2-3.7).

An action is (candidate position r0, target T): the camera at r0 looks at the
centroid c_T. For every action the table holds, as packed bit rows over the
whole target set: vertices in view, visible, in focus; edges resolved; facets
inspected. Orientation depends only on r0 and is kept per candidate.
"""
from __future__ import annotations

import math
import numpy as np

from scene import facet_kernels, threads
from scene.target_set import TargetSet
from scene.optics import OpticsModel
from scene.feature_table import PACKED_NAMES, FeatureTable
from scene.types import BoolArray, FloatArray, PackedBits, Progress
from scene.visibility import SegmentOccluder

MAX_CHUNK = 64
CHUNK_PAIRS = 4_000_000
"""Candidate x target-vertex pairs per chunk at the most: a chunk's temporaries (depths, bit arrays, the
segments' rays: ~80 bytes a pair) stay near 300 MB however fine the mesh (64 candidates of a 1.3M-facet
part took 5 GB), and a chunk ends within a second or so, so that progress moves and a SIGTERM is taken."""


def _pack(bits: BoolArray) -> PackedBits:
    return np.packbits(bits, axis=-1)


def view_geometry(targets: TargetSet, optics: OpticsModel, r0: FloatArray):
    """Viewing directions (m, T, 3), depths (m, T, V), in-view and in-focus bits of a chunk of candidates
    r0 (m, 3) (scene/facet_kernels.py)."""
    return facet_kernels.view_geometry(targets.vertices, targets.centroids, np.asarray(r0, dtype=np.float64),
                                       math.cos(optics.fov_full_angle / 2.0), optics.near, optics.far)


def edge_image_lengths(targets: TargetSet, optics: OpticsModel, r0: FloatArray, look: FloatArray,
                       depth: FloatArray) -> FloatArray:
    """(m, T, E) float, metres on the sensor: eq 3.13, d l |v x (e x (r0 - A))| / (z_A z_B); the
    numpy statement of what facet_kernels.resolved_edges compares with the resolution limit.

    r0 : (m, 3) camera centres; look : (m, T, 3) unit viewing directions;
    depth : (m, T, V) vertex depths along ``look``. NaN or inf where a depth is 0.
    """
    a_index, b_index = targets.edges[:, 0], targets.edges[:, 1]
    edge = targets.vertices[b_index] - targets.vertices[a_index]
    length = np.linalg.norm(edge, axis=1)
    unit = edge / length[:, None]
    cross = np.cross(unit[None, :, :], r0[:, None, :] - targets.vertices[a_index][None, :, :])  # (m, E, 3)
    along = np.einsum("mek,mtk->mte", cross, look)
    # |v x w|^2 = |w|^2 - (v . w)^2 for a unit v: no (m, T, E, 3) temporary
    perpendicular = np.sqrt(np.maximum(np.einsum("mek,mek->me", cross, cross)[:, None, :] - along**2, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        return optics.image_distance * length * perpendicular / (depth[:, :, a_index] * depth[:, :, b_index])


def orientation_bits(targets: TargetSet, r0: FloatArray, theta_deg: float) -> BoolArray:
    """(m, F, 3) bool: acos(unit(r0 - P) . n) <= theta for each vertex P of each facet."""
    to_camera = r0[:, None, :] - targets.vertices[None, :, :]
    to_camera /= np.maximum(np.linalg.norm(to_camera, axis=2, keepdims=True), 1e-300)
    cosines = np.einsum("mfck,fk->mfc", to_camera[:, targets.faces, :], targets.face_normals)
    return cosines >= math.cos(math.radians(theta_deg)) - 1e-12


def _chunk_features(
    targets: TargetSet, optics: OpticsModel, occluder: SegmentOccluder, r0: FloatArray, theta_deg: float
) -> dict[str, np.ndarray]:
    """Packed bit rows and counts of a chunk of candidates r0 (m, 3); packing per chunk bounds memory."""
    look, depth, in_view, in_focus = view_geometry(targets, optics, r0)
    any_view = in_view.any(axis=1)
    cand, vert = np.nonzero(any_view)
    blocked = np.zeros_like(any_view)
    blocked[cand, vert] = occluder.occluded(r0, cand, vert)
    visible = in_view & ~blocked[:, None, :]
    # compiled: in numpy these took 80% of an 82k-facet part's table, at 0.3 M candidate-facet pairs/s
    resolved = facet_kernels.resolved_edges(targets.vertices, targets.edges, r0, look, depth,
                                            optics.image_distance, optics.min_image_length)
    oriented = facet_kernels.oriented_facets(targets.vertices, targets.faces, targets.face_normals, r0,
                                             math.cos(math.radians(theta_deg)) - 1e-12)
    inspected = facet_kernels.inspected_facets(targets.faces, targets.face_edges, visible & in_focus, resolved, oriented)
    counts = np.stack(
        [visible.sum(2), in_view.sum(2), in_focus.sum(2), resolved.sum(2),
         np.broadcast_to(oriented.sum(1)[:, None], visible.shape[:2])],
        axis=2,
    ).astype(np.int32)
    bits = dict(in_view=in_view, visible=visible, in_focus=in_focus, resolved=resolved, oriented=oriented,
                inspected=inspected)
    return {name: _pack(value) for name, value in bits.items()} | {"counts": counts}


def _empty_chunk(targets: TargetSet) -> dict[str, np.ndarray]:
    t, v, e, f = len(targets.names), targets.n_vertices, targets.n_edges, targets.n_faces
    shapes = dict(in_view=(0, t, v), visible=(0, t, v), in_focus=(0, t, v), resolved=(0, t, e),
                  oriented=(0, f), inspected=(0, t, f))
    chunk = {name: _pack(np.zeros(shape, dtype=bool)) for name, shape in shapes.items()}
    return chunk | {"counts": np.zeros((0, t, 5), dtype=np.int32)}


def chunk_size_for(targets: TargetSet) -> int:
    """Candidates a chunk holds: at most CHUNK_PAIRS pairs and MAX_CHUNK candidates, a multiple of the
    worker count when it is more than that (the chunk is split among them)."""
    size = min(MAX_CHUNK, max(CHUNK_PAIRS // max(targets.n_vertices * len(targets.names), 1), 1))
    workers = threads.workers()
    return size - size % workers if size > workers else size


def compute_features(
    targets: TargetSet,
    optics: OpticsModel,
    occluder: SegmentOccluder,
    positions: FloatArray,
    theta_deg: float,
    chunk_size: int | None = None,
    progress: Progress | None = None,
) -> FeatureTable:
    """The feature table of every (candidate, target) action.

    positions : (C, 3) float, metres, feasible candidate viewpoints
    theta_deg : orientation threshold, degrees
    chunk_size : candidates computed at once (default: :func:`chunk_size_for`); it changes no value
    """
    chunk_size = chunk_size or chunk_size_for(targets)
    parts = [_empty_chunk(targets)]
    for start in range(0, len(positions), chunk_size):
        block = positions[start:start + chunk_size]
        # a chunk bounds memory; its candidates are split among the cores, each part in one thread
        parts.extend(threads.map_ranges(
            lambda first, stop: _chunk_features(targets, optics, occluder, block[first:stop], theta_deg), len(block)))
        if progress is not None:
            progress(min(start + chunk_size, len(positions)), len(positions))
    joined = {name: np.concatenate([part[name] for part in parts]) for name in (*PACKED_NAMES, "counts")}
    return FeatureTable(
        positions=np.asarray(positions, dtype=np.float64).reshape(-1, 3),
        look_at=targets.centroids.copy(),
        n_vertices=targets.n_vertices,
        n_edges=targets.n_edges,
        n_faces=targets.n_faces,
        **joined,
    )
