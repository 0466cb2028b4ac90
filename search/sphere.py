"""Directions on the sphere around the camera: the sensed sphere's tessellation (seed section 5, eq 24)
and the viewing directions that cover it for one angle size (section 6.2, eqs 31-33).

Tilt is measured from +z (up) in [0, pi], pan counter-clockwise from +x in [0, 2 pi).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def unit_vectors(pan: np.ndarray, tilt: np.ndarray) -> np.ndarray:
    """(k, 3) float: the unit vectors of directions (pan, tilt), radians."""
    pan, tilt = np.asarray(pan, float), np.asarray(tilt, float)
    return np.stack([np.sin(tilt) * np.cos(pan), np.sin(tilt) * np.sin(pan), np.cos(tilt)], axis=-1)


@dataclass(frozen=True)
class Tessellation:
    """The patches of eq 24: 2m tilt slices of alpha = pi / 2m; slice i has ``pans[i]`` pan ranges of
    ``steps[i]`` (the last one shorter); the two polar caps are one patch each."""

    divisions: int
    steps: np.ndarray
    """(2m,) float, pan step of each slice (2 pi for the caps)."""
    pans: np.ndarray
    """(2m,) int, number of patches in each slice."""

    @classmethod
    def of(cls, divisions: int) -> "Tessellation":
        alpha = math.pi / divisions
        steps = np.empty(divisions)
        for i in range(1, divisions + 1):
            if i in (1, divisions):
                steps[i - 1] = 2 * math.pi
            elif i * alpha <= math.pi / 2 + 1e-12:
                steps[i - 1] = 2 * math.asin(math.sin(alpha / 2) / math.sin(i * alpha))
            else:
                steps[i - 1] = 2 * math.asin(math.sin(alpha / 2) / math.sin((i - 1) * alpha))
        pans = np.ceil(2 * math.pi / steps - 1e-9).astype(np.int64)
        return cls(divisions, steps, pans)

    @property
    def alpha(self) -> float:
        return math.pi / self.divisions

    @property
    def offsets(self) -> np.ndarray:
        """(2m + 1,) int: index of each slice's first patch; the last entry is the number of patches."""
        return np.concatenate([[0], np.cumsum(self.pans)])

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """(pan, tilt) of each patch's central axis, where the laser is pinged: (P,) float each."""
        pans, tilts = [], []
        for i, (count, step) in enumerate(zip(self.pans, self.steps)):
            low = np.arange(count) * step
            high = np.minimum(low + step, 2 * math.pi)
            pans.append((low + high) / 2)
            tilts.append(np.full(count, (i + 0.5) * self.alpha))
        return np.concatenate(pans), np.concatenate(tilts)

    def patch_of(self, directions: np.ndarray) -> np.ndarray:
        """(k,) int: the patch holding each direction (k, 3) (need not be unit length, must be non-zero)."""
        length = np.linalg.norm(directions, axis=1)
        tilt = np.arccos(np.clip(directions[:, 2] / length, -1.0, 1.0))
        pan = np.mod(np.arctan2(directions[:, 1], directions[:, 0]), 2 * math.pi)
        slice_ = np.minimum((tilt / self.alpha).astype(np.int64), self.divisions - 1)
        column = np.minimum((pan / self.steps[slice_]).astype(np.int64), self.pans[slice_] - 1)
        return self.offsets[slice_] + column


def _pan_half_width(alpha: float, tilt: float) -> float:
    """Half of eq 31's pan range for a square view of full angle ``alpha`` centred at ``tilt`` (upper half)."""
    return math.atan(math.sin(alpha / 2) / math.sin(min(tilt + alpha / 2, math.pi / 2)))


def _lowest_covered_tilt(alpha: float, tilt: float) -> float:
    """Eq 33's lower bound: the tilt nearest the pole still covered over the whole pan range of eq 32."""
    a = alpha / 2
    ratio = math.sin(a) ** 2 * math.sin(tilt - a) ** 2 / math.sin(min(tilt + a, math.pi / 2)) ** 2
    return math.acos(math.cos(tilt - a) / math.sqrt(1 + ratio))


def view_directions(alpha: float) -> list[tuple[float, float]]:
    """(pan, tilt) of views of a square angle ``alpha`` that together cover the sphere (section 6.2):
    bands of tilt from the equator towards each pole, each band cut into equal pan ranges of at most
    eq 31's width, then one view at each pole. Ordered band by band, pan increasing (the order in
    which the non-planning strategy takes them)."""
    upper: list[tuple[float, float]] = []
    edge = math.pi / 2  # the band's tilt edge nearer the equator
    while edge > alpha / 2 + 1e-9:
        tilt = edge - alpha / 2
        width = 2 * _pan_half_width(alpha, tilt)
        count = math.ceil(2 * math.pi / width - 1e-9)
        upper += [((k + 0.5) * 2 * math.pi / count, tilt) for k in range(count)]
        lowest = _lowest_covered_tilt(alpha, tilt)
        if lowest >= edge - 1e-9:  # no progress: cannot happen for alpha < pi, but never loop forever
            break
        edge = lowest
    directions = []
    for pan, tilt in upper:
        directions.append((pan, tilt))
        directions.append((pan, math.pi - tilt))
    return directions + [(0.0, 0.0), (0.0, math.pi)]
