"""A living session on the simulator (launch/simulation.py): finished cameras linger, and the arrangement
follows the team when a host is cut off and comes back, a camera joins a finished session or is taken
away (agents/negotiation_core.py, docs/protocol.md "A living session")."""
from __future__ import annotations

import pytest

from conftest import ROOT, plant_problem
from launch.negotiation import build_result
from launch.simulation import Cut, Latency, Simulation
from protocol.transport import lease_for
from scene.problem import build_problem
from scene.scenario import load_scenario

PLANT = ROOT / "scenarios" / "plant_16.yaml"


@pytest.fixture(scope="module")
def plant():
    problem = build_problem(load_scenario(PLANT))
    problem.agents_tables()
    return problem


def _result(problem, simulation: Simulation, without: str | None = None) -> tuple[dict, dict]:
    """Each camera's last report and the result of the arrangement (``without`` a camera taken away)."""
    finals = simulation.run()
    if without is not None:
        finals[without] = None
    ids = [camera.id for camera in problem.scenario.cameras]
    result = build_result(problem, problem.scenario, dict.fromkeys(ids), finals, simulation.messages, True,
                          simulation.final_at)
    return finals, result


def _ended_well(finals: dict, result: dict, alive) -> None:
    """Every camera still there reported final, and the arrangement keeps every invariant (no conflict,
    every camera's last view of its neighbours what they report)."""
    assert {name for name, final in finals.items() if final is not None and final["status"] == "final"} >= set(alive)
    assert result["invariants"]["ok"], result["invariants"]["violations"]


def test_lingering_changes_nothing_of_a_fault_free_run(plant):
    """With nothing happening after convergence, a living session's negotiation is the plain one: the same
    messages, rounds and places."""
    plain = Simulation(plant, Latency(1.0, 0.5), 0.0, 1)
    living = Simulation(plant, Latency(1.0, 0.5), 0.0, 1, stay=True)
    plain.run()
    living.run()
    assert living.messages == plain.messages


@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("start_s", [0.002, 0.01, 0.5])
def test_a_host_cut_off_and_back_ends_with_no_conflict(plant, seed, start_s):
    """Five cameras cut off from the other eleven for 10 s, longer than a lease, in hand-started agents
    (no launcher vouches for them): each side negotiates on its own, and may take places the other holds.
    Back together, the finished cameras greet each other with their final poses, and those left in
    conflict (or able to gain) re-enter: every camera ends final, none in conflict, every view agreed,
    whether the cut came mid-negotiation or after it. Without lingering the same cut ends in conflicts."""
    ids = [camera.id for camera in plant.scenario.cameras]
    side = frozenset(ids[-5:] if seed != 2 else ids[::3][:5])
    cut = Cut(side, start_s, 10.0)
    assert cut.seconds > lease_for(plant.scenario.spec.negotiation.liveness_timeout_s)
    finals, result = _result(plant, Simulation(plant, Latency(1.0, 0.5), 0.0, seed, launched=False, stay=True, cut=cut))
    _ended_well(finals, result, ids)
    assert sum(final["reopenings"] for final in finals.values()) > 0  # the cut did part them
    if start_s < 0.01:  # the cut came while they negotiated: two teams finished apart
        _, apart = _result(plant, Simulation(plant, Latency(1.0, 0.5), 0.0, seed, launched=False, cut=cut))
        assert not apart["invariants"]["ok"]


@pytest.mark.parametrize("start_s, late_s", [(0.02, 1.5), (0.1, 0.3), (0.0, 0.3)])
def test_a_host_whose_clients_lost_their_router_comes_back_to_one_arrangement(plant, start_s, late_s):
    """tests/test_partition.py's cut as its clients see it: host B's cameras keep the others' tokens (they
    hold presence events while they have no router), the others lose theirs; back, what goes to B is lost
    for ``late_s`` more (B's subscribers reach the router after its tokens). Found here: greetings lost in
    that window left both sides with views that disagree (1.5 s), and an answer of round 50 that came after
    a TERM of round 85 made its sender negotiate again in its neighbour's eyes, which waited for it until
    negotiation.timeout_s (0.3 s)."""
    ids = [camera.id for camera in plant.scenario.cameras]
    side = frozenset([name for name in ids if name.startswith("cell4-")] + ["cell3-cam-4"])
    cut = Cut(side, start_s, 10.0, as_clients=True, late_s=late_s)
    simulation = Simulation(plant, Latency(1.0, 0.5), 0.0, 3, launched=False, stay=True, cut=cut)
    finals, result = _result(plant, simulation)
    _ended_well(finals, result, ids)
    assert simulation.now < cut.start_s + cut.seconds + 30.0  # at rest long before negotiation.timeout_s


