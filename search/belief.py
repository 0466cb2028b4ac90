"""Where the target may be: cubes of the region, the prior, and the Bayes update after a failed look.

The region is cut into cubes c_1..c_n (edges adjusted so that a whole number fits along each axis);
``p[i]`` is the probability that the target's centre is in c_i and ``p_outside`` that it is outside
the region (seed eq 2: they sum to 1).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from scene.search_spec import GaussianPrior, RegionsPrior, SearchSpec


@dataclass(frozen=True)
class CubeGrid:
    """Cube centres of the region, x-major (index = (ix * ny + iy) * nz + iz)."""

    low: np.ndarray
    """(3,) float, region minimum corner."""
    edge: np.ndarray
    """(3,) float, cube edge along x, y, z."""
    shape: tuple[int, int, int]

    @classmethod
    def of(cls, spec: SearchSpec) -> "CubeGrid":
        low, high = np.asarray(spec.region.min, float), np.asarray(spec.region.max, float)
        shape = tuple(max(int(round(e)), 1) for e in (high - low) / spec.cube)
        return cls(low, (high - low) / np.asarray(shape), shape)

    @property
    def n(self) -> int:
        return math.prod(self.shape)  # not np.prod: asked once a cube when a LOOK is checked

    def centres(self) -> np.ndarray:
        """(n, 3) float: every cube's centre."""
        index = np.indices(self.shape).reshape(3, -1).T
        return self.low + (index + 0.5) * self.edge

    def index_of(self, points: np.ndarray) -> np.ndarray:
        """(k,) int: the cube holding each point (k, 3), -1 outside the region."""
        cell = np.floor((np.atleast_2d(points) - self.low) / self.edge).astype(np.int64)
        inside = np.all((cell >= 0) & (cell < np.asarray(self.shape)), axis=1)
        flat = np.ravel_multi_index(tuple(np.clip(cell, 0, np.asarray(self.shape) - 1).T), self.shape)
        return np.where(inside, flat, -1)


def prior_weights(spec: SearchSpec, centres: np.ndarray) -> np.ndarray:
    """(n,) float >= 0: the prior's unnormalised weight of each cube centre."""
    prior = spec.prior
    if isinstance(prior, GaussianPrior):
        z = (centres - np.asarray(prior.mean)) / np.asarray(prior.sigma)
        return np.exp(-0.5 * np.einsum("nk,nk->n", z, z))
    if isinstance(prior, RegionsPrior):
        weights = np.full(len(centres), prior.background)
        for box in prior.boxes:
            inside = np.all((centres >= np.asarray(box.min)) & (centres <= np.asarray(box.max)), axis=1)
            weights += box.weight * inside
        return weights
    return np.ones(len(centres))


@dataclass
class Belief:
    p: np.ndarray
    """(n,) float64, probability of each cube."""
    p_outside: float

    @classmethod
    def prior(cls, spec: SearchSpec, grid: CubeGrid) -> "Belief":
        """Raises ValueError when the prior gives no cube any weight (e.g. boxes outside the region)."""
        weights = prior_weights(spec, grid.centres())
        total = float(weights.sum())
        if not total > 0:
            raise ValueError("the prior gives no cube of the region any probability")
        return cls(weights * ((1.0 - spec.p_outside) / total), float(spec.p_outside))

    def total(self) -> float:
        return float(self.p.sum()) + self.p_outside

    def detection_probability(self, cubes: np.ndarray, b: np.ndarray) -> float:
        """P(f) of eq 3 for an action that detects with probability ``b`` (k,) in ``cubes`` (k,) int."""
        return float(np.dot(self.p[cubes], b))

    def fail(self, cubes: np.ndarray, b: np.ndarray) -> None:
        """Eq 5: the action examining ``cubes`` with detection probabilities ``b`` did not detect the target."""
        self.p[cubes] *= 1.0 - b
        norm = float(self.p.sum()) + self.p_outside
        self.p /= norm
        self.p_outside /= norm

    def copy(self) -> "Belief":
        return Belief(self.p.copy(), self.p_outside)
