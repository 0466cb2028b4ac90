"""The looks a searcher considers at one position (seed 6.1-6.3) and what each can examine.

For each angle size of eqs 26-28 the viewing directions of section 6.2 cover the sphere; a look's
influence range is the cubes it may detect the target in, with b > 0: inside the image, inside the
effective range, and examinable in the sensed sphere (the searcher's own knowledge of occlusion).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from search.detection import AngleSize, detection_values
from search.knowledge import SensedSphere
from scene.search_spec import Detection
from search.sphere import unit_vectors, view_directions

TILE_OVERLAP = 0.8
"""Views are laid out for an angle of 0.8 of the real one, so that neighbouring views overlap: b falls
to 0 at the image border, and a target on the seam of two views that merely touch would be missed by both."""


@dataclass(frozen=True)
class Look:
    pan: float
    tilt: float
    zoom: int
    """Index into the angle sizes."""

    def axis(self) -> np.ndarray:
        return unit_vectors(self.pan, self.tilt)


@dataclass(frozen=True)
class ActionTable:
    """Every look at one position with its influence range: ``cubes[k]`` (m_k,) int and ``b[k]`` (m_k,) float."""

    origin: np.ndarray
    looks: list[Look]
    cubes: list[np.ndarray]
    b: list[np.ndarray]

    @functools.cached_property
    def axes(self) -> np.ndarray:
        """(L, 3) float: each look's viewing axis (every decision weighs the turn to each of them)."""
        return np.stack([look.axis() for look in self.looks])

    @classmethod
    def build(cls, sphere: SensedSphere, centres: np.ndarray, sizes: list[AngleSize],
              detection: Detection) -> "ActionTable":
        """``centres`` (n, 3) float: every cube's centre."""
        offsets = centres - sphere.origin
        distance = np.linalg.norm(offsets, axis=1)
        seen = np.flatnonzero(sphere.examinable(centres))
        unit = offsets / np.maximum(distance, 1e-30)[:, None]
        looks, cubes, values = [], [], []
        for zoom, size in enumerate(sizes):
            corner = math.sqrt(1 + math.tan(size.w / 2) ** 2 + math.tan(size.h / 2) ** 2)
            near = seen[(distance[seen] >= size.near) & (distance[seen] <= size.far * corner)]
            for pan, tilt in view_directions(TILE_OVERLAP * min(size.w, size.h)):
                # only points within the cone round the image's corners can be in the image
                near_axis = near[unit[near] @ unit_vectors(pan, tilt) >= 1 / corner - 1e-12]
                b = detection_values(offsets[near_axis], pan, tilt, size, detection)
                keep = b > 0
                looks.append(Look(pan, tilt, zoom))
                cubes.append(near_axis[keep])
                values.append(b[keep])
        return cls(sphere.origin, looks, cubes, values)
