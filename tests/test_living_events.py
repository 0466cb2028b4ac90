"""Events of a living session on the simulator (launch/simulation.py ``apply``, scene/revision.py): the
cameras an event touches and their neighbours renegotiate from where they stand, the rest send nothing,
and the arrangement is as good as a fresh run of the changed scene, at a small part of its messages."""
from __future__ import annotations

import pytest

from conftest import ROOT, plant_problem
from launch.negotiation import build_result
from launch.simulation import Latency, Simulation
from scene.errors import InputError
from scene.events import AddCameraEvent, MoveEvent, StopCameraEvent
from scene.problem import build_problem
from scene.revision import revise
from scene.scenario import load_scenario


LATENCY = Latency(1.0, 0.5)


@pytest.fixture(scope="module")
def plant_64(tmp_path_factory):
    return plant_problem(tmp_path_factory.mktemp("plant"), 4, 4)


@pytest.fixture(scope="module")
def plant_16():
    problem = build_problem(load_scenario(ROOT / "scenarios" / "plant_16.yaml"))
    problem.agents_tables()
    return problem


def settled(problem) -> Simulation:
    simulation = Simulation(problem, LATENCY, 0.0, 1, stay=True)
    simulation.run()
    return simulation


def result_of(simulation: Simulation, finals: dict) -> dict:
    scenario = simulation.scenario
    result = build_result(simulation.problem, scenario, dict.fromkeys(c.id for c in scenario.cameras), finals,
                          simulation.messages, True, simulation.final_at)
    assert result["invariants"]["ok"], result["invariants"]["violations"]
    assert all(final is None or final["status"] == "final" for final in finals.values())
    return result


def fresh(problem) -> tuple[dict, Simulation]:
    simulation = Simulation(problem, LATENCY, 0.0, 1)
    return result_of(simulation, simulation.run()), simulation


def within_hops(simulation: Simulation, cameras: set[str], hops: int) -> set[str]:
    reached = set(cameras)
    for _ in range(hops):
        reached |= {n for c in reached for n in simulation.graph.neighbours[c]}
    return reached


def test_a_moved_fixture_costs_its_neighbourhood_a_few_messages(plant_64):
    """Item 5's first goal, simulated: a fixture of one cell of a 64-camera plant moved 0.5 m and turned
    25 degrees. Those who send anything lie within two hops of the cameras whose tables changed; the
    messages are at most 5% of a fresh run of the changed scene; the coverage at least 0.99 of its."""
    event = MoveEvent(kind="move", object="Fixture6", translate=(0.4, -0.3, 0.0), rotate_deg=(0.0, 0.0, 25.0))
    simulation = settled(plant_64)
    before = len(simulation.messages)
    record = simulation.apply(event)
    living = result_of(simulation, simulation.resume())
    sent = simulation.messages[before:]
    changed = {c.id for c in plant_64.scenario.cameras if c.entry in record["changed_entries"]}
    assert changed and {m["sender"] for m in sent} <= within_hops(simulation, changed, 2)
    baseline, fresh_run = fresh(revise(plant_64, event, 1).problem)
    assert len(sent) <= 0.05 * len(fresh_run.messages)
    assert living["coverage"]["all"] >= 0.99 * baseline["coverage"]["all"]


def test_a_stopped_camera_is_covered_for_by_its_neighbours(plant_16):
    simulation = settled(plant_16)
    gone = "cell2-cam-3"
    before = len(simulation.messages)
    simulation.apply(StopCameraEvent(kind="stop", camera=gone))
    finals = simulation.resume()
    finals[gone] = None
    living = result_of(simulation, finals)
    assert {m["sender"] for m in simulation.messages[before:]} <= set(simulation.graph.neighbours[gone])
    fewer = build_problem(plant_16.scenario.model_copy(
        update={"cameras": tuple(c for c in plant_16.scenario.cameras if c.id != gone)}))
    fewer.agents_tables()
    baseline, _ = fresh(fewer)
    assert living["coverage"]["all"] >= 0.99 * baseline["coverage"]["all"]


def test_an_added_camera_places_itself_and_only_its_neighbours_answer(plant_16):
    simulation = settled(plant_16)
    coverage_before = result_of(simulation, {n: a.final for n, a in simulation.agents.items()})["coverage"]["all"]
    before = len(simulation.messages)
    record = simulation.apply(AddCameraEvent(kind="add-camera", like="cell1-cam-2"))
    assert record["cameras"] == ["cell1-cam-5"]
    living = result_of(simulation, simulation.resume())
    assert living["coverage"]["all"] >= coverage_before
    assert simulation.agents["cell1-cam-5"].final["status"] == "final"
    senders = {m["sender"] for m in simulation.messages[before:]}
    assert senders <= {"cell1-cam-5", *simulation.graph.neighbours["cell1-cam-5"]}


def test_a_bad_event_leaves_the_session_as_it_was(plant_16):
    simulation = settled(plant_16)
    before = (len(simulation.messages), {n: a.final["position"] for n, a in simulation.agents.items()})
    with pytest.raises(InputError, match="no object 'Fixture9'"):
        simulation.apply(MoveEvent(kind="move", object="Fixture9"))
    with pytest.raises(ValueError, match="no running camera"):
        simulation.apply(StopCameraEvent(kind="stop", camera="cam-99"))
    with pytest.raises(InputError, match="no camera 'cam-99'"):
        simulation.apply(AddCameraEvent(kind="add-camera", like="cam-99"))
    simulation.resume()
    assert simulation.revision == 0
    assert (len(simulation.messages), {n: a.final["position"] for n, a in simulation.agents.items()}) == before


def test_the_same_events_give_the_same_messages(plant_16):
    """Determinism: same scenario, seed and events, same trace."""
    traces = []
    for _ in range(2):
        simulation = settled(plant_16)
        simulation.apply(MoveEvent(kind="move", object="Target1", translate=(0.3, 0.2, 0.0)))
        simulation.resume()
        simulation.apply(StopCameraEvent(kind="stop", camera="cell1-cam-1"))
        simulation.resume()
        traces.append(simulation.messages)
    assert traces[0] == traces[1] and len(traces[0]) > len(settled(plant_16).messages)
