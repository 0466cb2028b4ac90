"""Sparse bit rows: the same rows as the dense bools, and sums equal to the last bit to a CSR product's
(the agents' utilities, hence placements and message counts, must not move)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import sparse

from agents.bit_rows import BitRows


@pytest.mark.parametrize("density", [0.0, 0.03, 0.5])
def test_rows_and_sums_equal_the_dense_and_csr_forms(density):
    rng = np.random.default_rng(5)
    dense = rng.random((300, 77)) < density
    dense[[0, 17, 299]] = False  # empty rows, first and last included
    rows = BitRows.from_dense(dense)
    assert len(rows) == 300 and all(np.array_equal(rows.row(k), dense[k]) for k in range(300))
    assert np.array_equal(rows.rows(np.array([5, 0, 299])), dense[[5, 0, 299]])
    assert all(np.array_equal(rows.ids(k), np.flatnonzero(dense[k])) for k in range(300))
    weights = np.where(rng.random(77) < 0.5, 0.0, rng.random(77) * 1e-3)  # zeros are skipped
    matrix = np.where(rng.random((77, 4)) < 0.3, 0.0, rng.random((77, 4)))
    matrix[::5] = 0.0
    csr = sparse.csr_array(dense, dtype=np.float64)
    assert np.array_equal(rows.dot(weights), csr @ weights)  # bit for bit, not approximately
    assert np.array_equal(rows.dot(matrix), csr @ matrix)
    mask = rng.random(77) < 0.4
    assert np.array_equal(rows.count_common(mask), (dense & mask).sum(axis=1))
    # sums are floats even when no weight is set (density 0, or no free area left): they take -inf
    assert rows.dot(np.zeros(77)).dtype == rows.dot(np.zeros((77, 2))).dtype == np.float64


def test_counting_in_chunks_gives_the_same_counts(monkeypatch):
    rng = np.random.default_rng(7)
    dense, mask = rng.random((1000, 21)) < 0.3, rng.random(21) < 0.5
    monkeypatch.setattr("agents.bit_rows.COUNT_ROWS", 7)
    assert np.array_equal(BitRows.from_dense(dense).count_common(mask), (dense & mask).sum(axis=1))
    assert BitRows.from_dense(dense[:0]).count_common(mask).shape == (0,)


def test_unpacking_in_chunks_gives_the_same_rows(monkeypatch):
    rng = np.random.default_rng(6)
    dense = rng.random((1000, 20)) < 0.1
    whole = BitRows.from_dense(dense)
    monkeypatch.setattr("agents.bit_rows.CHUNK_ROWS", 7)
    chunked = BitRows.from_dense(dense)
    assert np.array_equal(whole.column_offsets, chunked.column_offsets)
    assert np.array_equal(whole.column_rows, chunked.column_rows)
