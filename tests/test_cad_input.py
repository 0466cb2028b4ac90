"""A user's own part: a run from their own folder, STEP files, units, target patterns, the objects a
file holds, and cameras given from a datasheet."""
from __future__ import annotations

import copy
import json
import subprocess

import numpy as np
import pytest
import trimesh

import launcher
from conftest import CUBE_FACES, CUBE_VERTICES, OPTICS, base_scenario
from launch.process import vantage_command
from launch.run import run
from planning.instance import instance_of
from planning.optimum import solve_coverage
from scene.errors import InputError
from scene.model import describe_objects, load_scene
from scene.problem import build_problem
from scene.scenario import load_scenario
from step_boxes import step_boxes  # scenarios/, on the path (conftest)

F, N, D = 0.012, 4.0, 0.01207 * 0.012 / (0.01207 - 0.012)
DATASHEET = {"sensor": {"width_px": 640, "height_px": 480, "pixel_size": 1e-5},
             "lens": {"focal_length": F, "f_number": N, "focus_distance": D}, "blur_pixels": 1, "min_edge_pixels": 2}
"""conftest's OPTICS from a datasheet: aperture f/N = 3 mm, focused at D where f D / (D - f) = 12.07 mm,
the smaller side 480 pixels of 10 um = 4.8 mm, a blur circle of one pixel."""


def test_a_run_from_my_own_folder_with_relative_paths(factory, tmp_path):
    factory.scene({"Target1": (CUBE_VERTICES, CUBE_FACES)})
    factory.scenario(base_scenario())
    command = vantage_command("run", "scenario.yaml", "--out", "out", "--casebase", "cases", "--mode", "coverage")
    done = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr
    result = json.loads((tmp_path / "out" / "result.json").read_text())
    assert result["converged"] and result["run"]["scenario_file"] == str(tmp_path / "scenario.yaml")
    assert sorted(p.name for p in (tmp_path / "cases").glob("*.sqlite")) == ["cam-1.sqlite", "cam-2.sqlite"]


def test_step_parts_are_objects_named_after_their_products_in_metres(tmp_path):
    (tmp_path / "cell.step").write_text(step_boxes([("Target1", (-100, -100, 0), (100, 100, 200)),
                                                    ("Fixture", (300, -50, 0), (400, 50, 100))], "mm"))
    (tmp_path / "part.stp").write_text(step_boxes([("Bracket", (0, 0, 0), (10, 4, 2))], "in"))
    rows = {row["name"]: row for row in describe_objects(tmp_path / "cell.step")}
    assert sorted(rows) == ["Fixture", "Target1"]
    assert np.allclose(rows["Target1"]["bounds"], [[-0.1, -0.1, 0], [0.1, 0.1, 0.2]], atol=1e-6)
    assert rows["Target1"]["closed"] and rows["Target1"]["triangles"] == 12
    (bracket,) = describe_objects(tmp_path / "part.stp")
    assert np.allclose(bracket["bounds"], [[0, 0, 0], [0.254, 0.1016, 0.0508]], atol=1e-6)


