"""Every bad input ends with exit code 2 and one line naming file, field and problem."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import launcher
from conftest import CUBE_FACES, CUBE_VERTICES, ROOT, base_scenario


def run_features(path, tmp_path, capsys) -> tuple[int, str]:
    code = launcher.main(["features", str(path), "--out", str(tmp_path / "f.csv")])
    err = capsys.readouterr().err
    return code, err


def edit(data: dict, dotted: str, value) -> dict:
    node = data
    *parents, last = dotted.split(".")
    for key in parents:
        node = node[int(key)] if key.isdigit() else node[key]
    if value is KeyError:
        del node[last]
    else:
        node[last] = value
    return data


CASES = [
    # (name, dotted key, new value, expected field, words in the problem)
    ("unknown key", "scene.colour", "red", "scene.colour", "unknown key"),
    ("wrong type", "cameras.0.voxel_size", "big", "cameras[0].voxel_size", "number"),
    ("beta sum", "utility", {"beta": [0.5, 0.5, 0.5, 0.0, 0.0]}, "utility.beta", "sum to 1"),
    ("d <= f", "cameras.0.optics.image_distance", 0.011, "cameras[0].optics", "image_distance"),
    ("negative voxel", "cameras.0.voxel_size", -0.5, "cameras[0].voxel_size", "greater than 0"),
    ("range min > max", "cameras.0.range_of_motion", {"min": [1, 0, 0], "max": [0, 1, 1]},
     "cameras[0].range_of_motion", "greater than max"),
    ("no target", "scene.targets", ["Gearbox"], "scene.targets", "Gearbox"),
    ("missing name", "name", KeyError, "name", "required"),
    ("missing scene file", "scene.file", "nowhere.obj", "scene.file", "no such file"),
    ("unsupported format", "scene.file", "scene.xyz", "scene.file", "unsupported"),
    ("bad epsilon", "utility", {"epsilon": 1.5}, "utility.epsilon", "less than 1"),
    ("bad fault", "faults", [{"kind": "kill", "agent": "cam-1"}], "faults[0]", "exactly one"),
    ("kill of nobody", "faults", [{"kind": "kill", "agent": "cam-9", "round": 1}], "faults[0].agent", "cam-9"),
    ("NaN optics", "cameras.0.optics.aperture", float("nan"), "cameras[0].optics.aperture", "finite"),
]


@pytest.mark.parametrize("name,key,value,field,words", CASES, ids=[c[0] for c in CASES])
def test_scenario_field_errors(factory, tmp_path, capsys, name, key, value, field, words):
    factory.scene({"Target1": (CUBE_VERTICES, CUBE_FACES)})
    path = factory.scenario(edit(base_scenario(), key, value))
    code, err = run_features(path, tmp_path, capsys)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert str(path) in lines[0] and f": {field}" in lines[0] and words in lines[0], lines[0]
    assert not (tmp_path / "f.csv").exists()


def scene_error(factory, tmp_path, capsys, scene_name: str, content: bytes | str) -> str:
    path = tmp_path / scene_name
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    scenario = factory.scenario(base_scenario(scene_name))
    code, err = run_features(scenario, tmp_path, capsys)
    assert code == 2
    assert len(err.strip().splitlines()) == 1, err
    assert "Traceback" not in err
    return err


def test_nan_vertex(factory, tmp_path, capsys):
    vertices = CUBE_VERTICES.copy()
    vertices[3, 1] = np.nan
    text = "o Target1\n" + "".join(f"v {x} {y} {z}\n" for x, y, z in vertices)
    text += "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in CUBE_FACES)
    err = scene_error(factory, tmp_path, capsys, "nan.obj", text)
    assert "object Target1" in err and "vertex 3 is not finite" in err


def test_empty_mesh(factory, tmp_path, capsys):
    err = scene_error(factory, tmp_path, capsys, "empty.obj", "o Target1\nv 0 0 0\nv 1 0 0\n")
    assert "no triangle mesh" in err


def test_corrupt_binary_mesh(factory, tmp_path, capsys):
    err = scene_error(factory, tmp_path, capsys, "broken.glb", b"\x00\x13garbage" * 40)
    assert "broken.glb: (file): not a readable mesh file" in err


def test_corrupt_obj_record(factory, tmp_path, capsys):
    err = scene_error(factory, tmp_path, capsys, "bad.obj", "o Target1\nv 0 0 zero\nf 1 2 3\n")
    assert "bad.obj: line 2" in err


def test_face_refers_to_missing_vertex(factory, tmp_path, capsys):
    err = scene_error(factory, tmp_path, capsys, "bad.obj", "o Target1\nv 0 0 0\nv 1 0 0\nf 1 2 9\n")
    assert "missing vertex" in err


def test_all_candidates_infeasible(factory, tmp_path, capsys):
    big = CUBE_VERTICES * 20.0  # a 20 m box around the whole range of motion
    factory.scene({"Target1": (CUBE_VERTICES + [0, 0, 0], CUBE_FACES), "Hall": (big, CUBE_FACES)})
    data = base_scenario()
    data["cameras"][0]["range_of_motion"] = {"min": [3, 3, 3], "max": [5, 5, 5]}
    path = factory.scenario(data)
    code, err = run_features(path, tmp_path, capsys)
    assert code == 2 and "cameras[0].range_of_motion" in err and "no feasible candidate" in err


def test_not_yaml(factory, tmp_path, capsys):
    path = tmp_path / "scenario.yaml"
    path.write_text("name: [unclosed\n")
    code, err = run_features(path, tmp_path, capsys)
    assert code == 2 and "not valid YAML" in err


def test_missing_scenario_file(tmp_path, capsys):
    code, err = run_features(tmp_path / "absent.yaml", tmp_path, capsys)
    assert code == 2 and "absent.yaml: (file): no such file" in err


def test_duplicate_camera_ids(factory, tmp_path, capsys):
    factory.scene({"Target1": (CUBE_VERTICES, CUBE_FACES)})
    data = base_scenario()
    data["cameras"].append(dict(data["cameras"][0], count=None, id="cam-1"))
    del data["cameras"][1]["count"]
    path = factory.scenario(data)
    code, err = run_features(path, tmp_path, capsys)
    assert code == 2 and "used twice" in err


def test_command_line_prints_no_traceback(factory, tmp_path):
    factory.scene({"Target1": (CUBE_VERTICES, CUBE_FACES)})
    path = factory.scenario(edit(base_scenario(), "utility", {"beta": [1, 1, 0, 0, 0]}))
    done = subprocess.run([sys.executable, str(ROOT / "launcher.py"), "features", str(path), "--out",
                           str(tmp_path / "f.csv")], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr
    assert "utility.beta" in done.stderr
