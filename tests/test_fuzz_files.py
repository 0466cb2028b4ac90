"""Random corruption of scenario and mesh files (hypothesis, 600 cases): the command line always ends
with exit 0 or with exit 2 and one line naming the file, never a traceback and never a hang (the
suite's per-test timeout bounds every case)."""
from __future__ import annotations

import io

import pytest
import trimesh
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import launcher
from conftest import CUBE_FACES, CUBE_VERTICES, base_scenario, obj_text

FUZZ = settings(max_examples=100, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def _small(data: dict) -> dict:
    """A scenario with few candidates, so that each case runs in milliseconds."""
    data["cameras"][0]["range_of_motion"] = {"min": [-3.0, -3.0, -1.0], "max": [3.0, 3.0, 1.0]}
    data["cameras"][0]["voxel_size"] = 2.0
    return data


@st.composite
def corrupted(draw, original: bytes) -> bytes:
    """Flip, delete, insert or overwrite a few bytes, or cut the file short."""
    data = bytearray(original)
    for _ in range(draw(st.integers(1, 6))):
        kind = draw(st.sampled_from(["flip", "delete", "insert", "overwrite", "truncate"]))
        at = draw(st.integers(0, max(len(data) - 1, 0)))
        if kind == "flip" and data:
            data[at] ^= 1 << draw(st.integers(0, 7))
        elif kind == "delete" and data:
            del data[at:at + draw(st.integers(1, 16))]
        elif kind == "insert":
            data[at:at] = draw(st.binary(min_size=1, max_size=16))
        elif kind == "overwrite" and data:
            chunk = draw(st.binary(min_size=1, max_size=8))
            data[at:at + len(chunk)] = chunk
        elif kind == "truncate":
            del data[at:]
    return bytes(data)


def _check(path, out, capsys) -> int:
    capsys.readouterr()
    code = launcher.main(["features", str(path), "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code in (0, 2)
    if code == 2:
        assert len(err) == 1 and err[0].startswith("vantage: error: ") and "Traceback" not in err[0]
        assert not out.exists()
    out.unlink(missing_ok=True)
    return code


def _cube_bytes(kind: str) -> bytes:
    if kind == "obj":
        return obj_text({"Target1": (CUBE_VERTICES, CUBE_FACES)}).encode()
    mesh = trimesh.Trimesh(CUBE_VERTICES, CUBE_FACES, process=False)
    if kind == "dxf":
        import ezdxf

        document = ezdxf.new()
        for face in CUBE_FACES:
            document.modelspace().add_3dface([tuple(CUBE_VERTICES[v]) for v in face], dxfattribs={"layer": "Target1"})
        stream = io.StringIO()
        document.write(stream)
        return stream.getvalue().encode()
    exported = (trimesh.Scene({"Target1": mesh}) if kind == "glb" else mesh).export(file_type=kind)
    return exported if isinstance(exported, bytes) else exported.encode()


def _fuzz(corrupt_file, original: bytes, scenario, capsys) -> None:
    """Write ``original`` to ``corrupt_file`` (it must pass), then 100 corruptions of it (exit 0 or 2)."""
    out = scenario.parent / "features.csv"
    corrupt_file.write_bytes(original)
    assert _check(scenario, out, capsys) == 0  # the uncorrupted file is fine
    codes = []

    @FUZZ
    @given(corrupted(original))
    def case(content):
        corrupt_file.write_bytes(content)
        codes.append(_check(scenario, out, capsys))

    case()
    assert len(codes) >= 100 and codes.count(2) > 0


@pytest.mark.parametrize("kind", ["obj", "stl", "ply", "glb", "dxf"])
def test_corrupt_mesh_files(kind, factory, tmp_path, capsys):
    scene = tmp_path / f"Target1.{kind}"  # a single-mesh file's object is named after the file
    _fuzz(scene, _cube_bytes(kind), factory.scenario(_small(base_scenario(scene.name))), capsys)


def test_corrupt_scenario_files(factory, tmp_path, capsys):
    factory.scene({"Target1": (CUBE_VERTICES, CUBE_FACES)})
    scenario = tmp_path / "scenario.yaml"
    _fuzz(scenario, yaml.safe_dump(_small(base_scenario())).encode(), scenario, capsys)
