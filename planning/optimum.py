"""The exact optimum of the coverage objective (the MILP of planning/model.py), with a proven bound.

The incumbent is the best of greedy and any given arrangements (the agents'), improved by single swaps
(planning/local_search.py); the bound is the linear relaxation's, solved by HiGHS and certified
(planning/relaxation.py), or, where it does not finish in its share of the time, its multipliers improved
by subgradient descent (planning/subgradient.py). Only if they are further apart than asked does HiGHS's branch
and bound run, from the incumbent, with the time left: a time-limited solve never reports less than
greedy, and the reported gap bounds how far the arrangement can be from the optimum.
"""
from __future__ import annotations

import hashlib
import multiprocessing
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import highspy

import planning.model
import planning.relaxation
from planning.errors import NoArrangement
from planning.instance import Instance, greedy_actions
from planning.local_search import swap_descent
from planning.model import Model, build_model
from planning.relaxation import lagrangian_bound, solve_relaxation
from planning.subgradient import subgradient_bound
from scene.conflict import conflict_limit
from scene.table_cache import TableCache, table_key


FALLBACK_S = 1.0
"""Seconds the model that places every camera may take past the limit, when the cameras that inspect
nothing find no free place (a crowded room: rare, and small)."""
MILP_GRACE_S = 0.5
"""Seconds the MILP's child has past its time limit (which HiGHS overruns) to send what it found."""
PROVEN = 1e-6
"""Relative gap under which an arrangement counts as optimal (HiGHS's own default is 1e-4)."""


@dataclass(frozen=True)
class Solution:
    actions: list[list[int]]
    """For each entry, the chosen action ids (c * T + t), ascending."""
    covered_area: float
    share: float
    gap: float
    """1 - share / bound: how far the arrangement can be from the optimum, at most."""
    seconds: float
    optimal: bool
    bound: float
    """A proven upper bound on the coverage share of any arrangement of these cameras."""
    bound_method: str
    """What proved it: ``lp-relaxation`` (the LP's duals, certified), ``subgradient`` (multipliers improved
    by descent, planning/subgradient.py), ``milp`` (branch and bound's dual bound), ``optimal`` or
    ``total`` (the whole target area: nothing better was found in time)."""
    groups: int
    """Facet groups of the model (facets inspected by the same actions are one)."""
    actions_kept: int
    """Actions left after those another action of the same candidate dominates."""


def solve_coverage(instance: Instance, time_limit_s: float = 60.0, starts: list[list[list[int]]] = (),
                   gap: float = 0.0) -> Solution:
    """The best arrangement found within ``time_limit_s`` and a proven bound on every arrangement;
    ``starts`` are arrangements to start from (per entry, action ids); branch and bound runs only while
    the gap is above ``gap``."""
    started = time.perf_counter()
    deadline = time.monotonic() + time_limit_s
    model = build_model(instance)
    incumbent = _incumbent(instance, model, starts, deadline)
    total = float(instance.areas.sum())
    area, proven = (-1.0 if incumbent is None else model.area(incumbent)), False
    bound, method = _bound(instance, model, max(area, 0.0), deadline)
    if incumbent is None or (area < bound * (1 - max(gap, PROVEN)) and time.monotonic() < deadline):
        area, incumbent, tighter, proven = _branch_and_bound(model, incumbent, area, bound, deadline)
        bound, method = (tighter, "milp") if tighter < bound else (bound, method)
    incumbent = None if incumbent is None else _placed_in_full(model, instance, incumbent)
    if incumbent is None:  # the cameras left over find no free place: the model that places them all
        model = build_model(instance, place_all=True)
        start = _incumbent(instance, model, starts, deadline)
        area, incumbent, tighter, proven = _branch_and_bound(model, start, -1.0 if start is None else model.area(start),
                                                             bound, max(deadline, time.monotonic() + FALLBACK_S))
        bound, method = (tighter, "milp") if tighter < bound else (bound, method)
    if incumbent is None:
        raise NoArrangement(f"no arrangement of {sum(instance.count)} cameras is free of conflicts (proven: the MILP "
                            "has no solution); fewer cameras, or a smaller min_separation")
    offsets = model.offsets
    actions = [[int(a - offsets[e]) for a in incumbent if offsets[e] <= a < offsets[e + 1]]
               for e in range(len(instance.count))]
    area = float(instance.areas[model.inspected[incumbent].any(axis=0)].sum())
    bound = min(max(bound, area), total)
    optimal = proven or area >= bound * (1 - PROVEN)
    method = "optimal" if proven else method
    return Solution(actions, area, area / total, 0.0 if optimal else 1.0 - area / bound,
                    time.perf_counter() - started, optimal, bound / total, method, len(model.weights),
                    int(model.kept.sum()))


