"""Rows of bits (which vertices each action sees, which facets it inspects) with a column index (for
each bit, the rows that have it) for the sums an agent needs every round: "what would each action add"
touches only the bits whose weight is not zero, which in coverage mode are the few facets nobody else
inspects yet. Plain numpy: an agent imports no sparse matrix library.

Two layouts, whichever is smaller: :class:`PackedRows` (``np.packbits`` rows as the full feature table
has them, ~5x less than dense bools: the bundled cells, where an action inspects 2-27% of the facets) and
:class:`SparseRows` (each row's bit ids: a plant floor, where it inspects 0.1%: 120 KB an entry of a
256-camera plant against 14.5 MB packed).

Every sum runs over a row's bits in increasing bit order starting from 0.0 and skips zero weights
(x + 0.0 == x): the same floats, to the last bit, in both layouts and as the CSR product it replaces,
so that placements and message counts do not move.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from scene.ragged import gather, replace_rows
from scene.types import BoolArray, FloatArray, IntArray, PackedBits

CHUNK_ROWS = 256
"""Rows unpacked at a time while indexing: the dense form of a whole table is never held (4,096 rows of
2,176 facets took 40 MB of temporaries, 256 take 2 MB and 20% more time)."""
COUNT_ROWS = 4096
"""Rows ANDed at a time (a few MB of temporaries)."""
ENTRIES_PER_PASS = 1 << 16
"""Set bits a sum takes at a time (~3 MB of temporaries)."""


class BitRows(ABC):
    """A rows x ``width`` bit matrix; the layouts (below) hold the bits and build the column index."""

    width: int

    @abstractmethod
    def __len__(self) -> int: ...

    @abstractmethod
    def rows(self, rows: IntArray) -> BoolArray:
        """(len(rows), N) bool."""

    @abstractmethod
    def ids(self, row: int) -> IntArray:
        """The set bits of one row, increasing."""

    @abstractmethod
    def _build_column_index(self) -> tuple[IntArray, IntArray]:
        """(column offsets, column rows): see :attr:`column_offsets`, :attr:`column_rows`."""

    @abstractmethod
    def replaced(self, rows: IntArray, part: "BitRows") -> "BitRows":
        """These bits with ``rows`` (k,) int, no repeats, replaced by the k rows of ``part``, which has this
        layout (TypeError if not)."""

    def row(self, row: int) -> BoolArray:
        """(N,) bool."""
        return self.rows(np.array([row]))[0]

    @cached_property
    def column_offsets(self) -> IntArray:
        """(N + 1,) int64 into :attr:`column_rows`."""
        return self._column_index[0]

    @cached_property
    def any_rows(self) -> BoolArray:
        """(N,) bool: the bits some row has (what any action of the table can reach)."""
        return self.column_offsets[1:] > self.column_offsets[:-1]

    @cached_property
    def column_rows(self) -> IntArray:
        """(nnz,) uint16 (int32 beyond 65,536 rows), for each bit the rows having it, increasing: the
        largest thing an agent holds (3 M entries at a yard-sized table)."""
        return self._column_index[1]

    @cached_property
    def _column_index(self) -> tuple[IntArray, IntArray]:
        """Built at the first sum, not before: rows that are only read (the visible vertices an agent
        reports) never cost an index."""
        return self._build_column_index()

    def _row_dtype(self):
        return np.uint16 if len(self) <= 1 << 16 else np.int32

    def dot(self, weights: FloatArray) -> FloatArray:
        """Each row's sum of ``weights`` over its set bits: weights (N,) -> (A,), or (N, P) -> (A, P)."""
        weights = np.asarray(weights, dtype=np.float64)
        if weights.ndim == 2:
            return np.stack([self.dot(column) for column in weights.T], axis=1).reshape(len(self), -1)
        sums = np.zeros(len(self), dtype=np.float64)
        for bits in self._passes(np.flatnonzero(weights)):
            # the column segments of those bits, one after the other, in increasing bit order
            entries, lengths = gather(self.column_offsets, bits)
            # add.at adds in array order, and pass after pass in increasing bit order: each row's sum runs
            # over its bits in increasing order from 0.0
            np.add.at(sums, self.column_rows[entries], np.repeat(weights[bits], lengths))
        return sums

    def _passes(self, bits: IntArray) -> list[IntArray]:
        """``bits`` (increasing) cut into runs of about ENTRIES_PER_PASS set entries: the temporaries of a
        sum over every bit took 40 bytes an entry, 120 MB at a yard-sized table (22,772 actions x 2,176
        facets), three times the agent's own tables."""
        lengths = self.column_offsets[bits + 1] - self.column_offsets[bits]
        cuts = np.unique(np.searchsorted(np.cumsum(lengths), np.arange(ENTRIES_PER_PASS, int(lengths.sum()),
                                                                       ENTRIES_PER_PASS)))
        return [run for run in np.split(bits, cuts) if len(run)]


