"""What a scenario will need, estimated before anything is built or started, against what this machine
has: a scenario that cannot fit is bad input (exit 2, one line), not a MemoryError or a machine
starved by thousands of processes.

The limit is the memory available now (``psutil``), or ``VANTAGE_MEMORY_LIMIT_MB`` when set (for a run
whose agents go to other machines, or to accept the risk). Estimates, per camera entry, from the
range of motion and voxel size (an upper bound on the candidates: infeasible ones are dropped later)
and, once the scene is loaded, its target set:

- feature table: actions x (3 V + E + F) bits packed, plus counts (SPEC 3; scene/feature_table.py);
- an agent: ~80 MiB of interpreter, libraries and bus, plus what it holds of tables (the visible and
  inspected rows packed, and in coverage mode the inspected bits' column index, agents/bit_rows.py, ~15%
  of the bits set in the bundled scenes): in thesis mode its own
  entry's; in coverage mode every entry's under the global protocol, under the local one its own and
  those of the entries that can be its neighbours (:func:`possible_neighbours`);
- the scene server: ~300 MiB plus every table.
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
SET_BIT_SHARE = 0.15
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
    """camera entry -> its feature table, packed."""
    held_bytes: dict[int, float]
    """camera entry -> the tables one of its agents holds (beyond AGENT_BASE_BYTES)."""
    agent_bytes: float
    """all agents together."""
    server_bytes: float


def table_bytes(candidates: int, n_targets: int, n_vertices: int, n_edges: int, n_faces: int) -> float:
    actions = candidates * n_targets
    return actions * ((3 * n_vertices + n_edges + n_faces) / 8 + 20) + candidates * n_faces / 8


def agent_table_bytes(candidates: int, n_targets: int, n_vertices: int, n_faces: int, indexed: bool) -> float:
    """What an agent holds of one entry's table (agents/knowledge.py): visible and inspected rows packed,
    each action's position, target and eq 4.3 points (40 bytes), and in coverage mode the column index of
    the inspected bits (agents/bit_rows.py: a 16-bit row id a set bit up to 65,536 rows, else 32-bit)."""
    actions = candidates * n_targets
    index = actions * n_faces * SET_BIT_SHARE * (2 if actions <= 1 << 16 else 4) + 8 * n_faces if indexed else 0.0
    return actions * ((n_vertices + n_faces) / 8 + 40) + index


def possible_neighbours(scenario, targets) -> dict[int, set[int]]:
    """For each camera entry, the entries whose cameras can be its neighbours (SPEC 6a), from geometry alone,
    before any table: a superset of the neighbour graph's (scene/neighbours.py). A facet both can inspect
    has its vertices in view and in focus of both, so within ``far / cos(alpha / 2)`` of both ranges of
    motion; two cameras that can conflict have ranges of motion closer than the conflict distance."""
    from scipy.sparse import csr_matrix
    from scipy.spatial import cKDTree

    from scene.conflict import conflict_limit
    from scene.optics import OpticsModel

    entries = sorted({camera.entry: camera for camera in scenario.cameras}.items())
    low = np.array([c.range_of_motion.min for _, c in entries], dtype=np.float64)
    high = np.array([c.range_of_motion.max for _, c in entries], dtype=np.float64)
    radii = np.array([c.body_radius for _, c in entries])
    tree = cKDTree(targets.vertices)
    rows, columns = [], []
    for k, (_, camera) in enumerate(entries):
        optics = OpticsModel.from_spec(camera.optics)
        reach = optics.far / math.cos(optics.fov_full_angle / 2)
        # the vertices near the box first (a ball around it), then those within reach of the box itself
        around = np.asarray(tree.query_ball_point((low[k] + high[k]) / 2, reach + np.linalg.norm(high[k] - low[k]) / 2),
                            dtype=np.int64)
        gap = np.maximum(np.maximum(low[k] - targets.vertices[around], targets.vertices[around] - high[k]), 0.0)
        hit = around[np.linalg.norm(gap, axis=1) <= reach]
        rows += [k] * len(hit)
        columns += hit.tolist()
    reached = csr_matrix((np.ones(len(rows)), (rows, columns)), shape=(len(entries), targets.n_vertices))
    common = (reached @ reached.T).toarray() > 0  # (E, E): a vertex within reach of both
    near = {}
    for k, (entry, _) in enumerate(entries):
        box_gap = np.linalg.norm(np.maximum(np.maximum(low[k] - high, low - high[k]), 0.0), axis=1)
        close = box_gap < conflict_limit(scenario.utility.min_separation, radii[k], radii)
        near[entry] = {entries[j][0] for j in np.flatnonzero(common[k] | close)} | {entry}
    return near


def estimate_session(scenario, targets) -> SessionEstimate:
    """``targets``: the loaded scene's TargetSet."""
    n_targets, n_vertices, n_edges, n_faces = len(targets.names), targets.n_vertices, targets.n_edges, targets.n_faces
    candidates = {}
    for camera in scenario.cameras:
        box = camera.range_of_motion
        candidates.setdefault(camera.entry, math.prod(axis_counts(box.min, box.max, camera.voxel_size)))
    tables = {e: table_bytes(c, n_targets, n_vertices, n_edges, n_faces) for e, c in candidates.items()}
    coverage = scenario.utility.mode == "coverage"
    held = {entry: [entry] for entry in tables}
    if coverage:
        local = scenario.spec.negotiation.protocol == "local"
        held = possible_neighbours(scenario, targets) if local else {entry: list(tables) for entry in tables}
    held_bytes = {entry: sum(agent_table_bytes(candidates[e], n_targets, n_vertices, n_faces, coverage)
                             for e in held[entry]) for entry in tables}
    agents = sum(AGENT_BASE_BYTES + held_bytes[camera.entry] for camera in scenario.cameras)
    return SessionEstimate(tables, held_bytes, agents, SERVER_BASE_BYTES + sum(tables.values()))


def check_tables(scenario, targets) -> None:
    """Once the scene is loaded, before candidates and tables are built: each entry's table must fit."""
    for entry, size in estimate_session(scenario, targets).table_bytes.items():
        _refuse(scenario.path, f"cameras[{entry}].voxel_size", size, "its feature table would")


def check_session(scenario, targets) -> None:
    """Before a negotiation's processes start: the scene server and every agent must fit together."""
    estimate = estimate_session(scenario, targets)
    _refuse(scenario.path, "cameras", estimate.server_bytes + estimate.agent_bytes,
            f"the scene server and {len(scenario.cameras)} agents")
