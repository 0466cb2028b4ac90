"""The agent's knowledge base (thesis 4.5.3): the feature data of its own camera, fetched once
from the scene server, as flat per-action arrays (action a = candidate a // T looking at target a % T)."""
from __future__ import annotations

import dataclasses
from functools import cached_property

import numpy as np

from agents.bit_rows import BitRows, PackedRows, SparseRows
from scene.client import SceneClient
from scene.feature_table import FeatureTable
from scene.inspected_rows import InspectedRows, actions_of
from scene.scenario import UtilitySpec
from scene.target_set import TargetSet
from scene.types import BoolArray, FloatArray, IntArray
from scene.utility import local_utility

FETCHED = ("visible", "inspected", "counts")
"""What a thesis-mode agent takes of its feature table: the bits it tells the others and sums, and the
counts of eq 4.3. A coverage-mode agent takes the inspected facets only (scene server ``inspected``)."""


@dataclasses.dataclass(frozen=True)
class KnowledgeBase:
    """candidates : (C, 3) float, metres, the camera's viewpoints; inspected : A rows of F facet bits (A = C x
    T; agents/bit_rows.py: an action sees a few percent of the facets, so "area each action would add" is a
    sum over set bits, 100x faster than a dense product at 20,000 actions). An action's position and target
    are computed from its number (``position``, ``target_of``), not held: as (A, 3) and (A,) arrays they were
    32 bytes an action, 16 MB a table of a 10,000-camera plant's 2,500 targets.
    Thesis mode only (None in coverage mode, whose decisions and reports need neither): mu : (A,) float,
    eq 4.3 points; visible : A rows of V vertex bits.

    frame : (F_l,) int, increasing: the facets of the target set the columns of ``inspected`` stand for.
    Sparse rows (a plant floor) are framed by the facets some action of the table inspects: a
    10,000-camera plant has ~375,000 facets and a camera's table reaches ~2,000, and every sum, mask and
    union of the others' facets over the whole target set made a camera's round grow with the floor
    (4 ms of each round at 4,096 cameras). Packed rows keep the whole target set. Column order is the
    target set's, so every sum adds the same terms in the same order: placements do not move.
    """

    targets: TargetSet
    candidates: FloatArray
    inspected: BitRows
    frame: IntArray
    mu: FloatArray | None = None
    visible: PackedRows | None = None

    @classmethod
    def of_actions(cls, targets: TargetSet, candidates: FloatArray, inspected: BitRows, **thesis) -> "KnowledgeBase":
        """``inspected``'s columns are the whole target set's facets; framed if sparse."""
        inspected, frame = _framed(inspected)
        return cls(targets, candidates, inspected, frame, **thesis)

    @classmethod
    def from_table(cls, targets: TargetSet, table: FeatureTable, beta: tuple[float, ...]) -> "KnowledgeBase":
        """A thesis-mode knowledge base, of a full feature table."""
        return cls.from_arrays(targets, {name: getattr(table, name) for name in ("positions", *FETCHED)}, beta)

    @classmethod
    def from_arrays(cls, targets: TargetSet, arrays: dict[str, np.ndarray], beta: tuple[float, ...]) -> "KnowledgeBase":
        """From ``positions`` and the :data:`FETCHED` arrays of a feature table (scene/feature_table.py)."""
        counts = arrays["counts"]
        n_actions = counts.shape[0] * counts.shape[1]
        return cls.of_actions(
            targets, arrays["positions"],
            PackedRows.from_packed(arrays["inspected"].reshape(n_actions, -1), targets.n_faces),
            mu=local_utility(counts.reshape(-1, 5), targets, beta),
            visible=PackedRows.from_packed(arrays["visible"].reshape(n_actions, -1), targets.n_vertices))

    @classmethod
    def from_rows(cls, targets: TargetSet, rows: InspectedRows) -> "KnowledgeBase":
        """A coverage-mode knowledge base, in the layout the scene server would send it in."""
        if rows.packs_smaller:
            inspected = PackedRows.from_packed(rows.packed().reshape(rows.n_actions, -1), rows.n_faces)
        else:
            inspected = SparseRows(rows.offsets, rows.facets, rows.n_faces)
        return cls.of_actions(targets, rows.positions, inspected)

    @classmethod
    def of_entry(cls, problem, entry: int) -> "KnowledgeBase":
        """In process, as the scene server of ``problem`` (scene/problem.py) gives it to an agent of
        camera entry ``entry``: the simulator's and the tests'."""
        targets = problem.scene.targets
        if problem.scenario.utility.mode == "coverage":
            return cls.from_rows(targets, problem.inspected_rows(entry))
        return cls.from_table(targets, problem.features(entry), problem.scenario.utility.beta)

    @classmethod
    def fetch(cls, client: SceneClient, targets: TargetSet, entry: int, spec: UtilitySpec) -> "KnowledgeBase":
        """Over the bus, from the scene server (``targets``: its target set, fetched once an agent: a
        plant's is 2 MB, asked for each of 18 neighbour entries by 256 agents it timed the server out)."""
        candidates = client.candidates(entry)
        if spec.mode != "coverage":
            return cls.from_arrays(targets, client.feature_arrays(entry, len(candidates), FETCHED), spec.beta)
        layout = client.inspected(entry, len(candidates), len(targets.names))
        return cls.of_actions(targets, candidates, _bit_rows(layout, targets))

    def with_rows(self, candidates: list[int], layout) -> "KnowledgeBase | None":
        """This coverage-mode knowledge base with the rows of ``candidates`` replaced by ``layout`` (theirs, in
        the scene server's layout: scene/client.py ``inspected``), as a scene revision changed them; None
        if the server's layout of the table is no longer this one (it is then fetched whole)."""
        actions = actions_of(candidates, self.n_targets)
        try:
            revised = self._unframed().replaced(actions, _bit_rows(layout, self.targets))
        except TypeError:
            return None
        inspected, frame = _framed(revised)
        return dataclasses.replace(self, inspected=inspected, frame=frame)

    def _unframed(self) -> BitRows:
        if isinstance(self.inspected, SparseRows):
            return SparseRows(self.inspected.offsets, self.frame[self.inspected.bits], self.targets.n_faces)
        return self.inspected

    def with_targets(self, targets: TargetSet) -> "KnowledgeBase":
        """This table with the same targets otherwise valued (their weights: a weight event)."""
        return dataclasses.replace(self, targets=targets)

    def facets_of(self, action: int) -> IntArray:
        """The facet ids (of the whole target set, increasing) ``action`` inspects: what an FVL carries."""
        return self.frame[self.inspected.ids(action)]

    @cached_property
    def frame_values(self) -> FloatArray:
        """(F_l,) float: :attr:`TargetSet.face_values` of the frame's facets, square metres."""
        values = self.targets.face_values
        return values if len(self.frame) == len(values) else values[self.frame]

    def in_frame(self, facets: IntArray) -> BoolArray:
        """(F_l,) bool: the frame's facets among ``facets`` (ids of the whole target set, any order, repeats
        and ids outside the frame allowed)."""
        return frame_mask(self.frame, facets)

    @property
    def n_targets(self) -> int:
        return len(self.targets.names)

    @property
    def n_actions(self) -> int:
        return len(self.candidates) * self.n_targets

    def position(self, action) -> FloatArray:
        """(3,) float, metres, the position of ``action`` (an int); (k, 3) of actions (k,) int."""
        return self.candidates[np.asarray(action) // self.n_targets]

    def target_of(self, action) -> IntArray:
        """The target index ``action`` (an int, or (k,) int) looks at."""
        return np.asarray(action) % self.n_targets

    def aimed_at(self, target: int) -> IntArray:
        """(C,) int: the actions that look at target index ``target``, one a candidate."""
        return np.arange(target, self.n_actions, self.n_targets)

    def by_action(self, per_candidate: np.ndarray) -> np.ndarray:
        """Rows per candidate (C, ...) as rows per action (A, ...): what depends on the position only is
        computed T times fewer (distances to the others were 60% of a 16-camera thesis run)."""
        return np.repeat(per_candidate, self.n_targets, axis=0)

    def target_name(self, action: int) -> str:
        return self.targets.names[int(self.target_of(action))]

    def look_at(self, action: int) -> FloatArray:
        return self.targets.centroids[int(self.target_of(action))]

    def reported_vertices(self, action: int) -> IntArray:
        """The vertex ids an FVL of ``action`` carries: its visible vertices in thesis mode (they count
        for the others' overlap, V_int); none in coverage mode, which has no use for them: no agent holds
        a visibility table, and a plant's FVLs are half the bytes."""
        if self.visible is not None:
            return self.visible.ids(action)
        return np.zeros(0, dtype=np.int64)


def frame_positions(frame: IntArray, facets: IntArray) -> IntArray:
    """The places in ``frame`` (increasing ids) of those of ``facets`` it holds, in their order, repeats kept."""
    facets = np.asarray(facets, dtype=np.int64).reshape(-1)
    if not len(frame) or not len(facets):
        return np.zeros(0, dtype=np.int64)
    at = np.minimum(np.searchsorted(frame, facets), len(frame) - 1)
    return at[frame[at] == facets]


def frame_mask(frame: IntArray, facets: IntArray) -> BoolArray:
    """(len(frame),) bool: which of ``frame`` (increasing ids) are among ``facets``."""
    mask = np.zeros(len(frame), dtype=bool)
    mask[frame_positions(frame, facets)] = True
    return mask


def _framed(rows: BitRows) -> tuple[BitRows, IntArray]:
    """Rows over the whole target set as (rows over their frame, the frame): sparse rows keep the facets
    some row has, renumbered in the same order; packed rows keep all."""
    if not isinstance(rows, SparseRows):
        return rows, np.arange(rows.width, dtype=np.int64)
    frame = np.unique(rows.bits).astype(np.int64)
    return SparseRows(rows.offsets, np.searchsorted(frame, rows.bits).astype(np.int32), len(frame)), frame


def _bit_rows(layout, targets: TargetSet) -> BitRows:
    """Inspected rows in the scene server's layout (packed bits, or offsets and facets) as bit rows."""
    if isinstance(layout, np.ndarray):
        return PackedRows.from_packed(layout, targets.n_faces)
    return SparseRows(*layout, targets.n_faces)