def test_a_cut_of_two_cells_of_a_larger_plant_heals_after_convergence(tmp_path_factory):
    """A 64-camera plant, 8 cameras (two cells) cut off for 10 s after convergence: a camera that catches up
    and is welcomed back by a peer that went on joins at that peer's round, not at the round of an answer
    (which carries the round of what it answers: one of round 81 made it start there while it was awaited
    at round 151, and the session never came to rest)."""
    problem = plant_problem(tmp_path_factory.mktemp("plant64"), 4, 4)
    ids = [camera.id for camera in problem.scenario.cameras]
    cut = Cut(frozenset(ids[-8:]), 30.0, 10.0)
    simulation = Simulation(problem, Latency(1.0, 0.5), 0.0, 1, launched=False, stay=True, cut=cut)
    finals, result = _result(problem, simulation)
    _ended_well(finals, result, ids)
    assert simulation.now < cut.start_s + cut.seconds + 30.0  # at rest well before the deadline


def test_a_camera_joining_a_finished_session_plans_around_it(plant):
    """A camera started after every other has finished gets their final poses as welcomes, starts past
    their rounds, and places itself where nobody is; only it and its neighbours send anything after it
    came, and nobody ends in conflict."""
    joiner, join_s = "cell2-cam-3", 1.0
    simulation = Simulation(plant, Latency(1.0, 0.5), 0.0, 1, joiners={joiner: join_s}, launched=False, stay=True)
    finals, result = _result(plant, simulation)
    _ended_well(finals, result, finals)
    joined_at = min(m["round"] for m in simulation.messages if m["sender"] == joiner)
    before = [m for m in simulation.messages if m["sender"] != joiner and m["round"] < joined_at]
    assert joined_at > max(m["round"] for m in before)  # past every round of the finished session
    after = {m["sender"] for m in simulation.messages if m["round"] >= joined_at}
    assert after <= {joiner, *simulation.graph.neighbours[joiner]}
    assert finals[joiner]["status"] == "final"


def test_a_camera_taken_away_is_covered_by_its_neighbours(plant):
    """A camera stopped after convergence: its neighbours hear its token go, re-enter, and cover what it
    inspected, to at least 0.99 of a fresh negotiation without it; cameras that are not its neighbours
    send nothing."""
    gone = "cell1-cam-4"  # without cell1-cam-1 or -2 coverage is the same: others inspect their facets too
    simulation = Simulation(plant, Latency(1.0, 0.5), 0.0, 1, launched=False, stay=True)
    simulation.stop_at(gone, 1.0)
    finals, result = _result(plant, simulation, without=gone)
    _ended_well(finals, result, set(finals) - {gone})
    plain = Simulation(plant, Latency(1.0, 0.5), 0.0, 1, launched=False)
    plain.run()
    assert simulation.messages[:len(plain.messages)] == plain.messages  # the same negotiation up to the stop
    later = {m["sender"] for m in simulation.messages[len(plain.messages):]}
    assert later and later <= set(simulation.graph.neighbours[gone])
    fewer = build_problem(load_scenario(PLANT).model_copy(
        update={"cameras": [c for c in plant.scenario.cameras if c.id != gone]}))
    fewer.agents_tables()
    _, fresh = _result(fewer, Simulation(fewer, Latency(1.0, 0.5), 0.0, 1))
    assert result["coverage"]["all"] >= 0.99 * fresh["coverage"]["all"]
