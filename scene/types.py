"""Shared type aliases for array data (shapes and units in the names' docs).

All geometry is in metres, float64 unless stated otherwise.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
"""Any float64 array; the docstring of the user gives its shape."""
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]
PackedBits = npt.NDArray[np.uint8]
"""Boolean rows packed with ``np.packbits(..., axis=-1)``."""

Vec3 = tuple[float, float, float]
"""A point or direction in world coordinates, metres."""

Progress = Callable[[int, int], None]
"""Called with (done, total) as long work advances."""
