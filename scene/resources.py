"""What a scenario will need, estimated before anything is built or started, against what this machine
has: a scenario that cannot fit is bad input (exit 2, one line), not a MemoryError or a machine
starved by thousands of processes.

The limit is the memory available now (``psutil``), or ``VANTAGE_MEMORY_LIMIT_MB`` when set (for a run
whose agents go to other machines, or to accept the risk). Estimates, per camera entry, from the
range of motion and voxel size (an upper bound on the candidates: infeasible ones are dropped later)
and, once the scene is loaded, its target set:

- thesis mode: the feature table, actions x (3 V + E + F) bits packed plus counts (SPEC 3;
  scene/feature_table.py); an agent holds its own entry's visible and inspected rows;
- coverage mode: each entry's inspected facets (no full table is computed), bounded by a bit per facet
  before they are computed and counted exactly once they are, before any process starts; an agent holds
  them for every entry under the global protocol, under the local one for its neighbours' entries;
- an agent: ~80 MiB of interpreter, libraries and bus beyond that; the scene server ~300 MiB beyond
  every table.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from scene.errors import InputError

MIB = 2**20
AGENT_BASE_BYTES = 80 * MIB
SERVER_BASE_BYTES = 300 * MIB
CANDIDATE_BYTES = 64
"""Building one candidate: its centre, the feasibility masks, the collision query (before any table)."""
LIMIT_VARIABLE = "VANTAGE_MEMORY_LIMIT_MB"


def axis_counts(low, high, voxel_size: float) -> list[int]:
    """Voxel centres along each axis: from ``low + voxel/2`` in steps of ``voxel`` while ``<= high``."""
    return [max(int(math.floor((hi - lo) / voxel_size - 0.5 + 1e-9)) + 1, 0) for lo, hi in zip(low, high)]


def memory_limit() -> tuple[int, str]:
    """(bytes, where the number comes from)."""
    if os.environ.get(LIMIT_VARIABLE):
        try:
            return int(float(os.environ[LIMIT_VARIABLE]) * MIB), f"{LIMIT_VARIABLE}={os.environ[LIMIT_VARIABLE]}"
        except ValueError:
            raise InputError(LIMIT_VARIABLE, "(environment)", f"not a number of megabytes: "
                                                             f"{os.environ[LIMIT_VARIABLE]!r}") from None
    import psutil

    return int(psutil.virtual_memory().available), "available memory"


def _size(n_bytes: float) -> str:
    for unit, scale in (("TiB", 2**40), ("GiB", 2**30), ("MiB", MIB)):
        if n_bytes >= scale:
            return f"{n_bytes / scale:.3g} {unit}"
    return f"{n_bytes:.0f} B"


def _refuse(path, field: str, need: float, what: str) -> None:
    limit, source = memory_limit()
    if need > limit:
        raise InputError(path, field, f"{what} need about {_size(need)}, more than this machine's {_size(limit)} "
                                      f"({source}; set {LIMIT_VARIABLE} to override)")


def check_candidates(path, entries, agents: int | None = None) -> None:
    """Before anything is built: each camera entry's voxel grid must fit (``entries``: CameraSpec), and
    hold a viewpoint for each of its cameras (``agents`` overrides the first entry's count)."""
    for index, entry in enumerate(entries):
        if entry.range_of_motion is None or entry.voxel_size is None:
            continue
        count = math.prod(axis_counts(entry.range_of_motion.min, entry.range_of_motion.max, entry.voxel_size))
        _refuse(path, f"cameras[{index}].voxel_size", count * CANDIDATE_BYTES,
                f"{entry.voxel_size} m gives {count:.3g} candidate viewpoints, which")
        cameras = agents if index == 0 and agents is not None else (entry.count or 1)
        check_room(path, index, cameras, count, "voxel centres")


def check_room(path, entry: int, cameras: int, positions: int, what: str) -> None:
    """Two cameras never share a position: an entry needs at least as many ``positions`` as ``cameras``."""
    if cameras > positions:
        raise InputError(path, f"cameras[{entry}].count", f"{cameras} cameras, but the range of motion holds only "
                         f"{positions} {what} (one camera a position): fewer cameras, or a smaller voxel_size")


def check_agents(scenario) -> None:
    """Before a search's processes start: one process per camera must fit."""
    _refuse(scenario.path, "cameras", len(scenario.cameras) * AGENT_BASE_BYTES,
            f"{len(scenario.cameras)} agent processes")


@dataclass(frozen=True)
class SessionEstimate:
    table_bytes: dict[int, float]
    """camera entry -> what the scene server holds of its tables."""
    held_bytes: dict[int, float]
    """camera entry -> the tables one of its agents holds (beyond AGENT_BASE_BYTES)."""
    agent_bytes: float
    """all agents together."""
    server_bytes: float


def table_bytes(candidates: int, n_targets: int, n_vertices: int, n_edges: int, n_faces: int, mode: str) -> float:
    """An entry's tables as the scene server computes them: in thesis mode the full feature table; in
    coverage mode an upper bound on its inspected facets before they are known (their layout is the
    smaller of packed bits and compressed rows, scene/inspected_rows.py)."""
    actions = candidates * n_targets
    if mode == "coverage":
        return actions * math.ceil(n_faces / 8) + candidates * 24
    return actions * ((3 * n_vertices + n_edges + n_faces) / 8 + 20) + candidates * n_faces / 8


def thesis_knowledge_bytes(candidates: int, n_targets: int, n_vertices: int, n_faces: int) -> float:
    """What a thesis-mode agent holds of its entry's table (agents/knowledge.py): visible and inspected
    rows packed, each action's position, target and eq 4.3 points (40 bytes)."""
    return candidates * n_targets * ((n_vertices + n_faces) / 8 + 40)


def coverage_knowledge_bytes(rows) -> float:
    """What a coverage-mode agent holds of an entry's inspected facets (``rows``: InspectedRows) once it has
    summed over them and asked what they reach (agents/knowledge.py, agents/bit_rows.py): packed, the
    rows, their column index (a 16-bit row id a set bit up to 65,536 rows, else 32-bit) and the whole
    target set as their frame; sparse, the rows over their frame (the facets some row has), the frame, its
    facets' values and which are reached. Plus the candidates (an action's position and target are
    computed from its number)."""
    nnz = len(rows.facets)
    if rows.packs_smaller:
        index = nnz * (2 if rows.n_actions <= 1 << 16 else 4) + 8 * (rows.n_faces + 1)
        held = rows.n_actions * math.ceil(rows.n_faces / 8) + index + 9 * rows.n_faces
    else:
        held = 4 * nnz + rows.offsets.nbytes + 17 * len(np.unique(rows.facets))
    return held + rows.positions.nbytes


def voxel_counts(scenario) -> dict[int, int]:
    """camera entry -> its voxel centres (an upper bound on its candidates)."""
    candidates = {}
    for camera in scenario.cameras:
        box = camera.range_of_motion
        candidates.setdefault(camera.entry, math.prod(axis_counts(box.min, box.max, camera.voxel_size)))
    return candidates


def estimate_session(problem, near: dict[int, frozenset[int]] | None = None) -> SessionEstimate:
    """What a negotiation of ``problem`` (scene/problem.py) holds. In coverage mode, from every entry's
    inspected facets (computed here, or read from the table cache: what the scene server serves and the
    launcher later certifies with); ``near``: for each entry the entries whose facets its agents hold
    (the neighbour graph's, scene/neighbours.py, under the local protocol), None for every entry."""
    scenario, targets = problem.scenario, problem.scene.targets
    sizes = (len(targets.names), targets.n_vertices, targets.n_edges, targets.n_faces)
    if scenario.utility.mode != "coverage":
        candidates = voxel_counts(scenario)
        tables = {e: table_bytes(c, *sizes, "thesis") for e, c in candidates.items()}
        held = {e: thesis_knowledge_bytes(c, sizes[0], sizes[1], sizes[3]) for e, c in candidates.items()}
    else:
        rows = {entry: problem.inspected_rows(entry) for entry in problem.models}
        tables = {entry: float(r.nbytes) for entry, r in rows.items()}
        held = {entry: sum(coverage_knowledge_bytes(rows[e]) for e in (rows if near is None else near[entry]))
                for entry in rows}
    agents = sum(AGENT_BASE_BYTES + held[camera.entry] for camera in scenario.cameras)
    return SessionEstimate(tables, held, agents, SERVER_BASE_BYTES + sum(tables.values()))


def check_tables(scenario, targets) -> None:
    """Once the scene is loaded, before candidates and tables are built: each entry's table must fit."""
    sizes = (len(targets.names), targets.n_vertices, targets.n_edges, targets.n_faces, scenario.utility.mode)
    for entry, candidates in voxel_counts(scenario).items():
        what = "its inspected facets could" if scenario.utility.mode == "coverage" else "its feature table would"
        _refuse(scenario.path, f"cameras[{entry}].voxel_size", table_bytes(candidates, *sizes), what)


def check_processes(scenario) -> None:
    """Before any table is computed: the scene server and one process per camera must fit."""
    cameras = len(scenario.cameras)
    _refuse(scenario.path, "cameras", SERVER_BASE_BYTES + cameras * AGENT_BASE_BYTES, f"{cameras} agents")


def check_session(problem, near: dict[int, frozenset[int]] | None = None) -> None:
    """Before a negotiation's processes start: the scene server and every agent must fit together
    (``near`` as :func:`estimate_session` takes it)."""
    estimate = estimate_session(problem, near)
    cameras = len(problem.scenario.cameras)
    _refuse(problem.scenario.path, "cameras", estimate.server_bytes + estimate.agent_bytes,
            f"the scene server and {cameras} agents")
