"""Writing result files atomically, and the per-facet feature table (thesis table 4.1)."""
from __future__ import annotations

import csv
import json
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from scene.features import FeatureTable, orientation_bits
from scene.model import TargetSet


@contextmanager
def atomic_write(path: str | Path, mode: str = "w"):
    """Open a temporary file beside ``path``; it replaces ``path`` only if the block succeeds."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(temporary, 0o666 & ~umask)  # mkstemp makes 0600; results are for everyone to read
    try:
        with os.fdopen(handle, mode, newline="" if "b" not in mode else None) as stream:
            yield stream
        os.replace(temporary, path)
    except BaseException:
        os.unlink(temporary)
        raise


def write_json(path: str | Path, data: object) -> None:
    with atomic_write(path) as stream:
        json.dump(data, stream, indent=2)
        stream.write("\n")


FACET_COLUMNS = ("candidate", "x", "y", "z", "target", "facet", "VIS", "FOV", "DOF", "RES", "FOR", "inspected")


def write_feature_table(path: str | Path, table: FeatureTable, targets: TargetSet, theta_deg: float) -> int:
    """Write one row per (candidate, target, facet); ``.npz`` keeps the packed arrays instead.

    VIS, FOV, DOF count the facet's vertices visible, in view and in focus; RES
    its resolved edges; FOR its vertices within the orientation threshold.
    Returns the number of rows (actions x facets).
    """
    path = Path(path)
    rows = table.n_candidates * table.n_targets * table.n_faces
    if path.suffix == ".npz":
        with atomic_write(path, "wb") as stream:
            np.savez_compressed(
                stream, positions=table.positions, look_at=table.look_at, targets=np.array(targets.names),
                faces=targets.faces, edges=targets.edges, **{name: getattr(table, name) for name in
                ("in_view", "visible", "in_focus", "resolved", "oriented", "inspected", "counts")},
            )
        return rows
    with atomic_write(path) as stream:
        writer = csv.writer(stream)
        writer.writerow(FACET_COLUMNS)
        for c in range(table.n_candidates):
            x, y, z = (f"{v:.6f}" for v in table.positions[c])
            for_count = orientation_bits(targets, table.positions[c:c + 1], theta_deg)[0].sum(axis=1)
            for t, name in enumerate(targets.names):
                vis = table.bits("visible", c, t)[targets.faces].sum(axis=1)
                fov = table.bits("in_view", c, t)[targets.faces].sum(axis=1)
                dof = table.bits("in_focus", c, t)[targets.faces].sum(axis=1)
                res = table.bits("resolved", c, t)[targets.face_edges].sum(axis=1)
                inspected = table.bits("inspected", c, t)
                for f in range(table.n_faces):
                    writer.writerow((c, x, y, z, name, f, vis[f], fov[f], dof[f], res[f], for_count[f], int(inspected[f])))
    return rows
