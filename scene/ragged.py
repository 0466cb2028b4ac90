"""Ragged arrays (compressed rows: ``offsets`` into one flat array of entries), plain numpy."""
from __future__ import annotations

import numpy as np

from scene.types import BoolArray, IntArray


def gather(offsets: IntArray, rows: IntArray) -> tuple[IntArray, IntArray]:
    """(entries, lengths): the flat indices of the entries of ``rows``, row after row, and each row's length.

    offsets : (R + 1,) int, row r's entries are ``offsets[r]:offsets[r + 1]``
    rows : (k,) int, any order, repeats allowed
    """
    rows = np.asarray(rows, dtype=np.int64)
    lengths = offsets[rows + 1] - offsets[rows]
    starts = np.repeat(offsets[rows] - np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64), lengths)
    return starts + np.arange(int(lengths.sum()), dtype=np.int64), lengths


def replace_rows(offsets: IntArray, entries: np.ndarray, rows: IntArray, part_offsets: IntArray,
                 part_entries: np.ndarray) -> tuple[IntArray, np.ndarray]:
    """(offsets, entries) with ``rows`` replaced by the rows of a part, in the order ``rows`` gives them.

    offsets : (R + 1,) int64, entries : (n,) of any dtype; rows : (k,) int, no repeats;
    part_offsets : (k + 1,) int64, part_entries : (m,) of entries' dtype
    """
    rows = np.asarray(rows, dtype=np.int64)
    lengths = np.diff(offsets)
    lengths[rows] = np.diff(part_offsets)
    out_offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    out = np.empty(int(out_offsets[-1]), dtype=entries.dtype)
    kept = np.setdiff1d(np.arange(len(offsets) - 1), rows)
    out[gather(out_offsets, kept)[0]] = entries[gather(offsets, kept)[0]]
    out[gather(out_offsets, rows)[0]] = part_entries
    return out_offsets, out


def differing_rows(offsets: IntArray, entries: np.ndarray, other_offsets: IntArray, other_entries: np.ndarray) -> IntArray:
    """(k,) int64, increasing: the rows of two ragged arrays of as many rows whose entries differ."""
    lengths, other_lengths = np.diff(offsets), np.diff(other_offsets)
    same_length = np.flatnonzero(lengths == other_lengths)
    mine, counts = gather(offsets, same_length)
    theirs, _ = gather(other_offsets, same_length)
    unlike = np.repeat(same_length, counts)[entries[mine] != other_entries[theirs]]
    return np.union1d(np.flatnonzero(lengths != other_lengths), unlike).astype(np.int64)


def union_mask(rows: list[IntArray], width: int) -> BoolArray:
    """(width,) bool: True at every id of every row (ids below ``width``)."""
    mask = np.zeros(width, dtype=bool)
    if rows:
        mask[np.concatenate(rows)] = True
    return mask
