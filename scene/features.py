"""Per-action feature data (thesis 4.4, tables 4.1/4.2; SPEC 3.2-3.7).

An action is (candidate position r0, target T): the camera at r0 looks at the
centroid c_T. For every action the table holds, as packed bit rows over the
whole target set: vertices in view, visible, in focus; edges resolved; facets
inspected. Orientation depends only on r0 and is kept per candidate.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields

import numpy as np

from scene.model import TargetSet
from scene.optics import OpticsModel
from scene.npz import dataclass_to_npz, npz_fields
from scene.types import BoolArray, FloatArray, PackedBits
from scene.utility import points
from scene.visibility import SegmentOccluder

COUNT_NAMES = ("VIS", "FOV", "DOF", "RES", "FOR")
"""Columns of :attr:`FeatureTable.counts`: V_vis, V_fov, V_dof, E_res, F_or (eq 4.3)."""

Progress = Callable[[int, int], None]


def _pack(bits: BoolArray) -> PackedBits:
    return np.packbits(bits, axis=-1)


@dataclass(frozen=True)
class FeatureTable:
    """Features of every action of one camera model.

    positions : (C, 3) float, metres, the candidate viewpoints
    look_at : (T, 3) float, metres, target centroids
    in_view, visible, in_focus : (C, T, ceil(V/8)) uint8, packed vertex bits
    resolved : (C, T, ceil(E/8)) uint8, packed edge bits
    oriented : (C, ceil(F/8)) uint8, packed facet bits (independent of T)
    inspected : (C, T, ceil(F/8)) uint8, packed facet bits
    counts : (C, T, 5) int32, columns :data:`COUNT_NAMES`
    """

    positions: FloatArray
    look_at: FloatArray
    n_vertices: int
    n_edges: int
    n_faces: int
    in_view: PackedBits
    visible: PackedBits
    in_focus: PackedBits
    resolved: PackedBits
    oriented: PackedBits
    inspected: PackedBits
    counts: np.ndarray

    @property
    def n_candidates(self) -> int:
        return len(self.positions)

    @property
    def n_targets(self) -> int:
        return len(self.look_at)

    def bits(self, name: str, candidate: int, target: int | None = None) -> BoolArray:
        """Unpacked bit row of one action (or one candidate, for ``oriented``)."""
        packed = getattr(self, name)
        row = packed[candidate] if name == "oriented" else packed[candidate, target]
        length = {"resolved": self.n_edges, "oriented": self.n_faces, "inspected": self.n_faces}.get(name, self.n_vertices)
        return np.unpackbits(row, count=length).astype(bool)

    def local_utility(self, beta: tuple[float, ...]) -> FloatArray:
        """(C, T) float, points: mu of eq 4.3 for every action."""
        return points(self.counts, self.n_vertices, self.n_edges, self.n_faces, beta)

    def inspected_matrix(self) -> BoolArray:
        """(C * T, F) bool: inspected facets of action ``c * T + t``."""
        flat = self.inspected.reshape(self.n_candidates * self.n_targets, -1)
        return np.unpackbits(flat, axis=1, count=self.n_faces).astype(bool)

    def subset(self, candidates: np.ndarray) -> "FeatureTable":
        """The rows of some candidates (ids into :attr:`positions`)."""
        rows = np.asarray(candidates, dtype=np.int64)
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        for name in ("positions", *PACKED_NAMES, "counts"):
            values[name] = values[name][rows]
        return FeatureTable(**values)

    def to_bytes(self) -> bytes:
        return dataclass_to_npz(self)

    @classmethod
    def from_bytes(cls, payload: bytes) -> "FeatureTable":
        values = npz_fields(cls, payload)
        for name in ("n_vertices", "n_edges", "n_faces"):
            values[name] = int(values[name])
        return cls(**values)

    @property
    def nbytes(self) -> int:
        arrays = (self.in_view, self.visible, self.in_focus, self.resolved, self.oriented, self.inspected, self.counts)
        return sum(a.nbytes for a in arrays) + self.positions.nbytes


def view_geometry(targets: TargetSet, optics: OpticsModel, r0: FloatArray):
    """Depths (m, T, V), in-view and in-focus bits of a chunk of candidates r0 (m, 3)."""
    rel = targets.vertices[None, :, :] - r0[:, None, :]
    distance = np.linalg.norm(rel, axis=2)
    look = targets.centroids[None, :, :] - r0[:, None, :]
    look /= np.linalg.norm(look, axis=2, keepdims=True)
    depth = np.einsum("mvk,mtk->mtv", rel, look)
    half = optics.fov_full_angle / 2.0
    in_view = (depth > 0) & (depth >= distance[:, None, :] * math.cos(half) - 1e-12)
    in_focus = (depth >= optics.near) & (depth <= optics.far)
    return look, depth, in_view, in_focus


def edge_image_lengths(targets: TargetSet, optics: OpticsModel, r0: FloatArray, look: FloatArray,
                       depth: FloatArray) -> FloatArray:
    """(m, T, E) float, metres on the sensor: eq 3.13, d l |v x (e x (r0 - A))| / (z_A z_B).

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


def _resolved(targets: TargetSet, optics: OpticsModel, r0: FloatArray, look: FloatArray, depth: FloatArray) -> BoolArray:
    """(m, T, E) bool: both end depths positive and the image at least ``min_image_length``."""
    positive = (depth[:, :, targets.edges[:, 0]] > 0) & (depth[:, :, targets.edges[:, 1]] > 0)
    return positive & (edge_image_lengths(targets, optics, r0, look, depth) >= optics.min_image_length)


def orientation_bits(targets: TargetSet, r0: FloatArray, theta_deg: float) -> BoolArray:
    """(m, F, 3) bool: acos(unit(r0 - P) . n) <= theta for each vertex P of each facet."""
    to_camera = r0[:, None, :] - targets.vertices[None, :, :]
    to_camera /= np.maximum(np.linalg.norm(to_camera, axis=2, keepdims=True), 1e-300)
    cosines = np.einsum("mfck,fk->mfc", to_camera[:, targets.faces, :], targets.face_normals)
    return cosines >= math.cos(math.radians(theta_deg)) - 1e-12


PACKED_NAMES = ("in_view", "visible", "in_focus", "resolved", "oriented", "inspected")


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
    resolved = _resolved(targets, optics, r0, look, depth)
    oriented = orientation_bits(targets, r0, theta_deg).all(axis=2)
    good_vertex = visible & in_focus
    inspected = (
        good_vertex[:, :, targets.faces].all(axis=3)
        & resolved[:, :, targets.face_edges].all(axis=3)
        & oriented[:, None, :]
    )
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


def compute_features(
    targets: TargetSet,
    optics: OpticsModel,
    occluder: SegmentOccluder,
    positions: FloatArray,
    theta_deg: float,
    chunk_size: int = 64,
    progress: Progress | None = None,
) -> FeatureTable:
    """The feature table of every (candidate, target) action.

    positions : (C, 3) float, metres, feasible candidate viewpoints
    theta_deg : orientation threshold, degrees
    """
    parts = [_empty_chunk(targets)]
    for start in range(0, len(positions), chunk_size):
        parts.append(_chunk_features(targets, optics, occluder, positions[start:start + chunk_size], theta_deg))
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
