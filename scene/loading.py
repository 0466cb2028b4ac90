"""Reading scene files into named triangle meshes.

Object names must survive loading, since targets are picked by name.
trimesh merges the ``o``/``g`` objects of an OBJ file into one geometry, so
OBJ is parsed here; DXF ``3DFACE`` entities are grouped by layer with ezdxf;
GLB/GLTF/PLY/STL/OFF, and STEP (through cascadio, OpenCASCADE, which trimesh
uses and which converts to metres), go through trimesh's scene loader, one
object per scene-graph node, repeated names made unique.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scene.errors import InputError
from scene.types import FloatArray, IntArray


_INDEX_NAME = re.compile(r"^\d+(_\d+)*$")


@dataclass(frozen=True)
class RawObject:
    """One named object as read from the file, before any processing.

    vertices : (n, 3) float, metres
    faces : (m, 3) int, indices into ``vertices``
    """

    name: str
    vertices: FloatArray
    faces: IntArray


def _fan(indices: list[int]) -> list[tuple[int, int, int]]:
    return [(indices[0], indices[k], indices[k + 1]) for k in range(1, len(indices) - 1)]


def _obj_index(token: str, vertex_count: int) -> int:
    value = int(token.split("/")[0])
    return value - 1 if value > 0 else vertex_count + value


def read_obj(path: Path) -> list[RawObject]:
    """Parse ``v``/``f``/``o``/``g`` of a Wavefront OBJ, keeping objects apart."""
    vertices: list[tuple[float, float, float]] = []
    groups: dict[str, list[tuple[int, int, int]]] = {}
    current = path.stem
    text = path.read_text(encoding="utf-8", errors="strict")
    for number, line in enumerate(text.splitlines(), start=1):
        parts = line.split()
        if not parts or parts[0].startswith("#"):
            continue
        try:
            if parts[0] == "v":
                vertices.append((float(parts[1]), float(parts[2]), float(parts[3])))
            elif parts[0] in ("o", "g") and len(parts) > 1:
                current = " ".join(parts[1:])
            elif parts[0] == "f":
                indices = [_obj_index(token, len(vertices)) for token in parts[1:]]
                if len(indices) < 3 or min(indices) < 0 or max(indices) >= len(vertices):
                    raise ValueError("face refers to a missing vertex")
                groups.setdefault(current, []).extend(_fan(indices))
        except (ValueError, IndexError) as error:
            raise InputError(path, f"line {number}", f"cannot parse {parts[0]!r} record: {error}") from None
    all_vertices = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    objects = []
    for name, faces in groups.items():
        faces_array = np.asarray(faces, dtype=np.int64)
        used, local = np.unique(faces_array, return_inverse=True)
        objects.append(RawObject(name, all_vertices[used], local.reshape(-1, 3)))
    return objects


def read_dxf(path: Path) -> list[RawObject]:
    """``3DFACE`` entities grouped by layer; a quad (4th corner distinct) is two triangles."""
    import ezdxf

    try:
        layers = _dxf_faces_by_layer(ezdxf.readfile(str(path)))
    except Exception as error:  # ezdxf raises ValueError, IndexError, ... for corrupt files, not only DXFError
        raise InputError(path, "(file)", f"not a readable DXF file: {type(error).__name__}: {error}") from None
    objects = []
    for name, triangles in layers.items():
        corners = np.asarray(triangles, dtype=np.float64).reshape(-1, 3)
        objects.append(RawObject(name, corners, np.arange(len(corners)).reshape(-1, 3)))
    return objects


def _dxf_faces_by_layer(document) -> dict[str, list[list[tuple[float, float, float]]]]:
    layers: dict[str, list[list[tuple[float, float, float]]]] = {}
    for face in document.modelspace().query("3DFACE"):
        corners = [tuple(face.dxf.get(f"vtx{k}")) for k in range(4)]
        triangles = [corners[:3]]
        if not np.allclose(corners[3], corners[2]):
            triangles.append([corners[0], corners[2], corners[3]])
        layers.setdefault(face.dxf.layer, []).extend(triangles)
    return layers


def read_trimesh_scene(path: Path) -> list[RawObject]:
    """Formats trimesh reads natively; each scene-graph node becomes one object."""
    import trimesh

    try:
        scene = trimesh.load_scene(str(path), process=False)
    except Exception as error:  # trimesh raises many exception types for corrupt files
        raise InputError(path, "(file)", f"not a readable mesh file: {type(error).__name__}: {error}") from None
    objects, taken = [], set()
    for node in scene.graph.nodes_geometry:
        world_from_node, geometry_name = scene.graph[node]
        mesh = scene.geometry[geometry_name]
        if not isinstance(mesh, trimesh.Trimesh):
            continue
        vertices = trimesh.transform_points(np.asarray(mesh.vertices, dtype=np.float64), world_from_node)
        # the node's name, unless it is trimesh's stand-in for a node the file left unnamed (its index)
        unnamed = _INDEX_NAME.match(str(node)) is not None
        name = str(geometry_name if unnamed or node == geometry_name or str(node).startswith(geometry_name) else node)
        if name == path.name:  # single-mesh formats are named after the file: Target1.stl -> Target1
            name = path.stem
        name = _unique(name, taken)  # instances of one part (a STEP assembly's bolts) are objects of their own
        objects.append(RawObject(name, vertices, np.asarray(mesh.faces, dtype=np.int64)))
    return objects


def _unique(name: str, taken: set[str]) -> str:
    """``name``, or ``name-2``, ``name-3``, ... if it is taken; the result is taken from now on."""
    unique, k = name, 1
    while unique in taken:
        k += 1
        unique = f"{name}-{k}"
    taken.add(unique)
    return unique


def read_scene_file(path: str | Path) -> list[RawObject]:
    """All named objects of a scene file; raises :class:`InputError` for bad files."""
    path = Path(path)
    suffix = path.suffix.lower()
    try:
        if suffix == ".obj":
            objects = read_obj(path)
        elif suffix == ".dxf":
            objects = read_dxf(path)
        else:
            objects = read_trimesh_scene(path)
    except UnicodeDecodeError:
        raise InputError(path, "(file)", "not a text OBJ file (undecodable bytes)") from None
    except OSError as error:
        raise InputError(path, "(file)", f"cannot read: {error}") from None
    if not objects:
        raise InputError(path, "(file)", "the file holds no triangle mesh")
    names = [obj.name for obj in objects]
    duplicates = sorted({name for name in names if names.count(name) > 1})
    if duplicates:
        raise InputError(path, f"object {duplicates[0]}", "object name is used twice")
    for obj in objects:
        check_object(path, obj)
    return objects


def check_object(path: Path, obj: RawObject) -> None:
    """Reject empty objects, faces that name missing vertices and non-finite coordinates."""
    if len(obj.faces) == 0:
        raise InputError(path, f"object {obj.name}", "mesh is empty (no faces)")
    faces = np.asarray(obj.faces)
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise InputError(path, f"object {obj.name}", f"faces are not triangles (shape {faces.shape})")
    outside = (faces < 0) | (faces >= len(obj.vertices))
    if outside.any():
        face = int(np.argmax(outside.any(axis=1)))
        raise InputError(path, f"object {obj.name}", f"face {face} refers to a missing vertex")
    bad = ~np.isfinite(obj.vertices).all(axis=1)
    if bad.any():
        raise InputError(path, f"object {obj.name}", f"vertex {int(np.argmax(bad))} is not finite (NaN or inf)")
