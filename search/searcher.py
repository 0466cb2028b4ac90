"""One searcher's mind: its belief, its knowledge of the room, and its next decision.

The same class drives a search agent process (agents/search_agent.py) and the in-process team
simulation of the benchmark (search/team.py), so both decide alike. A searcher is told of every
failed look (its own and the others', in any order: eq 5 updates commute, seed Lemma 1) and of the
looks others are taking now, whose cubes it discounts as if they had failed already.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from search.actions import ActionTable, Look
from search.belief import Belief, CubeGrid
from search.detection import AngleSize, angle_sizes_at
from search.knowledge import SensedSphere, SolidOccluder, Solidity
from search.planner import choose_look, choose_position, floor_positions, look_cost
from scene.search_spec import SearchSpec
from search.sphere import Tessellation

EXPECTED_SPHERE_CUBES = 4000
"""Cubes (the most probable) scored for each candidate position's expected sensed sphere."""


@dataclass(frozen=True)
class Decision:
    kind: str
    """"look", "move" or "stop"."""
    start_s: float
    end_s: float
    look: Look | None = None
    cubes: np.ndarray | None = None
    b: np.ndarray | None = None
    probability: float = 0.0
    """P(f) under this searcher's belief (looks)."""
    position: tuple[float, float, float] | None = None
    """Camera centre the look is taken from, or the move goes to."""
    reason: str = ""


@dataclass
class Searcher:
    spec: SearchSpec
    index: int
    start: tuple[float, float]
    strategy: str
    seed: int
    grid: CubeGrid = field(init=False)
    belief: Belief = field(init=False)

    def __post_init__(self) -> None:
        self.grid = CubeGrid.of(self.spec)
        self.centres = self.grid.centres()
        self.belief = Belief.prior(self.spec, self.grid)
        self.solidity = Solidity(self.grid)
        self.tessellation = Tessellation.of(self.spec.sphere_divisions)
        low, high = np.asarray(self.spec.region.min), np.asarray(self.spec.region.max)
        self.height = self.spec.camera_height
        self.position = np.array([self.start[0], self.start[1], self.height])
        self.floor = floor_positions(low, high, self.spec.platform.floor_grid)
        self.rng = np.random.default_rng([self.seed, self.index, 3])
        self.axis = np.array([1.0, 0.0, 0.0])
        self.clock = 0.0
        self.visited: list[np.ndarray] = []
        self.table: ActionTable | None = None
        self.taken_looks: set[tuple] = set()
        """(position, pan, tilt, zoom) of every look any searcher took: the same look fails again (seed 4)."""
        self.low, self.high = low, high
        self.sizes: list[AngleSize] = []

    # ---- knowledge ---------------------------------------------------------------------------
    def laser_directions(self) -> np.ndarray:
        return SensedSphere.directions(self.tessellation)

    def sensed(self, radii: np.ndarray, table: ActionTable | None = None) -> None:
        """The laser's ranges at the current position: register solids, list the looks from here
        (``table``: the same list, built before from the same ranges)."""
        sphere = SensedSphere(self.position.copy(), np.asarray(radii, float), self.tessellation)
        self.sizes = angle_sizes_at(self.spec.detection, self.low, self.high, self.position)
        self.solidity.register(sphere)
        self.table = table or ActionTable.build(sphere, self.centres, self.sizes, self.spec.detection)
        self.visited.append(self.position[:2].copy())

    def failed(self, cubes: np.ndarray, b: np.ndarray) -> None:
        """Any searcher's look examining ``cubes`` with ``b`` did not detect the target."""
        self.belief.fail(np.asarray(cubes, dtype=np.int64), np.asarray(b, dtype=float))

    def note_look(self, position, look: Look) -> None:
        """A searcher (this one or another) took ``look`` from ``position``."""
        self.taken_looks.add((tuple(map(float, position)), look.pan, look.tilt, look.zoom))

    # ---- decisions ---------------------------------------------------------------------------
    def decide(self, in_flight: list[tuple[np.ndarray, np.ndarray]]) -> Decision:
        """The next action at ``self.clock``; ``in_flight`` are the (cubes, b) of others' looks under way."""
        belief = self.belief
        if in_flight:
            belief = belief.copy()
            for cubes, b in in_flight:
                belief.fail(cubes, b)
        here = tuple(map(float, self.position))
        used = {k for k, look in enumerate(self.table.looks) if (here, look.pan, look.tilt, look.zoom) in self.taken_looks}
        choice = choose_look(self.strategy, belief, self.table, used, self.axis, self.spec.costs,
                             self.spec.move_threshold, self.rng)
        if choice is not None:
            look = self.table.looks[choice]
            cost = look_cost(self.spec.costs, self.axis, look)
            if self.clock + cost > self.spec.budget_s:
                return Decision("stop", self.clock, self.clock, reason="budget")
            return Decision("look", self.clock, self.clock + cost, look=look,
                            cubes=self.table.cubes[choice], b=self.table.b[choice],
                            probability=belief.detection_probability(self.table.cubes[choice], self.table.b[choice]),
                            position=tuple(map(float, self.position)))
        target = self._next_position(belief)
        if target is None:
            return Decision("stop", self.clock, self.clock, reason="nothing left to examine")
        cost = self.spec.costs.move_s_per_m * float(np.linalg.norm(target[:2] - self.position[:2]))
        if self.clock + cost > self.spec.budget_s:
            return Decision("stop", self.clock, self.clock, reason="budget")
        return Decision("move", self.clock, self.clock + cost, position=tuple(map(float, target)))

    def taken(self, decision: Decision) -> None:
        """Carry out ``decision`` in this searcher's own state (the world answers separately)."""
        self.clock = decision.end_s
        if decision.kind == "look":
            self.note_look(decision.position, decision.look)
            self.axis = decision.look.axis()
        elif decision.kind == "move":
            self.position = np.asarray(decision.position, dtype=float)
            self.table = None

    def _next_position(self, belief: Belief) -> np.ndarray | None:
        platform = self.spec.platform
        reachable = self.solidity.path_open(self.position[:2], self.floor, platform.body_radius, self.height)
        expected = self._expected_spheres(belief, reachable) if self.strategy == "greedy" else None
        index = choose_position(self.strategy, self.position[:2], self.floor, reachable, self.visited, expected, self.rng)
        return None if index is None else np.array([*self.floor[index], self.height])

    def _expected_spheres(self, belief: Belief, reachable: np.ndarray) -> np.ndarray:
        """(k,) float: probability of the cubes each floor position would see within the looks' ranges,
        through the cubes known solid (section 7.1)."""
        order = np.argsort(-belief.p, kind="stable")[:EXPECTED_SPHERE_CUBES]
        order = order[belief.p[order] > 0]
        occluder = SolidOccluder(self.solidity)
        near, far = self.sizes[0].near, self.sizes[-1].far
        expected = np.zeros(len(self.floor))
        for k in np.flatnonzero(reachable):
            origin = np.array([*self.floor[k], self.height])
            distance = np.linalg.norm(self.centres[order] - origin, axis=1)
            ranged = order[(distance >= near) & (distance <= far)]
            expected[k] = float(belief.p[ranged][occluder.clear(origin, self.centres[ranged])].sum())
        return expected
