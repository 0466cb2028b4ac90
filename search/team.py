"""A search by one or more searchers in simulated time, in one process (for the benchmark and tests).

The order of events is the one the search agents keep over the bus (agents/search_agent.py): the
searcher whose clock is earliest (ties: lowest index) decides next; it has been told every look that
ended by then (failures applied) and discounts the looks still under way. A detection ends the
search at the end of that look; looks decided before that moment still run to completion.
"""
from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np

from search.belief import Belief, CubeGrid
from search.searcher import Decision, Searcher
from scene.search_spec import SearchSpec
from search.world import SearchWorld


@dataclass(frozen=True)
class LookRecord:
    searcher: int
    start_s: float
    end_s: float
    cubes: np.ndarray
    b: np.ndarray
    detected: bool


@dataclass
class SearchOutcome:
    found: bool
    finder: int | None
    time_s: float | None
    actions: int
    """Looks the team took until the detecting one ended (all of them when nothing was found)."""
    looks: int
    moves: int
    curve: list[float]
    """P[F] after each look in the order they were decided (eq 6 from the prior: Lemma 2)."""


def outcome_of(spec: SearchSpec, grid: CubeGrid, records: list[LookRecord], moves: int) -> SearchOutcome:
    """What a search achieved, from its looks (the same for the simulation and a real run's trace)."""
    records = sorted(records, key=lambda r: (r.start_s, r.searcher))
    detections = sorted((r.end_s, r.searcher) for r in records if r.detected)
    curve_of = DetectionCurve(spec, grid)
    curve = [curve_of.add(r.cubes, r.b) for r in records]
    if not detections:
        return SearchOutcome(False, None, None, len(records), len(records), moves, curve)
    time_s, finder = detections[0]
    actions = sum(1 for r in records if r.end_s < time_s) + 1
    return SearchOutcome(True, finder, time_s, actions, len(records), moves, curve)


class DetectionCurve:
    """P[F] = 1 - P(target not detected by any look so far), from the prior (seed Lemma 2)."""

    def __init__(self, spec: SearchSpec, grid: CubeGrid):
        prior = Belief.prior(spec, grid)
        self.weights, self.p_outside = prior.p.copy(), prior.p_outside

    def add(self, cubes: np.ndarray, b: np.ndarray) -> float:
        self.weights[cubes] *= 1.0 - b
        return 1.0 - float(self.weights.sum()) - self.p_outside


def starts_of(spec: SearchSpec, count: int) -> list[tuple[float, float]]:
    if spec.starts:
        return [tuple(spec.starts[k % len(spec.starts)]) for k in range(count)]
    low, high = np.asarray(spec.region.min), np.asarray(spec.region.max)
    return [tuple((low[:2] + high[:2]) / 2)] * count


def simulate(spec: SearchSpec, world: SearchWorld, count: int, seed: int, strategy: str | None = None,
             cache: dict | None = None, planned_looks: int | None = None) -> SearchOutcome:
    """Search with ``count`` searchers; ``cache`` (position -> laser ranges and looks) may be shared
    between trials in the same room, since both depend only on the position. ``planned_looks``: ignore
    detections and take that many looks (the allocation F whose P[F] the seed's figure 12 plots)."""
    strategy = strategy or spec.strategy
    cache = {} if cache is None else cache
    searchers = [Searcher(spec, k, start, strategy, seed) for k, start in enumerate(starts_of(spec, count))]
    for searcher in searchers:
        _sense(searcher, world, cache)
    records: list[LookRecord] = []
    moves, found_at = 0, None
    queue = [(0.0, k) for k in range(count)]
    under_way: list[tuple[float, int, Decision, bool]] = []  # (end, searcher, look, detected)
    numbers = [0] * count
    while queue:
        clock, k = heapq.heappop(queue)
        if found_at is not None and clock >= found_at:
            continue
        searcher = searchers[k]
        ended = sorted((u for u in under_way if u[0] <= clock), key=lambda u: (u[0], u[1], u[2].start_s))
        under_way = [u for u in under_way if u[0] > clock]
        for end, j, look, detected in ended:  # in (end, index, seq) order, as the agents apply them
            if not detected:
                for other in searchers:
                    other.failed(look.cubes, look.b)
        decision = searcher.decide([(u[2].cubes, u[2].b) for u in under_way if u[1] != k])
        if decision.kind == "stop" or (planned_looks is not None and len(records) >= planned_looks):
            continue
        searcher.taken(decision)
        if decision.kind == "move":
            moves += 1
            _sense(searcher, world, cache)
        else:
            detected = planned_looks is None and world.detect(k, numbers[k], np.asarray(decision.position),
                                                              decision.look.pan, decision.look.tilt,
                                                              searcher.sizes[decision.look.zoom])
            numbers[k] += 1
            records.append(LookRecord(k, decision.start_s, decision.end_s, decision.cubes, decision.b, detected))
            for other in searchers:
                other.note_look(decision.position, decision.look)
            under_way.append((decision.end_s, k, decision, detected))
            if detected:
                found_at = decision.end_s if found_at is None else min(found_at, decision.end_s)
        heapq.heappush(queue, (decision.end_s, k))
    return outcome_of(spec, searchers[0].grid, records, moves)


def _sense(searcher: Searcher, world: SearchWorld, cache: dict) -> None:
    key = tuple(np.round(searcher.position, 9))
    if key in cache:
        searcher.sensed(*cache[key])
    else:
        radii = world.laser(searcher.position, searcher.laser_directions())
        searcher.sensed(radii)
        cache[key] = (radii, searcher.table)
