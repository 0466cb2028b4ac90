"""Array dataclasses as npz bytes (no pickle), for replies that cross the bus."""
from __future__ import annotations

import io
from dataclasses import fields

import numpy as np


def dataclass_to_npz(value) -> bytes:
    return arrays_to_npz(**{f.name: getattr(value, f.name) for f in fields(value)})


def npz_fields(cls, payload: bytes) -> dict[str, np.ndarray]:
    """The arrays of ``cls``'s fields stored in ``payload``; raises ValueError or KeyError if malformed."""
    arrays = npz_arrays(payload)
    return {f.name: arrays[f.name] for f in fields(cls)}


def arrays_to_npz(**arrays: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **{name: np.asarray(value) for name, value in arrays.items()})
    return buffer.getvalue()


def npz_arrays(payload: bytes) -> dict[str, np.ndarray]:
    with np.load(io.BytesIO(payload), allow_pickle=False) as data:
        return {name: data[name] for name in data.files}
