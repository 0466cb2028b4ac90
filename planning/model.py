"""The exact optimum's mixed-integer program, in HiGHS's terms (solved in planning/optimum.py).

Variables: x_{e,c,t} = 1 if a camera of entry e stands at candidate c looking at target t (cameras of
one entry are interchangeable, so one binary per action of the entry, not per camera), and y_g in
[0, 1] for each group g of facets inspected by exactly the same actions (merged: same constraints).

    maximise   sum_g area_g y_g
    subject to y_g <= sum of x over the actions inspecting g
               sum_{c,t} x_{e,c,t} <= number of cameras of entry e
               sum_t x_{e,c,t} <= 1                         (one camera of an entry per candidate)
               z_n + z_m <= 1 for conflicting candidates n, m (SPEC 3.6), z_n = sum_t x_n,t

An action inspecting a subset of what another action of the same candidate inspects is fixed at 0, and
so is one inspecting nothing: cameras left over stand where they inspect nothing, free of conflicts
(planning/optimum.py places them). A 14-part STEP assembly's 3 cameras had 3,210 candidates of which
~200 inspect anything: with every camera placed by the model, HiGHS carried ~3,000 useless binaries
and their conflict rows.
"""
from __future__ import annotations

import os
import sys
from dataclasses import dataclass

import numpy as np
import highspy
from scipy.sparse import coo_matrix, csr_matrix, hstack, vstack

from planning.instance import Instance, conflicting_pairs


DOMINANCE_BYTES = 32 * 2**20
"""Working memory of the dominance test's batches."""


@dataclass(frozen=True)
class Model:
    """The MILP as HiGHS takes it: columns x (actions), then y (facet groups); cost -area.

    groups : (G, A) bool sparse, the actions inspecting each group; weights : (G,) its area, m^2;
    offsets : (E + 1,) first action of each entry; inspected : (A, F) bool; dominator : (A,) the action
    standing for each one (itself, or one at the same candidate inspecting all it does)."""

    cost: np.ndarray
    col_upper: np.ndarray
    matrix: csr_matrix
    lower: np.ndarray
    upper: np.ndarray
    groups: csr_matrix
    weights: np.ndarray
    offsets: np.ndarray
    inspected: np.ndarray
    dominator: np.ndarray
    pairs: np.ndarray
    """(k, 2) int: the conflicting candidate nodes where some action is kept, one row each, last in ``matrix``."""

    @property
    def n_actions(self) -> int:
        return len(self.inspected)

    @property
    def kept(self) -> np.ndarray:
        """(A,) bool: the actions not fixed at 0 (dominated, or inspecting nothing)."""
        return self.col_upper[:self.n_actions] > 0

    def area(self, chosen: list[int]) -> float:
        """The area the actions ``chosen`` (global ids) inspect together, m^2."""
        return float(self.weights[np.asarray(self.groups[:, chosen].sum(axis=1)).reshape(-1) > 0].sum())

    def highs(self, conflicts: bool = True) -> highspy.Highs:
        """A quiet, single-threaded HiGHS (a reproducible search; the machine has 2 cores) holding the model;
        without the conflict rows if ``conflicts`` is False (a relaxation: cell_16cams has 45,800 of them,
        and its LP with them did not finish in 60 s by interior point)."""
        highs = quiet_highs()
        highs.setOptionValue("threads", 1)
        kept = len(self.lower) - (0 if conflicts else len(self.pairs))
        n, matrix, lower, upper = len(self.cost), self.matrix[:kept], self.lower[:kept], self.upper[:kept]
        highs.addCols(n, self.cost, np.zeros(n), self.col_upper, 0, np.zeros(0, np.int32), np.zeros(0, np.int32),
                      np.zeros(0))
        highs.addRows(len(lower), lower, upper, matrix.nnz, matrix.indptr[:-1].astype(np.int32),
                      matrix.indices.astype(np.int32), matrix.data)
        return highs


