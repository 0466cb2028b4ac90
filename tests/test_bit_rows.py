"""Bit rows in both layouts: the same rows as the dense bools, and sums equal to the last bit to a CSR
product's (the agents' utilities, hence placements and message counts, must not move)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import sparse

from agents.bit_rows import PackedRows, SparseRows


def sparse_rows(dense: np.ndarray) -> SparseRows:
    rows, bits = np.nonzero(dense)
    offsets = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=len(dense)))]).astype(np.int64)
    return SparseRows(offsets, bits.astype(np.int32), dense.shape[1])


LAYOUTS = {"packed": PackedRows.from_dense, "sparse": sparse_rows}


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("density", [0.0, 0.03, 0.5])
def test_rows_and_sums_equal_the_dense_and_csr_forms(density, layout):
    rng = np.random.default_rng(5)
    dense = rng.random((300, 77)) < density
    dense[[0, 17, 299]] = False  # empty rows, first and last included
    rows = LAYOUTS[layout](dense)
    assert len(rows) == 300 and all(np.array_equal(rows.row(k), dense[k]) for k in range(300))
    assert np.array_equal(rows.rows(np.array([5, 0, 299])), dense[[5, 0, 299]])
    assert all(np.array_equal(rows.ids(k), np.flatnonzero(dense[k])) for k in range(300))
    weights = np.where(rng.random(77) < 0.5, 0.0, rng.random(77) * 1e-3)  # zeros are skipped
    matrix = np.where(rng.random((77, 4)) < 0.3, 0.0, rng.random((77, 4)))
    matrix[::5] = 0.0
    csr = sparse.csr_array(dense, dtype=np.float64)
    assert np.array_equal(rows.dot(weights), csr @ weights)  # bit for bit, not approximately
    assert np.array_equal(rows.dot(matrix), csr @ matrix)
    assert np.array_equal(rows.any_rows, dense.any(axis=0))
    # sums are floats even when no weight is set (density 0, or no free area left): they take -inf
    assert rows.dot(np.zeros(77)).dtype == rows.dot(np.zeros((77, 2))).dtype == np.float64


def test_both_layouts_index_the_same_columns():
    dense = np.random.default_rng(8).random((70_000, 9)) < 0.2  # row ids past 16 bits
    packed, sparse = PackedRows.from_dense(dense), sparse_rows(dense)
    assert packed.column_rows.dtype == sparse.column_rows.dtype == np.int32
    assert np.array_equal(packed.column_offsets, sparse.column_offsets)
    assert np.array_equal(packed.column_rows, sparse.column_rows)


def test_counting_common_bits_equals_the_dense_count():
    rng = np.random.default_rng(5)
    dense, mask = rng.random((300, 77)) < 0.3, rng.random(77) < 0.4
    assert np.array_equal(PackedRows.from_dense(dense).count_common(mask), (dense & mask).sum(axis=1))


def test_counting_in_chunks_gives_the_same_counts(monkeypatch):
    rng = np.random.default_rng(7)
    dense, mask = rng.random((1000, 21)) < 0.3, rng.random(21) < 0.5
    monkeypatch.setattr("agents.bit_rows.COUNT_ROWS", 7)
    assert np.array_equal(PackedRows.from_dense(dense).count_common(mask), (dense & mask).sum(axis=1))
    assert PackedRows.from_dense(dense[:0]).count_common(mask).shape == (0,)


def test_unpacking_in_chunks_gives_the_same_rows(monkeypatch):
    rng = np.random.default_rng(6)
    dense = rng.random((1000, 20)) < 0.1
    whole = PackedRows.from_dense(dense)
    monkeypatch.setattr("agents.bit_rows.CHUNK_ROWS", 7)
    chunked = PackedRows.from_dense(dense)
    assert np.array_equal(whole.column_offsets, chunked.column_offsets)
    assert np.array_equal(whole.column_rows, chunked.column_rows)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_rows_replaced_are_the_part_and_the_others_stay(layout):
    """A scene revision's changed rows fetched again (agents/knowledge.py): rows 0, 7 and the last replaced,
    out of order, one of them by an empty row; the column index is the new matrix's."""
    rng = np.random.default_rng(8)
    dense, part = rng.random((40, 50)) < 0.1, rng.random((3, 50)) < 0.3
    part[1] = False
    rows = [39, 0, 7]
    replaced = LAYOUTS[layout](dense).replaced(np.array(rows), LAYOUTS[layout](part))
    expected = dense.copy()
    expected[rows] = part
    assert np.array_equal(replaced.rows(np.arange(40)), expected)
    weights = rng.random(50)
    np.testing.assert_array_equal(replaced.dot(weights), LAYOUTS[layout](expected).dot(weights))
    other = "sparse" if layout == "packed" else "packed"
    with pytest.raises(TypeError):
        LAYOUTS[layout](dense).replaced(np.array(rows), LAYOUTS[other](part))


def test_differing_rows_of_two_ragged_arrays():
    from scene.ragged import differing_rows

    rng = np.random.default_rng(9)
    before = rng.random((30, 20)) < 0.2
    before[20, :4] = [True, True, False, False]
    after = before.copy()
    after[3, :] = False  # shorter
    after[11, np.flatnonzero(~before[11])[:1]] = True  # longer
    after[20, 1:3] = [False, True]  # as long, another bit
    one, two = sparse_rows(before), sparse_rows(after)
    expected = [k for k in range(30) if not np.array_equal(before[k], after[k])]
    assert differing_rows(one.offsets, one.bits, two.offsets, two.bits).tolist() == expected
    assert 20 in expected and 11 in expected


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("per_pass", [1, 5, 64])
def test_sums_taken_in_passes_are_the_same_floats(layout, per_pass, monkeypatch):
    """Passes of a few entries (a row longer than a pass is one pass of its own): still each row's sum in
    increasing bit order, to the last bit."""
    rng = np.random.default_rng(9)
    dense = rng.random((400, 60)) < 0.15
    dense[3] = True  # a row of 60 entries
    dense[[0, 399]] = False
    weights = np.where(rng.random(60) < 0.3, 0.0, rng.random(60) * 1e-3)
    monkeypatch.setattr("agents.bit_rows.ENTRIES_PER_PASS", per_pass)
    rows = LAYOUTS[layout](dense)
    assert np.array_equal(rows.dot(weights), sparse.csr_array(dense, dtype=np.float64) @ weights)
    assert LAYOUTS[layout](dense[:0]).dot(weights).shape == (0,)
