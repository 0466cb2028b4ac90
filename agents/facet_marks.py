"""Facets marked for a moment: "does this peer's move touch a facet mine touches?", asked of each bidding
neighbour every round. Marks on one bool array of the whole target set a process, set and cleared by id,
so that a question costs the facets it names, not the floor (an array of the whole target set a question
is 375,000 facets at a 10,000-camera plant; ``np.isin`` on the ids sorted them every time, a tenth of a
256-camera simulation). A core runs on one thread, and so does the simulator: one array is enough."""
from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

from scene.types import BoolArray, IntArray

_marks = np.zeros(0, dtype=bool)


@contextmanager
def marked(width: int, facets: list[IntArray], unmarked: list[IntArray]) -> Iterator[BoolArray]:
    """(>= width,) bool, True at ``facets`` but not at ``unmarked`` (facet ids below ``width``), for the
    ``with`` block only: read it, do not keep it."""
    global _marks
    if len(_marks) < width:
        _marks = np.zeros(width, dtype=bool)
    try:
        for ids in facets:
            _marks[ids] = True
        for ids in unmarked:
            _marks[ids] = False
        yield _marks
    finally:
        for ids in facets:
            _marks[ids] = False