def test_a_step_scene_runs_and_units_that_contradict_it_are_refused(factory, tmp_path, capsys):
    (tmp_path / "cell.step").write_text(step_boxes([("Target1", (-500, -500, -500), (500, 500, 500))], "mm"))
    scenario = factory.scenario(base_scenario("cell.step"))
    problem = build_problem(load_scenario(scenario))
    assert problem.scene.targets.n_faces == 12 and np.allclose(problem.scene.targets.vertices.max(axis=0), 0.5)
    data = base_scenario("cell.step")
    data["scene"]["units"] = "in"
    wrong = factory.scenario(data, "wrong.yaml")
    assert launcher.main(["features", str(wrong), "--out", str(tmp_path / "f.csv")]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "scene.units" in error[0] and "is in mm" in error[0]


def test_units_scale_a_unitless_mesh_before_the_transform(factory):
    factory.scene({"Target1": (CUBE_VERTICES * 1000.0, CUBE_FACES)}, "mm.obj")
    factory.scene({"Target1": (CUBE_VERTICES, CUBE_FACES)}, "m.obj")
    move = {"translate": [0.5, 0.0, 0.0], "rotate_deg": [0, 0, 90]}
    in_mm, in_m = base_scenario("mm.obj"), base_scenario("m.obj")
    in_mm["scene"] |= {"units": "mm", "transform": move}
    in_m["scene"] |= {"transform": move}
    mm = build_problem(load_scenario(factory.scenario(in_mm, "mm.yaml")))
    m = build_problem(load_scenario(factory.scenario(in_m, "m.yaml")))
    assert np.allclose(mm.scene.targets.vertices, m.scene.targets.vertices)
    assert np.allclose(m.scene.targets.vertices.min(axis=0), [0.0, -0.5, -0.5])  # rotated, then moved in metres
    assert np.array_equal(mm.features(0).counts, m.features(0).counts)


def test_targets_by_glob_pattern(factory, tmp_path, capsys):
    objects = {"Wheel_front": (CUBE_VERTICES, CUBE_FACES), "Wheel_rear": (CUBE_VERTICES + [3, 0, 0], CUBE_FACES),
               "Chassis": (CUBE_VERTICES + [0, 3, 0], CUBE_FACES)}
    factory.scene(objects)
    for pattern, expected in ((["Wheel*"], {"Wheel_front", "Wheel_rear"}), (["*"], set(objects)),
                              (["Chassis", "Wheel_r?ar"], {"Chassis", "Wheel_rear"})):
        data = base_scenario()
        data["scene"]["targets"] = pattern
        scene = load_scene(load_scenario(factory.scenario(data)))
        assert {obj.name for obj in scene.objects if obj.is_target} == expected, pattern
    data = base_scenario()
    data["scene"]["targets"] = ["Door*"]
    with pytest.raises(InputError, match="Door"):
        load_scene(load_scenario(factory.scenario(data)))


def test_objects_lists_a_gltf_with_unnamed_instances_named_after_their_mesh(tmp_path, capsys):
    scene = trimesh.Scene()
    bolt = trimesh.creation.box((0.01, 0.01, 0.05))
    for k in range(3):  # nodes the file leaves unnamed are named by their index on loading
        scene.add_geometry(bolt, geom_name="Bolt", node_name=str(k),
                           transform=trimesh.transformations.translation_matrix([0.1 * k, 0, 0]))
    scene.add_geometry(trimesh.creation.box((1, 1, 0.1)), geom_name="plate", node_name="Table")
    scene.export(tmp_path / "bolts.glb")
    assert launcher.main(["objects", str(tmp_path / "bolts.glb"), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    names = [row["name"] for row in rows]
    assert len(set(names)) == 4 and "Table" in names  # the node's name, not its mesh's ("plate")
    assert sum(name.startswith("Bolt") for name in names) == 3  # not "0", "1", "2"
    assert all(row["closed"] and row["triangles"] == 12 for row in rows)
    assert launcher.main(["objects", str(tmp_path / "bolts.glb"), "--units", "mm"]) == 2  # glTF is metres
    assert "--units" in capsys.readouterr().err


def _datasheet_twin(factory, optics: dict, name: str):
    data = base_scenario()
    data["cameras"][0]["optics"] = optics
    return factory.scenario(data, name)


def test_a_datasheet_camera_is_its_thesis_form_twin(factory, tmp_path, shared_bus):
    factory.scene({"Target1": (CUBE_VERTICES, CUBE_FACES)})
    sheet = load_scenario(_datasheet_twin(factory, DATASHEET, "sheet.yaml"))
    thesis = load_scenario(_datasheet_twin(factory, copy.deepcopy(OPTICS), "thesis.yaml"))
    converted = sheet.cameras[0].optics
    for key, value in OPTICS.items():
        assert getattr(converted, key) == pytest.approx(value, rel=1e-12), key
    assert (converted.width_px, converted.height_px) == (640, 480)
    problems = [build_problem(s) for s in (sheet, thesis)]
    tables = [p.features(0) for p in problems]
    assert np.array_equal(tables[0].counts, tables[1].counts)
    optima = [solve_coverage(instance_of(p)) for p in problems]
    assert optima[0].share == optima[1].share and optima[0].actions == optima[1].actions
    results = []
    for name in ("sheet", "thesis"):
        assert run(str(tmp_path / f"{name}.yaml"), out=str(tmp_path / name), mode="coverage", connect=shared_bus) == 0
        result = json.loads((tmp_path / name / "result.json").read_text())
        results.append(([a["position"] for a in result["agents"]], result["messages"]["by_type"]))
    assert results[0] == results[1]


@pytest.mark.parametrize("optics, complaint", [
    ({**DATASHEET, "lens": {**DATASHEET["lens"], "focus_distance": 0.01}}, "closer than its focal length"),
    ({**DATASHEET, "sensor": {**DATASHEET["sensor"], "pixel_size": 0}}, "sensor.pixel_size"),
    ({**DATASHEET, "aperture": 0.003}, "one form"),
])
def test_a_wrong_datasheet_is_one_line(factory, tmp_path, capsys, optics, complaint):
    factory.scene({"Target1": (CUBE_VERTICES, CUBE_FACES)})
    path = _datasheet_twin(factory, optics, "bad.yaml")
    assert launcher.main(["features", str(path), "--out", str(tmp_path / "f.csv")]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "cameras[0].optics" in error[0] and complaint in error[0], error
