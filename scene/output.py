"""Writing result files: checked before any work, written atomically (or through a device, FIFO or
socket, never replacing one), and the per-facet feature table (thesis table 4.1)."""
from __future__ import annotations

import csv
import json
import os
import socket
import stat
import tempfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from scene.errors import InputError
from scene.feature_table import FeatureTable
from scene.features import orientation_bits
from scene.target_set import TargetSet


def writes_through(path: str | Path) -> bool:
    """Whether ``path`` is a device, FIFO or socket, which output is written into, never replaces."""
    return _special(Path(path)) is not None


def _special(path: Path) -> int | None:
    """The file type of ``path`` if it is a character or block device, FIFO or socket, else None."""
    try:
        mode = path.stat().st_mode
    except OSError:
        return None
    return None if stat.S_ISREG(mode) or stat.S_ISDIR(mode) else stat.S_IFMT(mode)


def _existing_parent(path: Path, option: str, kind: str) -> None:
    """The nearest existing folder above ``path`` must be a folder this process can write in (tried with
    a temporary file: permission bits say nothing to root, nor of a read-only or virtual file system)."""
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise InputError(path, option, f"cannot hold a {kind}: {parent} is not a directory")
            try:
                tempfile.TemporaryFile(dir=parent).close()
            except OSError as error:
                raise InputError(path, option, f"cannot write in {parent}: {error.strerror}") from None
            return


def check_output_file(path: str | Path, option: str) -> Path:
    """An output file, checked before any work: a directory there (or a file where its folder should
    be) is InputError; a device, FIFO or socket is fine (it is written through)."""
    path = Path(path)
    if path.is_dir():
        raise InputError(path, option, "is a directory; a file is expected")
    _existing_parent(path, option, "file")
    return path


def check_output_folder(path: str | Path, option: str) -> Path:
    """An output folder, checked before any work: anything but a directory there is InputError."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise InputError(path, option, "is not a directory; a folder is expected")
    _existing_parent(path, option, "folder")
    return path


@contextmanager
def _write_through(path: Path, kind: int, mode: str):
    """Write into a device, FIFO or socket as it is: replacing it would swap out, say, /dev/null."""
    if kind == stat.S_IFSOCK:
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as connection:
            connection.connect(str(path))
            with connection.makefile("wb" if "b" in mode else "w") as stream:
                yield stream
        return
    with open(path, mode) as stream:
        yield stream


@contextmanager
def atomic_write(path: str | Path, mode: str = "w"):
    """Open a temporary file beside ``path``; it replaces ``path`` only if the block succeeds. A device,
    FIFO or socket at ``path`` is written through instead."""
    path = Path(path)
    kind = _special(path)
    if kind is not None:
        with _write_through(path, kind, mode) as stream:
            yield stream
        return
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
