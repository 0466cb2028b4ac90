"""Colours of the view: one per target and per camera, grey occluders, a utility colour ramp."""
from __future__ import annotations

import numpy as np

OCCLUDER = (150, 150, 150)
UNINSPECTED = (70, 70, 78)
CONFLICT = (230, 30, 30)

# Okabe-Ito, then Tol's bright: distinguishable for colour-blind readers
_CYCLE = np.array([
    (230, 159, 0), (86, 180, 233), (0, 158, 115), (240, 228, 66), (0, 114, 178), (213, 94, 0), (204, 121, 167),
    (68, 119, 170), (102, 204, 238), (34, 136, 51), (204, 187, 68), (238, 102, 119), (170, 51, 119),
], dtype=np.uint8)


def cycle(index: int) -> tuple[int, int, int]:
    """The index-th distinct colour (targets and cameras each count from 0)."""
    return tuple(int(c) for c in _CYCLE[index % len(_CYCLE)])


def ramp(values: np.ndarray, low: float | None = None, high: float | None = None) -> np.ndarray:
    """(n, 3) uint8: values (n,) mapped ``low`` -> ``high`` (default: their own range) onto dark blue ->
    teal -> yellow (viridis' ends)."""
    values = np.asarray(values, dtype=np.float64)
    low = values.min(initial=0.0) if low is None else low
    span = (values.max(initial=0.0) if high is None else high) - low
    share = np.clip((values - low) / span, 0.0, 1.0) if span > 0 else np.zeros_like(values)
    stops = np.array([(68, 1, 84), (33, 145, 140), (253, 231, 37)], dtype=np.float64)
    position = share * (len(stops) - 1)
    lower = np.minimum(position.astype(int), len(stops) - 2)
    weight = (position - lower)[:, None]
    return np.round(stops[lower] * (1 - weight) + stops[lower + 1] * weight).astype(np.uint8)


def camera_counts(counts: np.ndarray) -> np.ndarray:
    """(n, 3) uint8: facets inspected by no camera grey, by 1 to the most cameras dark blue to yellow."""
    counts = np.asarray(counts)
    colours = ramp(counts, low=1, high=max(int(counts.max(initial=0)), 2))
    colours[counts == 0] = UNINSPECTED
    return colours
