"""Ragged arrays (compressed rows: ``offsets`` into one flat array of entries), plain numpy."""
from __future__ import annotations

import numpy as np

from scene.types import IntArray


def gather(offsets: IntArray, rows: IntArray) -> tuple[IntArray, IntArray]:
    """(entries, lengths): the flat indices of the entries of ``rows``, row after row, and each row's length.

    offsets : (R + 1,) int, row r's entries are ``offsets[r]:offsets[r + 1]``
    rows : (k,) int, any order, repeats allowed
    """
    rows = np.asarray(rows, dtype=np.int64)
    lengths = offsets[rows + 1] - offsets[rows]
    starts = np.repeat(offsets[rows] - np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64), lengths)
    return starts + np.arange(int(lengths.sum()), dtype=np.int64), lengths