def build_model(instance: Instance, place_all: bool = False) -> Model:
    """The MILP of ``instance``; ``place_all``: the one that places every camera itself (actions that
    inspect nothing kept, every conflict, counts exact), for when the cameras left over find no place."""
    T = instance.n_targets
    inspected = vstack(instance.inspected).toarray()  # (n_actions, F): a model small enough to solve
    n_actions = len(inspected)
    # facets inspected by the same actions are one group; never-inspected groups are dropped
    dense, inverse = unique_rows(inspected.T)
    weights = np.bincount(inverse.reshape(-1), weights=instance.areas, minlength=len(dense))
    useful = dense.any(axis=1)
    groups, weights = csr_matrix(dense[useful]), weights[useful]
    n_groups = groups.shape[0]
    offsets = np.cumsum([0] + [len(p) * T for p in instance.positions])
    n_entries = len(instance.count)
    entry_rows = coo_matrix((np.ones(n_actions), (np.repeat(np.arange(n_entries), np.diff(offsets)),
                                                   np.arange(n_actions))), shape=(n_entries, n_actions))
    node = coo_matrix((np.ones(n_actions), (np.arange(n_actions) // T, np.arange(n_actions))),
                      shape=(n_actions // T, n_actions)).tocsr()
    dominator = dominators(inspected, T)
    kept = (dominator == np.arange(n_actions)) & (place_all | inspected.any(axis=1))
    # conflicts between candidates where some action is kept only: 3,210 candidates 4 cm apart had
    # millions of pairs, nearly all between places where a camera inspects nothing
    pairs = conflicting_pairs(instance, np.unique(np.flatnonzero(kept) // T))
    pair_rows = (node[pairs[:, 0]] + node[pairs[:, 1]]) if len(pairs) else csr_matrix((0, n_actions))
    usage = vstack([node, pair_rows])
    matrix = vstack([
        hstack([-groups.astype(np.float64), _identity(n_groups)]),               # y_g - sum x <= 0
        hstack([entry_rows, csr_matrix((n_entries, n_groups))]),                 # cameras per entry, at most
        hstack([usage, csr_matrix((usage.shape[0], n_groups))]),                 # one per node, conflicts
    ]).tocsr()
    counts = np.asarray(instance.count, dtype=np.float64)
    lower = np.concatenate([np.full(n_groups, -highspy.kHighsInf), counts if place_all else np.zeros(n_entries),
                            np.full(usage.shape[0], -highspy.kHighsInf)])
    upper = np.concatenate([np.zeros(n_groups), counts, np.ones(usage.shape[0])])
    cost = np.concatenate([np.zeros(n_actions), -weights])
    col_upper = np.concatenate([kept.astype(np.float64), np.ones(n_groups)])
    return Model(cost, col_upper, matrix, lower, upper, groups, weights, offsets, inspected, dominator, pairs)


def unique_rows(matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(matrix, axis=0, return_inverse=True)`` of a (R, C) bool matrix, the same rows in the same
    order: each row packed into bytes is one opaque value, compared as memcmp does, which orders
    packed rows as their bits (``packbits`` puts the first column in the top bit). np.unique over the
    C columns as fields took 6.3 s on cell_16cams (2,176 x 22,772), this 0.8 s."""
    packed = np.ascontiguousarray(np.packbits(matrix, axis=1))
    keys = packed.view(np.dtype((np.void, packed.shape[1]))).reshape(-1)
    _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    return matrix[first], inverse.reshape(-1)


def dominators(inspected: np.ndarray, n_targets: int) -> np.ndarray:
    """(A,) for each action, the action of the same candidate inspecting a superset of its facets that
    stands for it, itself if none: a camera there may as well look at that target, and no conflict
    changes. Of equal sets the lowest id stands; of several supersets the largest (the first of them).
    All candidates at once, in batches of a few MB (one candidate at a time: 16 s for 3,210 of them)."""
    n_actions = len(inspected)
    dominator = np.arange(n_actions)
    if n_targets == 1:
        return dominator
    T, F = n_targets, inspected.shape[1]
    batch = max(1, DOMINANCE_BYTES // (4 * T * max(F, 1)))
    order = np.arange(T)
    for start in range(0, n_actions // T, batch):
        rows = inspected[start * T:(start + batch) * T].reshape(-1, T, F).astype(np.float32)
        shared = rows @ rows.transpose(0, 2, 1)  # (n, T, T): |a & b|, exact in float32 below 2^24 facets
        sizes = np.einsum("nii->ni", shared)
        mine, theirs = sizes[:, :, None], sizes[:, None, :]
        covers = (shared == mine) & ((theirs > mine) | ((theirs == mine) & (order[None, :] < order[:, None])))
        best = np.argmax(np.where(covers, theirs, -1.0), axis=2)  # (n, T): the first of the largest
        local = np.where(covers.any(axis=2), best, order[None, :])
        dominator[start * T:(start + batch) * T] = ((np.arange(len(rows)) + start)[:, None] * T + local).reshape(-1)
    while not np.array_equal(dominator[dominator], dominator):  # a chain stands for its top
        dominator = dominator[dominator]
    return dominator


def quiet_highs() -> highspy.Highs:
    """A HiGHS instance without its banner, which it writes to file descriptor 1 when constructed
    (it would corrupt the JSON that ``vantage optimum`` prints)."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            highs = highspy.Highs()
    finally:
        os.dup2(saved, 1)
        os.close(saved)
    highs.setOptionValue("output_flag", False)
    return highs


def _identity(n: int) -> csr_matrix:
    return coo_matrix((np.ones(n), (np.arange(n), np.arange(n))), shape=(n, n)).tocsr()