def _placed_in_full(model: Model, instance: Instance, chosen: list[int]) -> list[int] | None:
    """``chosen`` (global action ids, at most each entry's count) with the cameras left over placed where
    they inspect nothing and conflict with nobody: each at the first such candidate of its entry; None if
    some camera finds none."""
    T, offsets = instance.n_targets, model.offsets
    positions = np.concatenate(instance.positions)
    radius = np.repeat(np.asarray(instance.radius, dtype=np.float64), [len(p) for p in instance.positions])
    placed = sorted(chosen)
    for e, count in enumerate(instance.count):
        missing = count - sum(offsets[e] <= a < offsets[e + 1] for a in chosen)
        for node in range(offsets[e] // T, offsets[e + 1] // T):
            if missing == 0:
                break
            others = np.asarray([a // T for a in placed], dtype=np.int64)
            apart = np.linalg.norm(positions[others] - positions[node], axis=1)
            if not np.any(apart < conflict_limit(instance.min_separation, radius[node], radius[others])):
                placed.append(node * T)
                missing -= 1
        if missing:
            return None
    return sorted(placed)


def _bound(instance: Instance, model: Model, area: float, deadline: float) -> tuple[float, str]:
    """A proven bound on the covered area (m^2) and what proved it, in at most half the time left (the rest
    is branch and bound's): the linear relaxation in a third of it, then, unless it proved the
    arrangement of ``area`` optimal, subgradient descent on its multipliers (from the LP's duals when
    it gave any) in another sixth. The LP of an open scan of 16k facets had not finished in 42 s;
    descent bounds it within 0.2% of the LP's optimum in 1-2 s."""
    total = float(instance.areas.sum())
    share = (deadline - time.monotonic()) / 2
    relaxed, duals = _relaxed_area(instance, model, share * 2 / 3)
    bound, method = (total, "total") if relaxed is None else (relaxed, "lp-relaxation")
    if area < bound * (1 - PROVEN):
        descent = subgradient_bound(model.groups, model.weights, model.offsets, instance.count, instance.n_targets,
                                    area, min(deadline, time.monotonic() + share / 3), start=duals)
        if descent < bound:
            bound, method = descent, "subgradient"
    return bound, method


def _incumbent(instance: Instance, model: Model, starts, deadline: float) -> list[int] | None:
    """The best of greedy and ``starts`` that places every camera, improved by single swaps (global ids);
    None if none does (greedy can block its own last camera: branch and bound may still find one)."""
    offsets = model.offsets
    complete = [sorted(int(model.dominator[offsets[e] + a]) for e, ids in enumerate(c) for a in ids)
                for c in [greedy_actions(instance), *starts] if [len(ids) for ids in c] == list(instance.count)]
    if not complete:
        return None
    best = [a for a in max(complete, key=model.area) if model.kept[a]]  # those inspecting nothing are placed last
    entry_of = np.repeat(np.arange(len(instance.count)), np.diff(offsets))
    node_of = np.arange(offsets[-1]) // instance.n_targets
    return swap_descent(model.groups, model.weights, np.where(model.kept, entry_of, -1), node_of, model.pairs,
                        best, deadline)


def _branch_and_bound(model: Model, incumbent: list[int] | None, area: float, bound: float,
                      deadline: float) -> tuple[float, list[int] | None, float, bool]:
    """HiGHS's MILP from ``incumbent`` until ``deadline``: (area, arrangement, bound, proven optimal), each
    the better of what it had and what HiGHS found or proved. HiGHS's word is taken only when the
    objective it reports is the area of the arrangement it returns: given a start, HiGHS 1.16 has
    returned "optimal" with an objective above its own solution's (a hypothesis-found instance; without
    the start it solved it), so then it runs once more without one."""
    for start in ([incumbent] if incumbent is not None else []) + [None]:
        if time.monotonic() >= deadline:
            break
        found = _run_milp(model, start, deadline)
        if found is None:
            continue
        chosen, found_area, dual, proven = found
        if found_area > area:
            area, incumbent = found_area, chosen
        if np.isfinite(dual):
            # HiGHS minimises -area: its dual bound is a lower bound on that, proven to its tolerance
            bound = min(bound, -dual * (1 + 1e-7) + 1e-7 * float(model.weights.sum()))
        return area, incumbent, max(bound, area), proven
    return area, incumbent, bound, False


def _run_milp(model: Model, start: list[int] | None, deadline: float) -> tuple[list[int], float, float, bool] | None:
    """One HiGHS solve: (its arrangement, that arrangement's area, dual bound, proven optimal), or None if it
    found no arrangement, reported an objective its arrangement does not have, or did not end by
    ``deadline``. In a forked child, killed at the deadline: HiGHS overran its own time limit by 0.5-5 s
    on the MILP of a 17k-facet scan (its nodes' LPs are not interrupted), and a time limit is a limit."""
    if "fork" not in multiprocessing.get_all_start_methods():
        return _solve_milp(model, start, deadline)
    context = multiprocessing.get_context("fork")
    receive, send = context.Pipe(duplex=False)
    child = context.Process(target=_milp_child, args=(model, start, deadline, send), daemon=True)
    child.start()
    send.close()
    found = None
    try:
        if receive.poll(max(deadline - time.monotonic(), 0.0) + MILP_GRACE_S):
            found = receive.recv()
    except (EOFError, OSError):
        found = None  # the child died: what it found is lost, not the incumbent
    finally:
        if child.is_alive():
            child.kill()
        child.join()
        receive.close()
    return found


def _milp_child(model: Model, start: list[int] | None, deadline: float, send) -> None:
    send.send(_solve_milp(model, start, deadline - MILP_GRACE_S))


def _solve_milp(model: Model, start: list[int] | None, deadline: float) -> tuple[list[int], float, float, bool] | None:
    n, n_actions = len(model.cost), model.n_actions
    highs = model.highs()
    highs.setOptionValue("time_limit", float(max(deadline - time.monotonic(), 0.01)))
    highs.setOptionValue("mip_rel_gap", PROVEN)  # at 1e-9 a 14-part assembly took 22 s to prove, at 1e-6 ...
    highs.changeColsIntegrality(n_actions, np.arange(n_actions, dtype=np.int32),
                                np.full(n_actions, highspy.HighsVarType.kInteger))
    if start is not None:
        values = np.zeros(n)
        values[start] = 1.0
        values[n_actions:] = np.asarray(model.groups[:, start].sum(axis=1)).reshape(-1) > 0
        highs.setSolution(n, np.arange(n, dtype=np.int32), values)
    highs.run()
    info = highs.getInfo()
    values = np.asarray(highs.getSolution().col_value)
    if not info.primal_solution_status or len(values) != n:
        return None
    chosen = [int(a) for a in np.flatnonzero(values[:n_actions] > 0.5)]
    area = model.area(chosen)
    if abs(-float(info.objective_function_value) - area) > 1e-7 * float(model.weights.sum()):
        return None
    proven = highs.getModelStatus() == highspy.HighsModelStatus.kOptimal
    return chosen, area, float(info.mip_dual_bound), proven


def relaxation_bound(instance: Instance, coverage: float, time_limit_s: float = 10.0,
                     descent_s: float = 2.0) -> tuple[float, str]:
    """An upper bound on every arrangement's coverage (a share of the target area) and what proved it:
    the linear relaxation's optimum, certified (planning/relaxation.py), usually far tighter than the
    submodular bound (planning/bound.py); if its solve gives no duals within ``time_limit_s``, multipliers
    found by subgradient descent in ``descent_s`` (aiming at ``coverage``, an arrangement's)."""
    model = build_model(instance)
    total = float(instance.areas.sum())
    bound, method = _relaxed_area(instance, model, time_limit_s)[0], "lp-relaxation"
    if bound is None:
        bound, method = subgradient_bound(model.groups, model.weights, model.offsets, instance.count,
                                          instance.n_targets, coverage * total, time.monotonic() + descent_s), "subgradient"
    return min(bound / total, 1.0), method


_RELAXED: dict[bytes, float] = {}
"""Certified relaxation bounds (m^2) of the instances met in this process, by fingerprint: a sweep
certifies the agents', greedy's and the optimum's row of each camera count, the same LP of seconds
three or four times (12 solves, 25 of a 49 s sweep of 1..3 cameras)."""
BOUND = ".bound"
"""Kept in the table cache too (scene/table_cache.py): every coverage run of a scene certifies the same
instance, an LP of 2 s for three cameras and 3-12 s for sixteen, in a fresh process each time."""


def _relaxed_area(instance: Instance, model: Model, time_limit_s: float) -> tuple[float | None, np.ndarray | None]:
    """The certified bound of the relaxation, m^2 (None: no duals in time), and the duals if they were
    computed now (a bound met before comes without them). Without the conflict rows: the certificate
    drops them anyway."""
    key = _fingerprint(instance)
    if key in _RELAXED:
        return _RELAXED[key], None
    cache, cache_key = TableCache.in_force(), table_key([key, *_CERTIFYING_CODE])
    stored = cache.get_bytes(cache_key, BOUND) if cache is not None else None
    if stored is not None and len(stored) == 8:
        _RELAXED[key] = float(np.frombuffer(stored, dtype="<f8")[0])
        return _RELAXED[key], None
    duals = solve_relaxation(lambda: model.highs(conflicts=False), len(model.weights), time_limit_s)
    if duals is None:
        return None, None
    _RELAXED[key] = lagrangian_bound(model.groups, model.weights, duals, model.offsets, instance.count,
                                     instance.n_targets)
    if cache is not None:
        cache.put_bytes(cache_key, np.asarray([_RELAXED[key]], dtype="<f8").tobytes(), BOUND)
    return _RELAXED[key], duals


_CERTIFYING_CODE = tuple(Path(module.__file__).read_bytes() for module in (planning.relaxation, planning.model))
"""What a stored bound was computed by, part of its key: a changed certificate never meets an old bound."""


def _fingerprint(instance: Instance) -> bytes:
    """What the relaxation depends on (no positions: it has no conflict rows), hashed."""
    digest = hashlib.blake2b(digest_size=20)
    digest.update(np.asarray([*instance.count, instance.n_targets], dtype=np.int64).tobytes())
    digest.update(np.ascontiguousarray(instance.areas, dtype=np.float64).tobytes())
    for inspected in instance.inspected:  # canonical CSR (sorted indices): no dense copy of a big matrix
        digest.update(np.asarray(inspected.shape, dtype=np.int64).tobytes())
        digest.update(inspected.indptr.astype(np.int64).tobytes())
        digest.update(inspected.indices.astype(np.int64).tobytes())
    return digest.digest()