@dataclass(frozen=True, eq=False)
class PackedRows(BitRows):
    """packed : (A, ceil(N / 8)) uint8 rows of ``np.packbits``; width : N."""

    packed: PackedBits
    width: int

    @classmethod
    def from_packed(cls, packed: PackedBits, width: int) -> "PackedRows":
        return cls(np.ascontiguousarray(packed), width)

    @classmethod
    def from_dense(cls, dense: BoolArray) -> "PackedRows":
        dense = np.asarray(dense, dtype=bool)
        return cls.from_packed(np.packbits(dense, axis=1), dense.shape[1])

    def __len__(self) -> int:
        return len(self.packed)

    def rows(self, rows: IntArray) -> BoolArray:
        return np.unpackbits(self.packed[np.asarray(rows, dtype=np.int64)], axis=1, count=self.width).astype(bool)

    def ids(self, row: int) -> IntArray:
        return np.flatnonzero(self.row(row))

    def count_common(self, bits: BoolArray) -> IntArray:
        """(A,) int64: how many of ``bits`` (N,) each row has, by AND and popcount of the packed rows
        (the V_int of a thesis-mode round: 6 s of a 16-camera simulation as a sum of ones)."""
        mask = np.packbits(np.asarray(bits, dtype=bool))
        return np.concatenate([np.bitwise_count(self.packed[start:start + COUNT_ROWS] & mask).sum(axis=1, dtype=np.int64)
                               for start in range(0, len(self.packed), COUNT_ROWS)] or [np.zeros(0, np.int64)])

    def _build_column_index(self) -> tuple[IntArray, IntArray]:
        counts = np.zeros(self.width, dtype=np.int64)
        for dense in self._chunks():
            counts += dense.sum(axis=0)
        offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        rows = np.empty(int(offsets[-1]), dtype=self._row_dtype())
        filled = offsets[:-1].copy()
        for start, dense in zip(range(0, len(self.packed), CHUNK_ROWS), self._chunks()):
            columns, chunk_rows = np.nonzero(dense.T)  # by column, then row: rows stay increasing
            first = np.searchsorted(columns, np.arange(self.width))
            rows[filled[columns] + np.arange(len(columns)) - first[columns]] = chunk_rows + start
            filled += np.bincount(columns, minlength=self.width)
        return offsets, rows

    def replaced(self, rows: IntArray, part: BitRows) -> "PackedRows":
        if not isinstance(part, PackedRows):
            raise TypeError(f"packed rows take packed rows, not {type(part).__name__}")
        packed = self.packed.copy()
        packed[np.asarray(rows, dtype=np.int64)] = part.packed
        return PackedRows(packed, self.width)

    def _chunks(self):
        for start in range(0, len(self.packed), CHUNK_ROWS):
            yield np.unpackbits(self.packed[start:start + CHUNK_ROWS], axis=1, count=self.width).astype(bool)


@dataclass(frozen=True, eq=False)
class SparseRows(BitRows):
    """offsets : (A + 1,) int64 into ``bits``; bits : (nnz,) int32, each row's set bits, increasing;
    width : N."""

    offsets: IntArray
    bits: IntArray
    width: int

    def __len__(self) -> int:
        return len(self.offsets) - 1

    def rows(self, rows: IntArray) -> BoolArray:
        entries, lengths = gather(self.offsets, rows)
        dense = np.zeros((len(rows), self.width), dtype=bool)
        dense[np.repeat(np.arange(len(rows)), lengths), self.bits[entries]] = True
        return dense

    def ids(self, row: int) -> IntArray:
        return self.bits[self.offsets[row]:self.offsets[row + 1]].astype(np.int64)

    @cached_property
    def any_rows(self) -> BoolArray:
        """As :attr:`BitRows.any_rows`, without the column index (which only this asks for)."""
        return np.bincount(self.bits, minlength=self.width) > 0

    def dot(self, weights: FloatArray) -> FloatArray:
        """As :meth:`BitRows.dot`, row by row: ``np.bincount`` adds each entry's weight to its row in entry
        order, which is each row's bits in increasing order (zero weights included, which change no sum).
        Rows of about ENTRIES_PER_PASS entries at a time, each row whole in one pass. At a 1,024-camera
        plant the column index's scattered adds (``np.add.at``) were a fifth of a simulation."""
        weights = np.asarray(weights, dtype=np.float64)
        if weights.ndim == 2:
            return super().dot(weights)
        sums = np.empty(len(self), dtype=np.float64)
        for start, stop in zip(self._row_passes[:-1], self._row_passes[1:]):
            lengths = np.diff(self.offsets[start:stop + 1])
            entries = self.bits[self.offsets[start]:self.offsets[stop]]
            sums[start:stop] = np.bincount(np.repeat(np.arange(stop - start), lengths), weights=weights[entries],
                                           minlength=stop - start)
        return sums

    @cached_property
    def _row_passes(self) -> IntArray:
        """(k + 1,) int: the first row of each pass of :meth:`dot`, and the number of rows."""
        cuts = np.searchsorted(self.offsets, np.arange(ENTRIES_PER_PASS, int(self.offsets[-1]), ENTRIES_PER_PASS))
        return np.unique(np.concatenate([[0], cuts, [len(self)]])).astype(np.int64)

    def replaced(self, rows: IntArray, part: BitRows) -> "SparseRows":
        if not isinstance(part, SparseRows):
            raise TypeError(f"sparse rows take sparse rows, not {type(part).__name__}")
        return SparseRows(*replace_rows(self.offsets, self.bits, rows, part.offsets, part.bits), self.width)

    def _build_column_index(self) -> tuple[IntArray, IntArray]:
        offsets = np.concatenate([[0], np.cumsum(np.bincount(self.bits, minlength=self.width))]).astype(np.int64)
        row_of_entry = np.repeat(np.arange(len(self), dtype=self._row_dtype()), np.diff(self.offsets))
        # a stable sort by bit keeps each bit's rows in the increasing order the rows come in
        return offsets, row_of_entry[np.argsort(self.bits, kind="stable")]
